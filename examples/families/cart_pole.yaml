# sdn_drake.systems.cart_pole.CartPoleSwingUpBalance on Drake's cart_pole.sdf, sampled every
# 0.02 s. Only the cart (joint 0) is actuated (a force, N). Every mode learns a weight per term:
#   e0..e3   the state's offset from upright [x, theta - pi, x_dot, theta_dot]: an LQR balance
#   pfl:...  desired cart accelerations through collocated partial feedback linearisation:
#            -k_p x, -k_d x_dot and k_e (E_pole - E_upright) theta_dot cos(theta), where the
#            pole's energy is the plant's with the cart at rest (energy_unactuated); pfl_bias
law: linear
num_joints: 2
actuated_joints: [0]
features: [e0, e1, e2, e3]
pfl_features: [q0, v0, energy_unactuated*v1*cos(q1)]
reference: [0.0, 3.141592653589793, 0.0, 0.0]
wrap_joints: [false, true]
action_limits: [100.0]
dt: 0.02
plant: package://drake/examples/multibody/cart_pole/cart_pole.sdf
