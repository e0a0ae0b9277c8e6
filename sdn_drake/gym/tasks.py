"""Tasks that no demonstration shows, for re-using identified modes: their rewards, starts and
the Drake system that keeps score.

A task says what is observed, what each control period earns and when an episode ends. The
:class:`TaskMonitor` LeafSystem runs it inside the diagram: every control period (at the
period's start, as gymnasium scores the state an action is taken in) it adds the period's
reward to the episode's return and advances the task's progress, both in discrete state; its
``observation`` port is what a learner sees. An environment's step reward is the return
gained over the step, so a step that holds an option for several periods earns what those
periods earned, and returns of raw-action and options learners are sums over the same
periods.
"""

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from sdn_drake.checks import Checked, at_least, positive, require
from sdn_drake.pendulum import GYM_PENDULUM, upright_error


@dataclass
class PendulumSwingUpTask(Checked):
    """Swing the pendulum up and hold it upright with a weaker motor than demonstrated.

    Reward per control period: ``(1 + cos θ_up) / 2`` (1 upright, 0 hanging; θ_up the angle from
    upright), so an episode's return is in [0, episode_steps]; spinning through the top earns
    about half of every period, holding upright all of it. Starts: gymnasium's distribution
    (angle uniform in [-π, π) from upright, speed uniform in ±1 rad/s). Observation:
    ``[cos θ_up, sin θ_up, θ̇]`` (gymnasium's encoding of the state; rad/s).

    Attributes:
        torque_limit: the motor's limit (N·m); the demonstrations had 2 N·m.
        episode_steps: control periods per episode (0.05 s each).
        start_speed_range: |θ̇(0)| bound (rad/s).
    """

    torque_limit: float = 1.5
    episode_steps: int = 200
    start_speed_range: float = GYM_PENDULUM.start_speed_range

    def validate(self):
        positive(self, "torque_limit", unit="N·m")
        at_least(self, 1, "episode_steps")
        require(self, self.start_speed_range >= 0, "start_speed_range", ">= 0 rad/s")

    name = "pendulum"
    num_positions = 1
    control_period = GYM_PENDULUM.control_period
    observation_size = 3

    def start(self, rng: np.random.Generator) -> np.ndarray:
        """A start state [θ (from hanging), θ̇] drawn from the task's distribution."""
        angle = GYM_PENDULUM.start_angle_range
        theta_up = rng.uniform(-angle, angle)
        theta_dot = rng.uniform(-self.start_speed_range, self.start_speed_range)
        return np.array([theta_up + math.pi, theta_dot])

    def score(self, state: np.ndarray, progress: int) -> tuple[float, int]:
        """(reward of one control period at ``state``, progress after it)."""
        return 0.5 * (1.0 + math.cos(float(upright_error(state[0])))), progress

    def observe(self, state: np.ndarray, progress: int) -> np.ndarray:
        theta_up = float(upright_error(state[0]))
        return np.array([math.cos(theta_up), math.sin(theta_up), state[1]])

    def finished(self, progress: int) -> bool:
        return False


