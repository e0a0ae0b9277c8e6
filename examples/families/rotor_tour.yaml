# sdn_drake.testing_systems.rotor_tour: Drake's pendulum driven round by desired accelerations;
# every mode learns its goal (the error wraps), the gains and noise are fixed.
num_joints: 1
learned: [reference]
fixed:
  kp: [-3.0]
  kd: [-2.0]
  log_noise: [-2.995732273553991]
wrap_error: true
dt: 0.05
actuation: acceleration
