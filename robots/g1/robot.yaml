# Unitree G1, 29 actuated joints, free-flyer pelvis. Data only: everything the URDF does not say.
name: g1
urdf:
  package: example-robot-data
  path: robots/g1_description/urdf/g1_29dof_rev_1_0.urdf
root: free_flyer
base_link: pelvis

# The sole: the URDF's four collision spheres (r 5 mm) sit at (-0.05, ±0.025, -0.03) and (0.12, ±0.03, -0.03) in
# the ankle-roll frame, so the ground plane touches them at z = -0.035. The patch is the rectangle they span
# (the narrower heel width, to keep the centre of pressure where the foot really has support).
contacts:
  left_foot:
    type: patch
    parent: left_ankle_roll_link
    frame: left_sole
    translation: [0.0, 0.0, -0.035]
    patch: {x: [-0.05, 0.12], y: [-0.025, 0.025]}
  right_foot:
    type: patch
    parent: right_ankle_roll_link
    frame: right_sole
    translation: [0.0, 0.0, -0.035]
    patch: {x: [-0.05, 0.12], y: [-0.025, 0.025]}
friction: 0.7

# Mirror about the sagittal plane: swap left/right; roll and yaw joints change sign, pitch joints keep it.
symmetry:
  swap: [left_, right_]
  flip_sign: [hip_roll, hip_yaw, ankle_roll, waist_yaw, waist_roll, shoulder_roll, shoulder_yaw, wrist_roll,
              wrist_yaw]
  base: sagittal

# Reflected rotor inertia of the Unitree motors (kg m²): 7520-14 on hip pitch/yaw and waist yaw, 7520-22 on hip
# roll and knees, 5020 on shoulders, elbows and wrist roll, 4010 on wrist pitch/yaw; ankles and waist roll/pitch
# are linkages driven by two 5020s. PD gains of the position actuators: kp = armature ω², kd = 2 ζ armature ω.
actuators:
  armature:
    "*hip_pitch_joint": 0.0101775
    "*hip_yaw_joint": 0.0101775
    waist_yaw_joint: 0.0101775
    "*hip_roll_joint": 0.0251019
    "*knee_joint": 0.0251019
    "*ankle_pitch_joint": 0.0072194
    "*ankle_roll_joint": 0.0072194
    waist_roll_joint: 0.0072194
    waist_pitch_joint: 0.0072194
    "*shoulder_*_joint": 0.0036097
    "*elbow_joint": 0.0036097
    "*wrist_roll_joint": 0.0036097
    "*wrist_pitch_joint": 0.00425
    "*wrist_yaw_joint": 0.00425
  pd_natural_frequency_hz: 10.0
  pd_damping_ratio: 2.0
# Position, velocity and effort limits come from the URDF; override here by joint name or pattern, e.g.
# limits: {effort: {"*ankle_pitch_joint": 50.0}}