@dataclass
class InspectionOrderTask(Checked):
    """Visit the table's components in an order the demonstrations never showed.

    Reward: +1 the first control period the tool point is within ``reach_tolerance`` of the
    hover point above the next component of ``order`` (the point the demonstrated goals put the
    tool at), 0 otherwise; the episode ends when every component has been reached in order, or
    after ``episode_seconds``; return in [0, len(order)]. Starts: the goal posture of a component
    other than the first to visit, drawn uniformly, with Gaussian noise of ``start_noise`` (rad,
    m) on every joint, at rest.
    Observation: ``[q (8), v (8), one-hot of the components reached so far (len(order) + 1)]``.

    Attributes:
        order: component indices (0-4, see ``InspectionSpec.components``) in the order to visit.
        episode_seconds: the longest episode (s).
        reach_tolerance: tool-to-hover-point distance that counts as reached (m).
        start_noise: standard deviation of the start posture's noise (rad, m).
    """

    order: list[int] = field(default_factory=lambda: [2, 0, 4, 1, 3])
    episode_seconds: float = 15.0
    reach_tolerance: float = 0.03
    start_noise: float = 0.05

    def validate(self):
        from sdn_drake.diagrams.inspection import DEFAULT_INSPECTION
        count = DEFAULT_INSPECTION.num_goals
        require(self, len(self.order) >= 1 and all(
            isinstance(i, int) and 0 <= i < count for i in self.order), "order",
            f"a non-empty list of component indices in [0, {count})")
        positive(self, "episode_seconds", unit="s")
        positive(self, "reach_tolerance", unit="m")
        require(self, self.start_noise >= 0, "start_noise", ">= 0 (rad, m)")

    name = "inspection"
    num_positions = 8

    @property
    def spec(self):
        from sdn_drake.diagrams.inspection import DEFAULT_INSPECTION
        return DEFAULT_INSPECTION

    @property
    def control_period(self) -> float:
        return self.spec.control_period

    @property
    def observation_size(self) -> int:
        return 16 + len(self.order) + 1

    @property
    def episode_steps(self) -> int:
        return int(round(self.episode_seconds / self.control_period))

    def start(self, rng: np.random.Generator) -> np.ndarray:
        goals = inspection_scene()[0]
        others = [c for c in range(len(goals)) if c != self.order[0]]
        q = goals[others[rng.integers(len(others))]] + rng.normal(0.0, self.start_noise, 8)
        return np.concatenate([q, np.zeros(8)])

    def score(self, state: np.ndarray, progress: int) -> tuple[float, int]:
        if self.finished(progress):
            return 0.0, progress
        _, targets, tool = inspection_scene()
        distance = np.linalg.norm(tool(state[:8])[0] - targets[self.order[progress]])
        return (1.0, progress + 1) if distance < self.reach_tolerance else (0.0, progress)

    def observe(self, state: np.ndarray, progress: int) -> np.ndarray:
        reached = np.zeros(len(self.order) + 1)
        reached[progress] = 1.0
        return np.concatenate([state, reached])

    def finished(self, progress: int) -> bool:
        return progress >= len(self.order)


@functools.cache
def inspection_scene():
    """(goal postures (5, 8), hover points (5, 3) m, tool forward kinematics), built once per
    process."""
    from sdn_drake.diagrams.inspection import DEFAULT_INSPECTION, ToolKinematics, inspection_goals
    spec = DEFAULT_INSPECTION
    targets = np.array([[*c.xy, spec.table_height + spec.hover_height] for c in spec.components])
    return inspection_goals(spec), targets, ToolKinematics()


class TaskMonitor(LeafSystem):
    """Keeps score of a task inside a diagram.

    Input ``state`` ([q, v] of the plant). Discrete state: ``[return, progress]``, updated
    every ``task.control_period`` from t = 0. Output ``observation``
    (``task.observation_size``): ``task.observe`` of the state and progress.
    """

    def __init__(self, task):
        super().__init__()
        self.task = task
        n = task.num_positions
        self.state_input_port = self.DeclareVectorInputPort("state", 2 * n)
        self._score = self.DeclareDiscreteState(2)
        self.DeclarePeriodicDiscreteUpdateEvent(task.control_period, 0.0, self._update)
        self.observation_output_port = self.DeclareVectorOutputPort(
            "observation", BasicVector(task.observation_size), self._observe)

    def _update(self, context, discrete_state):
        total, progress = context.get_discrete_state(self._score).get_value()
        reward, progress = self.task.score(self.state_input_port.Eval(context), int(progress))
        discrete_state.set_value(self._score, [total + reward, progress])

    def _observe(self, context, output):
        progress = int(context.get_discrete_state(self._score).get_value()[1])
        output.SetFromVector(self.task.observe(self.state_input_port.Eval(context), progress))

    def score(self, context) -> tuple[float, int]:
        """(return so far, progress) in this system's context."""
        total, progress = context.get_discrete_state(self._score).get_value()
        return float(total), int(progress)
