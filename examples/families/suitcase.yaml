# The suitcase task (make suitcase): the PR2-style arm's 8 joints, joint-space PD laws with known
# gains and noise; every mode learns a goal posture (the kinesthetic teaching's goals).
num_joints: 8
learned: [reference]
fixed:
  kp: [-6.0]
  kd: [-4.9]
  log_noise: [-2.995732273553991]
dt: 0.05
