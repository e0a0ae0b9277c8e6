"""Any MultibodyPlant from a model file, in closed loop with a sampled controller.

``load_plant(model, family)`` parses an SDF/URDF (a path, or a ``package://`` URL;
``package://sdn_drake/`` and Drake's own ``package://drake/`` resolve) into a finalised
continuous-time plant and checks that its actuation fits the law family: an actuator on every
joint for a PID family, the family's ``actuated_joints`` for a linear one (an acrobot, a
cart-pole). ``build_plant_loop(model, controller, family)`` wires a controller with a ``state``
input and an ``action`` output (any
:class:`~sdn_drake.systems.sampled_law_controller.SampledLawController`: a demonstrator, a
learned ``SdnController``) to the plant: efforts straight into the actuation port, or, for a
family with ``actuation: acceleration``, through Drake's ``InverseDynamics``; ``build_loop``
does the same for any plant system with a state output and an actuation input (Drake's
``AcrobotPlant``, say). :func:`record_episodes` samples state, action and mode every control
period into Demonstrations (:func:`~sdn_drake.diagrams.episodes.run_episode`).
"""

from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder
from tqdm import tqdm

from sdn_drake.demonstrations import Demonstrations
from sdn_drake.diagrams.episodes import EpisodeProbes, run_episode
from sdn_drake.linear_laws import LinearLawFamily
from sdn_drake.model_files import PlantModelError, add_model

PLANT_ACCURACY = 1e-6
"""Error control of the simulator's default integrator (Runge-Kutta 3) on these loops."""


def check_actuation(plant: MultibodyPlant, model, family=None):
    """PlantModelError unless the plant's actuation fits ``family``: positions = velocities =
    actuators for a PID family (or none given), and for a linear family n joints whose
    actuators drive exactly its ``actuated_joints``."""
    nq, nv, nu = plant.num_positions(), plant.num_velocities(), plant.num_actuators()
    if isinstance(family, LinearLawFamily):
        b = plant.MakeActuationMatrix()
        driven = [int(np.flatnonzero(b[:, a])[0]) if np.count_nonzero(b[:, a]) == 1 else None
                  for a in range(nu)]
        if nq != nv or nq != family.num_joints:
            raise PlantModelError(f"{model}: {nq} positions and {nv} velocities, the law "
                                  f"family {family.num_joints} joints")
        if driven != list(family.actuated_joints):
            raise PlantModelError(f"{model}: its {nu} actuator(s) drive joints {driven}, the "
                                  f"law family's actuated_joints are "
                                  f"{list(family.actuated_joints)}")
        return
    if not nq == nv == nu or nq == 0:
        raise PlantModelError(f"{model}: {nq} positions, {nv} velocities and {nu} actuators; a "
                              "PID law family needs a fully actuated plant (an actuator on "
                              "every 1-dof joint); for an underactuated plant use a linear "
                              "family (law: linear) with its actuated_joints")
    if family is not None and family.num_joints != nq:
        raise PlantModelError(f"{model}: the plant has {nq} joints, the law family "
                              f"{family.num_joints}")


def check_reference(plant: MultibodyPlant, model, family):
    """PlantModelError when the family's fixed reference puts a joint outside the model's
    position limits (a setpoint the plant cannot reach)."""
    if isinstance(family, LinearLawFamily):
        reference = family.reference_state[:family.num_joints] if family.reference else None
    else:
        reference = family.fixed.get("reference")
    if reference is None:
        return
    reference = np.broadcast_to(np.asarray(reference, dtype=float), (plant.num_positions(),))
    lower, upper = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    for j, (value, low, high) in enumerate(zip(reference, lower, upper)):
        if not low <= value <= high:
            raise PlantModelError(f"{model}: the law family's reference for joint {j} "
                                  f"({value:g}) is outside the joint's position limits "
                                  f"[{low:g}, {high:g}]")


def load_plant(model, family=None) -> MultibodyPlant:
    """A finalised continuous-time MultibodyPlant of ``model``, its actuation checked against
    ``family`` (:func:`check_actuation`; fully actuated when no family is given) and the
    family's reference against the joint limits (:func:`check_reference`)."""
    plant = MultibodyPlant(0.0)
    add_model(plant, model)
    plant.Finalize()
    check_actuation(plant, model, family)
    if family is not None:
        check_reference(plant, model, family)
    return plant


