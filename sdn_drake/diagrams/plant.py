"""Any fully actuated MultibodyPlant from a model file, in closed loop with a sampled controller.

``load_plant(model)`` parses an SDF/URDF (a path, or a ``package://`` URL; ``package://sdn_drake/``
and Drake's own ``package://drake/`` resolve) into a finalised continuous-time plant and checks
that every joint has an actuator. ``build_plant_loop(model, controller, family)`` wires a
controller with a ``state`` input and an ``action`` output (any
:class:`~sdn_drake.systems.sampled_law_controller.SampledLawController`: a demonstrator, a
learned ``SdnController``) to the plant: torques straight into the actuation port, or, for a
family with ``actuation: acceleration``, through Drake's ``InverseDynamics``. State, action and
mode are logged with ``LogVectorOutput``; :func:`record_episodes` turns the logs into
Demonstrations with :func:`~sdn_drake.demonstrations.from_drake_logs`.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput
from tqdm import tqdm

from sdn_drake.demonstrations import Demonstrations, from_drake_logs
from sdn_drake.diagrams.assets import parser_for
from sdn_drake.laws import PidLawFamily

PLANT_ACCURACY = 1e-6
"""Error control of the simulator's default integrator (Runge-Kutta 3) on these loops."""


class PlantModelError(ValueError):
    """A model file that cannot be used as a fully actuated plant, with the reason."""


def add_model(plant: MultibodyPlant, model) -> None:
    """Parses ``model`` (a file path or a ``package://`` URL) into ``plant``."""
    parser = parser_for(plant)
    text = str(model)
    try:
        if text.startswith("package://"):
            parser.AddModels(url=text)
        else:
            path = Path(text)
            if not path.is_file():
                raise PlantModelError(f"{model}: no such model file")
            parser.AddModels(str(path))
    except RuntimeError as err:
        raise PlantModelError(f"{model}: Drake cannot parse it ({str(err).splitlines()[0]})") \
            from err


def check_fully_actuated(plant: MultibodyPlant, model, family: PidLawFamily | None = None):
    """PlantModelError unless positions = velocities = actuators (and = the family's joints)."""
    nq, nv, nu = plant.num_positions(), plant.num_velocities(), plant.num_actuators()
    if not nq == nv == nu or nq == 0:
        raise PlantModelError(f"{model}: {nq} positions, {nv} velocities and {nu} actuators; a "
                              "PID law family needs a fully actuated plant (an actuator on "
                              "every 1-dof joint)")
    if family is not None and family.num_joints != nq:
        raise PlantModelError(f"{model}: the plant has {nq} joints, the law family "
                              f"{family.num_joints}")


def load_plant(model, family: PidLawFamily | None = None) -> MultibodyPlant:
    """A finalised continuous-time MultibodyPlant of ``model``, checked fully actuated."""
    plant = MultibodyPlant(0.0)
    add_model(plant, model)
    plant.Finalize()
    check_fully_actuated(plant, model, family)
    return plant


def connect_actuation(builder: DiagramBuilder, plant: MultibodyPlant, family: PidLawFamily,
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
    plant: MultibodyPlant
    controller: object
    state_logger: object
    action_logger: object
    mode_logger: object
    period: float


def new_plant_builder(model, family: PidLawFamily | None = None):
    """(DiagramBuilder, the finalised continuous MultibodyPlant of ``model`` named "plant"),
    checked to be fully actuated (and to fit ``family``)."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    plant.set_name("plant")
    add_model(plant, model)
    plant.Finalize()
    check_fully_actuated(plant, model, family)
    return builder, plant


def build_plant_loop(model, controller, family: PidLawFamily) -> PlantLoop:
    """Diagram: the plant of ``model`` <- ``controller`` (sampled every ``controller.period``),
    with the state, action and mode logged at every simulator step."""
    builder, plant = new_plant_builder(model, family)
    builder.AddSystem(controller)
    builder.Connect(plant.get_state_output_port(), controller.state_input_port)
    connect_actuation(builder, plant, family, controller.action_output_port)
    loggers = [LogVectorOutput(port, builder) for port in
               (plant.get_state_output_port(), controller.action_output_port,
                controller.mode_output_port)]
    for logger, name in zip(loggers, ("state_log", "action_log", "mode_log")):
        logger.set_name(name)
    return PlantLoop(builder.Build(), plant, controller, *loggers, controller.period)


def simulate_episode(loop: PlantLoop, initial_state, steps: int, simulator=None):
    """Runs ``loop`` from ``initial_state`` [q, v] for ``steps`` control periods and returns
    (demonstrations of the episode, the simulator for reuse)."""
    if simulator is None:
        simulator = Simulator(loop.diagram)
        simulator.get_mutable_integrator().set_target_accuracy(PLANT_ACCURACY)
    context = simulator.get_mutable_context()
    context.SetTime(0.0)
    loop.diagram.SetDefaultContext(context)
    loop.plant.SetPositionsAndVelocities(loop.plant.GetMyMutableContextFromRoot(context),
                                         np.asarray(initial_state, dtype=float))
    for logger in (loop.state_logger, loop.action_logger, loop.mode_logger):
        logger.FindMutableLog(context).Clear()
    simulator.Initialize()
    # (The step that ends at the last sample logs the action held up to it: no further.)
    simulator.AdvanceTo(steps * loop.period)
    logs = [logger.FindLog(context) for logger in
            (loop.state_logger, loop.action_logger, loop.mode_logger)]
    demos = from_drake_logs(logs[0], logs[1], loop.period, mode_log=logs[2])
    return demos.select(slice(0, steps)), simulator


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
