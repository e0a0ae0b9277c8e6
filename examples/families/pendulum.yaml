# The pendulum task (make demo): gymnasium's pendulum in Drake; PD laws about upright (theta = pi,
# measured from hanging) with the gains learned per mode; |u| <= 2 N·m.
num_joints: 1
learned: [kp, kd, log_noise]
fixed:
  reference: [3.141592653589793]
wrap_error: true
action_limit: 2.0
dt: 0.05
