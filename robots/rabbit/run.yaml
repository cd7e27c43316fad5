# RABBIT running library: single support (left stance) → take-off (normal force reaches zero) → flight →
# touchdown and plastic impact of the right foot → left/right relabelling. Every gait has a real flight phase.
name: rabbit_run
robot: robot.yaml
stance: left_foot
mirror: true
domains:
  - name: single_support
    contacts: [left_foot]
    intervals: 20
    integrator: semi_implicit_euler
    duration: [0.12, 0.5]
    exit: {guard: liftoff, contact: left_foot, reset: identity}
  - name: flight
    contacts: []
    intervals: 12
    duration: [0.04, 0.25]
    exit: {guard: touchdown, contact: right_foot, reset: impact}
outputs:
  degree: 5
  list:
    - {kind: joint, joint: left_hip}
    - {kind: joint, joint: left_knee}
    - {kind: joint, joint: right_hip}
    - {kind: joint, joint: right_knee}
# stance: semi-implicit Euler (smooth contact forces); flight: trapezoidal (Euler's error would let the
# optimizer create angular momentum in the air)
integrator: trapezoidal
friction: pyramid
clearance: {contact: right_foot, min_height: 0.05}
# the swing leg retracts before touchdown: the landing foot arrives slowly over the ground (without this bound it
# hit at 5-6 m/s and the impact took 0.7 m/s from the body at every step)
touchdown: {max_horizontal_speed: 0.5, vertical_speed: [-0.5, 0.0]}
costs: {torque: 1.0}
speeds: [1.2, 1.4, 1.6, 1.8, 2.0]
guess:
  pose: {left_hip: -0.3, left_knee: 0.3, right_hip: 0.35, right_knee: 0.6}
output: ../../library/rabbit_run.h5
