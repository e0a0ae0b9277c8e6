# sdn_drake.testing_systems.pendulum_gains: Drake's pendulum, PD laws about hanging with the
# gains learned per mode; the angle's error wraps; |u| <= 4 N·m.
num_joints: 1
learned: [kp, kd, log_noise]
wrap_error: true
action_limit: 4.0
dt: 0.05
