"""Drake diagrams of the gymnasium-equivalent pendulum: closed loops, rollouts, evaluation.

A closed loop is ``PendulumPlant -> controller -> PendulumPlant`` where the controller is any
system with a ``state`` input port and ``action`` and ``mode`` output ports (the teacher, the
SDN controller, the baselines). :class:`PendulumClosedLoop` builds it once and reruns it from many
initial states.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.common import RandomDistribution, RandomGenerator
from pydrake.examples import PendulumPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import RandomSource
from tqdm import tqdm

from sdn_drake.demonstrations import Demonstrations
from sdn_drake.diagrams.episodes import EpisodeProbes, output, run_episode
from sdn_drake.pendulum import GYM_PENDULUM, PendulumSpec

# The simulator's default Runge-Kutta 3 integrator, with error control tightened to this.
# (Drake's ApplySimulatorConfig would start its integrator from another initial step, 0.01 s
# instead of 1e-4 s; the demonstrations then move by ~1e-8, and the FC baseline's reward, which
# is sensitive to them, from -0.802 to -0.828. The pipelines keep their numbers.)
PENDULUM_ACCURACY = 1e-6


def set_pendulum_parameters(plant: PendulumPlant, plant_context, spec: PendulumSpec):
    """Writes the spec's point-mass parameters into a PendulumPlant context."""
    params = plant.get_mutable_parameters(plant_context)
    p = spec.drake_parameters()
    params.set_mass(p["mass"])
    params.set_length(p["length"])
    params.set_gravity(p["gravity"])
    params.set_damping(p["damping"])


@dataclass
class Rollout:
    """One episode sampled at the control rate: row k is the state at t_k and the action the
    controller applied over [t_k, t_k+1)."""

    times: np.ndarray     # (T,) s
    states: np.ndarray    # (T, 2) Drake pendulum state
    actions: np.ndarray   # (T,) N·m
    modes: np.ndarray     # (T,) int


class PendulumClosedLoop:
    """PendulumPlant in closed loop with ``controller``; reusable for many episodes.

    Args:
        controller: a system with ports ``state`` (in), ``action`` and ``mode`` (out), sampled
            at ``spec.control_period`` (for example :class:`~sdn_drake.systems.PendulumEnergyTeacher`
            or :class:`~sdn_drake.systems.SdnController`).
        spec: the pendulum.
        noise_seed: when the controller has a ``noise`` input port, it is fed unit Gaussian
            samples at the control rate from a Drake RandomSource seeded with this.
    """

    def __init__(self, controller, spec: PendulumSpec = GYM_PENDULUM, noise_seed: int = 0):
        if controller.HasInputPort("image"):
            raise ValueError(f"{controller.get_name()}: its switch reads a camera image (an "
                             "image checkpoint), and this pendulum loop has no camera; use a "
                             "state-input checkpoint")
        self.spec = spec
        builder = DiagramBuilder()
        self.plant = builder.AddSystem(PendulumPlant())
        self.plant.set_name("pendulum")
        self.controller = builder.AddSystem(controller)
        builder.Connect(self.plant.get_state_output_port(),
                        controller.GetInputPort("state"))
        builder.Connect(controller.GetOutputPort("action"), self.plant.get_input_port(0))
        self.noise_source = None
        if controller.HasInputPort("noise"):
            self.noise_source = builder.AddSystem(RandomSource(
                RandomDistribution.kGaussian, 1, spec.control_period))
            builder.Connect(self.noise_source.get_output_port(0),
                            controller.GetInputPort("noise"))
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.simulator.get_mutable_integrator().set_target_accuracy(PENDULUM_ACCURACY)
        self._generator = RandomGenerator(noise_seed)
        self._default_context = self.diagram.CreateDefaultContext()
        context = self.simulator.get_mutable_context()
        plant_context = self.plant.GetMyContextFromRoot(context)
        self._probes = EpisodeProbes(
            state=lambda: plant_context.get_continuous_state_vector().CopyToVector(),
            action=output(controller, "action", context), mode=output(controller, "mode", context))

    def rollout(self, initial_state, steps: int | None = None) -> Rollout:
        """Simulates one episode of ``steps`` control periods from a Drake state [theta, theta_dot]."""
        initial_state = np.asarray(initial_state, dtype=float)
        if initial_state.shape != (2,) or not np.all(np.isfinite(initial_state)):
            raise ValueError(f"initial_state must be 2 finite numbers [theta, theta_dot], "
                             f"got {initial_state!r}")
        steps = self.spec.episode_steps if steps is None else steps
        context = self.simulator.get_mutable_context()
        context.SetTimeStateAndParametersFrom(self._default_context)
        plant_context = self.plant.GetMyMutableContextFromRoot(context)
        set_pendulum_parameters(self.plant, plant_context, self.spec)
        plant_context.SetContinuousState(initial_state)
        if self.noise_source is not None:
            self.noise_source.SetRandomContext(
                self.noise_source.GetMyMutableContextFromRoot(context), self._generator)
        episode = run_episode(self.simulator, self._probes, self.spec.control_period, steps)
        return Rollout(np.arange(steps) * self.spec.control_period, episode.states,
                       episode.actions[:, 0], episode.modes)


def evaluate_closed_loop(controller, initial_states, spec: PendulumSpec = GYM_PENDULUM,
                         progress: str | None = None) -> np.ndarray:
    """Mean per-step gymnasium reward of each episode from ``initial_states`` (E, 2) -> (E,)."""
    loop = PendulumClosedLoop(controller, spec)
    rewards = np.empty(len(initial_states))
    for i, x0 in enumerate(tqdm(initial_states, desc=progress, disable=progress is None,
                                leave=False, unit="episode")):
        r = loop.rollout(x0)
        rewards[i] = spec.reward(r.states, r.actions).mean()
    return rewards


def record_demonstrations(teacher, num_samples: int, seed: int,
                          spec: PendulumSpec = GYM_PENDULUM, start_speed_range: float = 6.0,
                          episode_steps: int | None = None, progress: str | None = None,
                          metadata: dict | None = None) -> Demonstrations:
    """Records ``num_samples`` state-action pairs of ``teacher`` in closed loop with the plant.

    Episodes of ``episode_steps`` (default the spec's) start from angles uniform on the circle and
    speeds uniform in [-start_speed_range, start_speed_range] rad/s: wider than the evaluation
    start distribution, so that the demonstrations visit high energies (the spin law) as well as
    swing-ups and balancing (persistent excitation). The teacher's ``mode`` output becomes the
    evaluation-only ``teacher_mode``; ``metadata`` is stored with them.
    """
    if num_samples < 1:
        raise ValueError(f"num_samples must be >= 1, got {num_samples}")
    steps = spec.episode_steps if episode_steps is None else episode_steps
    num_episodes = -(-num_samples // steps)
    loop = PendulumClosedLoop(teacher, spec, noise_seed=seed)
    starts = spec.sample_initial_states(num_episodes, seed, speed_range=start_speed_range)
    parts = []
    for i, x0 in enumerate(tqdm(starts, desc=progress, disable=progress is None, leave=False,
                                unit="episode")):
        r = loop.rollout(x0, steps)
        parts.append((r.states, r.actions, r.times, np.full(steps, i), r.modes))
    states, actions, times, episodes, modes = (np.concatenate(p)[:num_samples]
                                               for p in zip(*parts))
    return Demonstrations(states, actions, times, episodes, teacher_mode=modes,
                          metadata=dict(metadata or {}))
