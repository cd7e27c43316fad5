# Unitree G1 running library: half-gait = single support (left stance) → take-off → flight → impact of the right
# foot + left/right relabelling, periodic. The paper's 27 outputs, 5th-degree Bézier per domain, positions relative
# to the stance foot (in flight: its last location). Speeds solved fastest first, each warm-started from the last.
# Every link stays clear of the others: the hands are kept off the torso and the pelvis by self_collision rows, the
# upper arms off the torso by the shoulder-roll bounds, and the standing pose's hands hang clear of the hips.
name: g1_run
robot: robot.yaml
stance: left_foot
mirror: true
domains:
  - name: single_support
    contacts: [left_foot]
    intervals: 16
    integrator: semi_implicit_euler
    duration: [0.15, 0.40]
    exit: {guard: liftoff, contact: left_foot, reset: identity}
  - name: flight
    contacts: []
    intervals: 20
    duration: [0.04, 0.20]
    # momentum conservation sets the COM path and (nearly: only the waist and wrists could steer it) the pelvis
    # orientation in flight; their curves are fitted to the motion, not imposed
    fitted_outputs: [com_x, com_y, com_z, pelvis_roll, pelvis_pitch, pelvis_yaw]
    exit: {guard: touchdown, contact: right_foot, reset: impact}
outputs:
  degree: 5
  list:
    - {name: com_x, kind: com, axis: x}
    - {name: com_y, kind: com, axis: y}
    - {name: com_z, kind: com, axis: z}
    - {name: pelvis_roll, kind: frame_rpy, frame: pelvis, angle: roll}
    - {name: pelvis_pitch, kind: frame_rpy, frame: pelvis, angle: pitch}
    - {name: pelvis_yaw, kind: frame_rpy, frame: pelvis, angle: yaw}
    - {name: swing_foot_x, kind: frame_position, frame: right_sole, axis: x}
    - {name: swing_foot_y, kind: frame_position, frame: right_sole, axis: y}
    - {name: swing_foot_z, kind: frame_position, frame: right_sole, axis: z}
    - {name: swing_foot_roll, kind: frame_rpy, frame: right_sole, angle: roll}
    - {name: swing_foot_pitch, kind: frame_rpy, frame: right_sole, angle: pitch}
    - {name: swing_foot_yaw, kind: frame_rpy, frame: right_sole, angle: yaw}
    - {name: stance_foot_x, kind: frame_position, frame: left_sole, axis: x}
    - {name: stance_foot_y, kind: frame_position, frame: left_sole, axis: y}
    - {name: stance_foot_z, kind: frame_position, frame: left_sole, axis: z}
    - {name: stance_foot_roll, kind: frame_rpy, frame: left_sole, angle: roll}
    - {name: stance_foot_pitch, kind: frame_rpy, frame: left_sole, angle: pitch}
    - {name: stance_foot_yaw, kind: frame_rpy, frame: left_sole, angle: yaw}
    - {name: waist_yaw, kind: joint, joint: waist_yaw_joint}
    - {name: left_shoulder_pitch, kind: joint, joint: left_shoulder_pitch_joint}
    - {name: left_shoulder_roll, kind: joint, joint: left_shoulder_roll_joint}
    - {name: left_shoulder_yaw, kind: joint, joint: left_shoulder_yaw_joint}
    - {name: left_elbow, kind: joint, joint: left_elbow_joint}
    - {name: right_shoulder_pitch, kind: joint, joint: right_shoulder_pitch_joint}
    - {name: right_shoulder_roll, kind: joint, joint: right_shoulder_roll_joint}
    - {name: right_shoulder_yaw, kind: joint, joint: right_shoulder_yaw_joint}
    - {name: right_elbow, kind: joint, joint: right_elbow_joint}
# the first (fastest) gait is started from a solve without virtual constraints, with curves fitted to it; every
# slower gait from its neighbour's solution and multipliers
cold_start: relaxed
# that first stage on a coarser mesh (the full problem's: 16 + 20), carried onto the problem's mesh by
# interpolation: it builds in 8.5 s instead of 18.4 s and iterates in 0.13 s instead of 0.16 s beside the full
# NLP's build, so the stage ends about when that build does. Measured at 3.0 m/s as relaxed + full iterations, every one to the same optimum (809.037):
# 16 + 20 (no coarse stage) 118 + 93; 8 + 8 99 + 59; 10 + 10 57 + 89; 8 + 6 73 + 92; 6 + 10 108 + 80;
# 8 + 10 63 + 132; 12 + 10 64 + 109; 6 + 8 97 + 213 (the full problem's count is sensitive to its start)
relaxed_intervals: {single_support: 8, flight: 8}
warm_start: multipliers
# as in the paper, every gait keeps the first one's half-gait duration (0.276 s) and slows down through its step
# length. Solved unscaled, 1.1 m/s did not converge at that period; scaled, and with the optimality tolerance
# below, every gait does (1.1: 43 iterations)
period: constant
# IPOPT sees forces / (m g), impulses / (m · 1 m/s), torques / effort limits, accelerations / 10 and durations / 0.1 s:
# in SI units the relaxed stage wandered for 400 iterations without converging; scaled, it converges. With IPOPT's
# rows scaled to gradients of at most 10 (default 100) the full 3.0 m/s problem then takes ~100-150 iterations (~300
# at the default)
variable_scaling: physical
# Optimality to 1e-6 (IPOPT's default 1e-8); feasibility stays at 1e-9 (constr_viol_tol). At the slow end many
# posture bounds bind together with their mirror images, the multipliers are not unique and the dual
# infeasibility will not settle: at 1e-8, started from a stored 1.1 m/s gait, IPOPT was within 2e-5 of the
# objective in 24 iterations, then wandered through restoration phases for 218 more; from the 1.2 m/s gait it did
# not finish in 300 (at 1e-6: 100)
solver:
  ipopt: {nlp_scaling_max_gradient: 10, tol: 1.0e-6}
