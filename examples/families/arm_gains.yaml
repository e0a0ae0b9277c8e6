# sdn_drake.testing_systems.arm_gains: the two-link arm, PD laws about hanging with the gains
# learned per mode; the shoulder saturates at 6 N·m, the elbow is unlimited.
num_joints: 2
learned: [kp, kd, log_noise]
action_limits: [6.0, null]
dt: 0.05
