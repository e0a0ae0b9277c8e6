"""Closed loops of learned laws for the analysis, every system scalar-type generic.

The pendulum and arm loops are built from Drake primitives; :func:`mode_closed_loop` puts any
plant model beside the continuous-time form of a learned controller (a templated system). Drake
converts each loop to AutoDiff (equilibria, ``Linearize``) and to symbolic form.
"""

import numpy as np
from pydrake.examples import PendulumPlant
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import AffineSystem, Saturation

from sdn_drake.diagrams.assets import load_arm
from sdn_drake.diagrams.pendulum import set_pendulum_parameters
from sdn_drake.diagrams.plant import connect_actuation, new_plant_builder
from sdn_drake.laws import PidLawFamily
from sdn_drake.pendulum import PendulumSpec


def _state_feedback(gains: np.ndarray, offset: np.ndarray) -> AffineSystem:
    """The static law y = gains x + offset as a stateless AffineSystem."""
    outputs, inputs = gains.shape
    return AffineSystem(np.zeros((0, 0)), np.zeros((0, inputs)), np.zeros(0),
                        np.zeros((outputs, 0)), gains, offset)


def pendulum_mode_loop(kp: float, kd: float, reference: float, torque_limit: float | None):
    """Diagram: PendulumPlant (named "pendulum") <- Saturation <- AffineSystem
    u = kp (theta - reference) + kd theta_dot (N·m; theta in rad from hanging)."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(PendulumPlant())
    plant.set_name("pendulum")
    law = builder.AddSystem(_state_feedback(np.array([[kp, kd]]), np.array([-kp * reference])))
    law.set_name("pd_law")
    builder.Connect(plant.get_state_output_port(), law.get_input_port())
    if torque_limit is None:
        builder.Connect(law.get_output_port(), plant.get_input_port())
    else:
        saturation = builder.AddSystem(Saturation([-torque_limit], [torque_limit]))
        builder.Connect(law.get_output_port(), saturation.get_input_port())
        builder.Connect(saturation.get_output_port(), plant.get_input_port())
    return builder.Build()


def pendulum_parameters(spec: PendulumSpec):
    """``configure(diagram, context)``: writes the spec's parameters into the "pendulum" of a
    mode loop's context of any scalar type (through the plant's generic numeric parameter
    vector, as a converted plant is not downcast to PendulumPlant)."""
    reference_plant = PendulumPlant()
    reference_context = reference_plant.CreateDefaultContext()
    set_pendulum_parameters(reference_plant, reference_context, spec)
    values = reference_context.get_numeric_parameter(0).CopyToVector()

    def configure(diagram, context):
        plant = diagram.GetSubsystemByName("pendulum")
        plant.GetMyMutableContextFromRoot(context).get_mutable_numeric_parameter(0).SetFromVector(
            values)
    return configure


def arm_goal_loop(family: PidLawFamily, goal):
    """Diagram: the PR2-style arm (with gravity) <- Drake's InverseDynamics <- the PD law
    towards ``goal`` (desired accelerations u = kp (q - goal) + kd v, the family's fixed
    gains)."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    load_arm(plant)
    plant.Finalize()
    kp, kd = family.default("kp"), family.default("kd")
    law = builder.AddSystem(_state_feedback(np.hstack([np.diag(kp), np.diag(kd)]),
                                            -kp * np.asarray(goal, float)))
    inverse_dynamics = builder.AddSystem(InverseDynamics(
        plant, InverseDynamics.InverseDynamicsMode.kInverseDynamics))
    builder.Connect(plant.get_state_output_port(), law.get_input_port())
    builder.Connect(plant.get_state_output_port(),
                    inverse_dynamics.get_input_port_estimated_state())
    builder.Connect(law.get_output_port(), inverse_dynamics.get_input_port_desired_acceleration())
    builder.Connect(inverse_dynamics.get_output_port_generalized_force(),
                    plant.get_applied_generalized_force_input_port())
    return builder.Build()


def mode_closed_loop(model, checkpoint, mode: int | None = None, saturate: bool = True):
    """The continuous closed loop of a plant and a learned controller, for Drake's analysis.

    Diagram: the MultibodyPlant of ``model`` (named "plant") <- [Drake's InverseDynamics, for an
    acceleration-level family] <- :class:`~sdn_drake.systems.continuous.ContinuousLawController`
    (named "controller") with mode ``mode`` held (None: the switch chooses it at every state).
    Every system converts to AutoDiffXd, so ``Linearize(diagram, context)`` at a mode's
    equilibrium gives that mode's closed-loop A matrix; the diagram has no inputs and its state
    is the plant's [q, v].

    Args:
        model: the plant's model file (SDF/URDF path or package:// URL); its actuation must fit
            the checkpoint's family (fully actuated for PID, ``actuated_joints`` for linear).
        checkpoint: an SDN checkpoint path or Policy.
        mode: the mode to hold, or None.
        saturate: clip the law at the family's limits.
    """
    from sdn_drake.systems.continuous import ContinuousLawController
    controller = ContinuousLawController(checkpoint, mode, saturate)
    family = controller.policy.family
    builder, plant = new_plant_builder(model, family)
    builder.AddSystem(controller)
    controller.set_name("controller")
    builder.Connect(plant.get_state_output_port(), controller.state_input_port)
    connect_actuation(builder, plant, family, controller.action_output_port)
    return builder.Build()