# two chains on two cores: 2.9 -> 2.0 m/s here, 1.9 -> 1.1 in a worker that reaches 1.9 in one warm step from
# 3.0 (3.0 -> 2.0 took 63 iterations, 3.0 -> 1.5 75, each to the one chain's optimum), every other step 0.1 m/s;
# "interleaved" (steps of 0.2 m/s) took 309 iterations at 1.1 m/s
continuation: split
friction: pyramid
clearance: {contact: right_foot, min_height: 0.06}
# keep it looking like running: an upright pelvis, feet that do not cross
output_bounds:
  pelvis_roll: [-0.2618, 0.2618]   # ±15°
  pelvis_pitch: [-0.3491, 0.3491]  # ±20°
  pelvis_yaw: [-0.2618, 0.2618]    # ±15°
  # feet pointing forward and landing flat-ish, a torso that twists a little, arms that swing rather than flail
  swing_foot_roll: [-0.3, 0.3]
  swing_foot_yaw: [-0.3, 0.3]
  stance_foot_roll: [-0.3, 0.3]
  stance_foot_yaw: [-0.3, 0.3]
  waist_yaw: [-0.5, 0.5]
  left_shoulder_pitch: [-1.0, 1.0]
  right_shoulder_pitch: [-1.0, 1.0]
  # the upper arm held off the torso's side: at zero roll, with the shoulder yawed inwards, its mesh touches the
  # torso's, and spheres around the two links, which meet at the shoulder, cannot tell that contact from none
  left_shoulder_roll: [0.05, 0.6]
  right_shoulder_roll: [-0.6, -0.05]
  left_shoulder_yaw: [-0.5, 0.5]
  right_shoulder_yaw: [-0.5, 0.5]
  left_elbow: [0.0, 1.8]
  right_elbow: [0.0, 1.8]
# bent knees: a straight knee is a kinematic singularity of the foot outputs (the foot cannot move along the leg),
# where the virtual constraints lose rank and IPOPT stalls; runners do not lock their knees either
joint_bounds:
  left_knee_joint: [0.2, 2.8]
  right_knee_joint: [0.2, 2.8]
lateral_spacing: {contact: right_foot, min: 0.12, side: left}
# land like a runner: the swing leg retracts before touchdown, so every point of the landing foot (sole corners and
# ankle) arrives slowly over the ground and the plastic impact takes little from the body; without these bounds the
# foot hit the ground swinging forward at two to three times the body's speed
touchdown: {max_horizontal_speed: 0.5, vertical_speed: [-0.5, 0.0], max_angular_speed: 3.0}
# posture and rates regularize the wrists and other near-free joints; the price on joint accelerations (rad/s²)
# keeps the light arms from whipping: without it the 3.0 m/s gait's wrists reached 2361 rad/s² and 99% of their
# speed limit (torques are priced in N m, so the 5 N m wrists' effort cost next to nothing); with it the arms stay
# below 500 rad/s² and 51% of their limits, the legs below 450 rad/s² (they reached 763)
# hands and wrists clear of the torso and the pelvis: the arm swinging back passed the hand into them. Both arms
# are listed: the stored step is the left-stance one, whose two arms move differently
self_collision:
  pairs: [[torso_link, left_wrist_pitch_link], [torso_link, left_wrist_yaw_link],
          [torso_link, right_wrist_pitch_link], [torso_link, right_wrist_yaw_link],
          [pelvis_contour_link, left_wrist_pitch_link], [pelvis_contour_link, left_wrist_yaw_link],
          [pelvis_contour_link, right_wrist_pitch_link], [pelvis_contour_link, right_wrist_yaw_link]]
  margin: 0.01
  spheres: 3
costs: {torque: 1.0, posture: 10.0, joint_velocity: 0.1, joint_acceleration: 1.0e-3}
speeds: [3.0, 2.9, 2.8, 2.7, 2.6, 2.5, 2.4, 2.3, 2.2, 2.1, 2.0, 1.9, 1.8, 1.7, 1.6, 1.5, 1.4, 1.3, 1.2, 1.1]
guess:
  pose: {left_hip_pitch_joint: -0.6, left_knee_joint: 0.6, left_ankle_pitch_joint: -0.2,
         right_hip_pitch_joint: 0.3, right_knee_joint: 1.2, right_ankle_pitch_joint: -0.4,
         left_shoulder_pitch_joint: 0.3, right_shoulder_pitch_joint: -0.3, left_elbow_joint: 0.9, right_elbow_joint: 0.9,
         left_shoulder_roll_joint: 0.2, right_shoulder_roll_joint: -0.2}
standing: stand.yaml
output: ../../library/g1_run.h5
