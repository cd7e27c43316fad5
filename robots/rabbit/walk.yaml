# RABBIT walking library: the literature benchmark (TROPIC/FROST): 10 gaits 0.15–1.05 m/s, 25 intervals,
# 4 time-based Bézier virtual constraints on the actuated joints, cost = integral of squared torques.
name: rabbit_walk
robot: robot.yaml
stance: left_foot
mirror: true
domains:
  - name: single_support
    contacts: [left_foot]
    intervals: 25
    duration: [0.25, 0.8]
    exit: {guard: touchdown, contact: right_foot, reset: impact}
outputs:
  degree: 5
  list:
    - {kind: joint, joint: left_hip}
    - {kind: joint, joint: left_knee}
    - {kind: joint, joint: right_hip}
    - {kind: joint, joint: right_knee}
# semi-implicit Euler: trapezoidal collocation with joint positions pinned at every node lets velocities and
# contact forces alternate from node to node; Euler keeps the forces smooth
integrator: semi_implicit_euler
friction: pyramid
clearance: {contact: right_foot, min_height: 0.03}
costs: {torque: 1.0}
speeds: [0.15, 0.25, 0.35, 0.45, 0.55, 0.65, 0.75, 0.85, 0.95, 1.05]
solver:
  ipopt: {mu_init: 1.0e-4}   # warm-started gaits start close to optimal: a small barrier saves ~30% time
guess:
  pose: {left_hip: -0.25, left_knee: 0.15, right_hip: 0.25, right_knee: 0.3}
output: ../../library/rabbit_walk.h5
