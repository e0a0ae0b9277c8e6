# sdn_drake.testing_systems.arm_setpoints: the two-link arm, PD laws with different gains at
# different setpoints (all learned per mode); the shoulder saturates at 12 N·m.
num_joints: 2
learned: [kp, kd, reference, log_noise]
action_limits: [12.0, null]
dt: 0.05
