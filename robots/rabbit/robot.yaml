# RABBIT, five-link planar walker: floating base (x, z, pitch) as unactuated URDF joints, 4 actuated joints
# (hips, knees), point feet at the tibia ends. Mass properties: see the comment in rabbit.urdf.
name: rabbit
urdf: rabbit.urdf
root: fixed
root_joints: [base_x, base_z, base_pitch]
base_link: torso
plane: xz
contacts:
  left_foot:
    type: point
    parent: left_tibia
    frame: left_foot
    translation: [0.0, 0.0, -0.4]
  right_foot:
    type: point
    parent: right_tibia
    frame: right_foot
    translation: [0.0, 0.0, -0.4]
friction: 0.7
symmetry:
  swap: [left_, right_]
  base: none          # a planar robot is its own mirror image; relabelling only swaps the legs
# The motors' reflected inertia (0.000332 kg m² at gear ratio 50: 0.83 kg m²) is left out, as in the published
# benchmark problem; add it with actuators.armature: {"*": 0.83}.