def connect_actuation(builder: DiagramBuilder, plant: MultibodyPlant, family,
                      action_port):
    """Feeds a law's output to the plant: as the actuation (``torque``), or as desired
    accelerations through Drake's InverseDynamics (``acceleration``)."""
    if family.actuation == "acceleration":
        inverse_dynamics = builder.AddSystem(InverseDynamics(
            plant, InverseDynamics.InverseDynamicsMode.kInverseDynamics))
        inverse_dynamics.set_name("inverse_dynamics")
        builder.Connect(plant.get_state_output_port(),
                        inverse_dynamics.get_input_port_estimated_state())
        builder.Connect(action_port, inverse_dynamics.get_input_port_desired_acceleration())
        builder.Connect(inverse_dynamics.get_output_port_generalized_force(),
                        plant.get_applied_generalized_force_input_port())
    else:
        builder.Connect(action_port, plant.get_actuation_input_port())


@dataclass
class PlantLoop:
    """A built closed loop and the handles a caller needs."""

    diagram: object
    plant: object                   # a MultibodyPlant, or any plant system
    controller: object
    state_port: object              # the plant's state output [q, v] fed to the controller
    period: float


def new_plant_builder(model, family=None):
    """(DiagramBuilder, the finalised continuous MultibodyPlant of ``model`` named "plant"),
    its actuation checked against ``family`` (:func:`check_actuation`)."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    plant.set_name("plant")
    add_model(plant, model)
    plant.Finalize()
    check_actuation(plant, model, family)
    return builder, plant


def build_plant_loop(model, controller, family) -> PlantLoop:
    """Diagram: the plant of ``model`` <- ``controller`` (sampled every ``controller.period``)."""
    builder, plant = new_plant_builder(model, family)
    builder.AddSystem(controller)
    connect_actuation(builder, plant, family, controller.action_output_port)
    return _closed_loop(builder, plant, plant.get_state_output_port(), controller)


def build_loop(plant, controller, state_port=None, actuation_port=None) -> PlantLoop:
    """Diagram: any plant system (continuous state [q, v], e.g. Drake's ``AcrobotPlant``) <-
    ``controller``; the ports default to the plant's input and output port 0."""
    builder = DiagramBuilder()
    builder.AddSystem(plant)
    plant.set_name("plant")
    builder.AddSystem(controller)
    builder.Connect(controller.action_output_port,
                    plant.get_input_port(0) if actuation_port is None else actuation_port)
    return _closed_loop(builder, plant, plant.get_output_port(0) if state_port is None
                        else state_port, controller)


def _closed_loop(builder, plant, state_port, controller) -> PlantLoop:
    builder.Connect(state_port, controller.state_input_port)
    return PlantLoop(builder.Build(), plant, controller, state_port, controller.period)


def simulate_episode(loop: PlantLoop, initial_state, steps: int, simulator=None):
    """Runs ``loop`` from ``initial_state`` [q, v] for ``steps`` control periods
    (:func:`~sdn_drake.diagrams.episodes.run_episode`) and returns (demonstrations of the
    episode, the simulator for reuse)."""
    if simulator is None:
        simulator = Simulator(loop.diagram)
        simulator.get_mutable_integrator().set_target_accuracy(PLANT_ACCURACY)
    context = simulator.get_mutable_context()
    context.SetTime(0.0)
    loop.diagram.SetDefaultContext(context)
    plant_context = loop.plant.GetMyMutableContextFromRoot(context)
    plant_context.SetContinuousState(np.asarray(initial_state, dtype=float))
    state_context = loop.state_port.get_system().GetMyContextFromRoot(context)
    controller_context = loop.controller.GetMyContextFromRoot(context)
    probes = EpisodeProbes(
        state=lambda: loop.state_port.Eval(state_context),
        action=lambda: loop.controller.action_output_port.Eval(controller_context),
        mode=lambda: loop.controller.mode_output_port.Eval(controller_context))
    episode = run_episode(simulator, probes, loop.period, steps)
    demos = Demonstrations(episode.states, episode.actions, np.arange(steps) * loop.period,
                           np.zeros(steps, dtype=int), episode.modes,
                           metadata={"period": loop.period})
    return demos, simulator


def record_episodes(loop: PlantLoop, initial_states, steps: int, progress: str | None = None,
                    metadata: dict | None = None) -> Demonstrations:
    """One episode of ``steps`` samples from each initial state, as one Demonstrations (the
    controller's ``mode`` output kept as the teacher's mode: evaluation only)."""
    parts, simulator = [], None
    for x0 in tqdm(np.asarray(initial_states, dtype=float), desc=progress,
                   disable=progress is None, unit="episode"):
        part, simulator = simulate_episode(loop, x0, steps, simulator)
        parts.append(part)
    return Demonstrations.concatenate(parts, metadata=dict(metadata or {}))
