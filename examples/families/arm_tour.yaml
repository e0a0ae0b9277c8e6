# sdn_drake.testing_systems.arm_tour: the two-link arm driven by desired accelerations (through
# Drake's InverseDynamics); every mode learns its goal, the PD gains and noise are fixed.
num_joints: 2
learned: [reference]
fixed:
  kp: [-4.0, -4.0]
  kd: [-3.0, -3.0]
  log_noise: [-2.3025850929940455, -2.3025850929940455]
dt: 0.05
actuation: acceleration
