# The inspection task (make inspection): the PR2-style arm's 8 joints driven by desired
# accelerations; every mode learns a goal posture, the PD gains and noise are fixed.
num_joints: 8
learned: [reference]
fixed:
  kp: [-6.0]
  kd: [-4.9]
  log_noise: [-2.995732273553991]
dt: 0.05
actuation: acceleration
