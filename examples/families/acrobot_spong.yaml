# Drake's AcrobotSpongController (pydrake.examples) on Drake's acrobot, sampled every 0.02 s.
# Only the elbow (joint 1) is actuated. Every mode learns a weight per term:
#   e0..e3         the state's offset from upright [q0 - pi, q1, v0, v1] (angles wrapped): an LQR
#   energy*v1      (E - E_upright) * elbow velocity: Spong's energy shaping (weight -k_e)
#   pfl:q1, pfl:v1 desired elbow accelerations through collocated partial feedback
#                  linearisation (weights -k_p, -k_d), with pfl_bias (weight 1)
# The plant terms (mass matrix, bias, energy) come from Drake's Acrobot.urdf.
law: linear
num_joints: 2
actuated_joints: [1]
features: [e0, e1, e2, e3, energy*v1]
pfl_features: [q1, v1]
reference: [3.141592653589793, 0.0, 0.0, 0.0]
wrap_joints: [true, true]
action_limits: [20.0]
dt: 0.02
plant: package://drake/examples/acrobot/Acrobot.urdf
