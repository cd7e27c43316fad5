# Unitree G1 standing pose: one double-support domain, periodic without relabelling, at zero speed: the
# torque-optimal static pose the RL consumer uses for standing environments. Same outputs as the running library.
name: g1_stand
robot: robot.yaml
stance: left_foot
mirror: false
domains:
  - name: double_support
    contacts: [left_foot, right_foot]
    # odd: with an even count the trapezoidal rule's alternating mode (v_k = −v_{k+1} moves no position) makes the
    # two feet's holds linearly dependent over the cycle (12 rows), and IPOPT crawled (728 iterations to
    # "acceptable"; 10 to convergence with 5)
    intervals: 5
    duration: [0.5, 0.5]
    exit: {reset: identity}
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
friction: pyramid
output_bounds:
  pelvis_roll: [-0.05, 0.05]
  pelvis_pitch: [-0.1, 0.1]
  pelvis_yaw: [-0.05, 0.05]
costs: {torque: 1.0, joint_velocity: 10.0, posture: 10.0}
speeds: [0.0]
# the guess pose is also the posture cost's reference. Its shoulder roll is what keeps the hanging hands off the
# hips: the arms' weight pulls them in, to a fraction of that roll (at 0.2 the hands rested inside the hip roll
# links). Neither a bound nor self_collision rows: a bound on a static pose binds at every node, where its rows and
# the virtual constraints' are linearly dependent, and the spheres around hand and hip, larger than the meshes, led
# IPOPT to a lopsided pose with the weight on one foot
guess:
  pose: {left_hip_pitch_joint: -0.312, left_knee_joint: 0.669, left_ankle_pitch_joint: -0.363,
         right_hip_pitch_joint: -0.312, right_knee_joint: 0.669, right_ankle_pitch_joint: -0.363,
         left_elbow_joint: 0.6, right_elbow_joint: 0.6, left_shoulder_pitch_joint: 0.2, right_shoulder_pitch_joint: 0.2,
         left_shoulder_roll_joint: 0.6, right_shoulder_roll_joint: -0.6}
