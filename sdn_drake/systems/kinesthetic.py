"""Kinesthetic suitcase demonstrations: a guiding hand modelled as a shifting equilibrium.

A person guiding the back-drivable arm by hand is modelled with the equilibrium-point
hypothesis of motor control (Feldman; Bizzi): the hand acts on the arm as a spring-damper about
an equilibrium posture, and the person shifts that equilibrium. Here it is first the via point
under the suitcase's lip and, as soon as the tool arrives under the lip (every joint within the
episode's ``switch_distance`` of the via point), the goal above the case, which lifts the lid.
The hand starts lifting while the arm is still arriving: it never rests under the lip, so every
frame that shows the tool there is already one of the opening. :class:`DemonstrationPlan` is one
such motion (per-episode via point, goal, switch distance and hand stiffness);
:class:`KinestheticDemonstrator` applies it in the contact simulation: every control period it
emits the desired acceleration

    u = stiffness (e - q) - damping v

about the current equilibrium e, held until the next sample, and the demonstration phase (0:
moving under the lip, 1: opening; evaluation only). The hand's stiffness varies per episode
around the law's and the lid's weight on the tool is unknown to the computed torque, so the
record is close to, not exactly, a switching PD law, whether a row's action is the hand's u
(``action_source="command"``, what the suitcase pipeline learns from) or the arm's measured
acceleration (``"motion"``, the recorder's default, which also holds the lid's weight).
Units: rad, rad/s, rad/s^2 (m, m/s, m/s^2 for the torso), s; stiffness 1/s^2, damping 1/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from sdn_drake.checks import Checked, non_negative, positive, require

MOVE_UNDER_LIP = 0
OPEN_LID = 1


@dataclass(frozen=True)
class DemonstrationPlan:
    """One kinesthetic motion: the hand pulls the arm from ``start`` towards ``via`` until every
    arm joint is within ``switch_distance`` (rad, m for the torso) of it, then towards
    ``goal``, with ``stiffness`` (1/s^2) and ``damping`` (1/s). Positions in rad (m for the
    torso)."""

    start: np.ndarray            # (n,)
    via: np.ndarray              # (n,)
    goal: np.ndarray             # (n,)
    switch_distance: float
    stiffness: float
    damping: float

    def __post_init__(self):
        n = len(self.start)
        for name in ("via", "goal"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"DemonstrationPlan.{name} must have shape ({n},), got "
                                 f"{np.shape(getattr(self, name))}")
        for name, unit in (("switch_distance", "rad"), ("stiffness", "1/s^2"),
                           ("damping", "1/s")):
            if not getattr(self, name) > 0:
                raise ValueError(f"DemonstrationPlan.{name} must be > 0 {unit}, got "
                                 f"{getattr(self, name)}")

    def arrived(self, q) -> bool:
        """Whether the tool has arrived under the lip: every joint of ``q`` within
        ``switch_distance`` of the via point (the hand then starts opening)."""
        return bool(np.max(np.abs(np.asarray(q) - self.via)) < self.switch_distance)

    def action(self, phase: int, q, v) -> np.ndarray:
        """The hand's desired acceleration in ``phase`` (0 towards the via point, 1 towards the
        goal) for the arm state ``q``, ``v``."""
        target = self.goal if phase == OPEN_LID else self.via
        return self.stiffness * (target - np.asarray(q)) - self.damping * np.asarray(v)


@dataclass(frozen=True)
class DemonstrationNoise(Checked):
    """Per-episode variation of the kinesthetic demonstrations (rad) and their length (s)."""

    switch_distance: tuple[float, float] = (0.08, 0.14)  # rad, uniform: "arrived under the lip"
    stiffness_scale: tuple[float, float] = (0.9, 1.1)    # uniform, times the law's kp
    via_noise: float = 0.01                              # rad, Gaussian on the via point
    goal_noise: float = 0.02                             # rad, Gaussian on the goal
    episode_time: float = 5.0                            # s, each demonstration's length

    def validate(self):
        for name in ("switch_distance", "stiffness_scale"):
            low, high = getattr(self, name)
            require(self, 0 < low <= high < math.inf, name,
                    "(low, high) with 0 < low <= high, finite")
        non_negative(self, "via_noise", "goal_noise", unit="rad")
        positive(self, "episode_time", unit="s")


def sample_plan(start, goals, rng: np.random.Generator, kp: float, kd: float,
                noise: DemonstrationNoise = DemonstrationNoise()) -> DemonstrationPlan:
    """A plan from ``start`` through ``goals[0]`` (via point) to ``goals[1]`` (goal), both
    perturbed, with a random switch distance. The hand's stiffness is ``kp`` (1/s^2) times a
    random scale, its damping ``kd`` (1/s) times the scale's square root (the law's damping
    ratio)."""
    goals = np.asarray(goals, dtype=float)
    start = np.asarray(start, dtype=float)
    if goals.ndim != 2 or goals.shape[0] != 2 or goals.shape[1] != len(start):
        raise ValueError(f"goals must have shape (2, {len(start)}) (via, goal), got "
                         f"{goals.shape}")
    n = len(start)
    scale = rng.uniform(*noise.stiffness_scale)
    return DemonstrationPlan(
        start=start, via=goals[0] + rng.normal(0.0, noise.via_noise, n),
        goal=goals[1] + rng.normal(0.0, noise.goal_noise, n),
        switch_distance=rng.uniform(*noise.switch_distance), stiffness=kp * scale,
        damping=kd * math.sqrt(scale))


class KinestheticDemonstrator(LeafSystem):
    """Applies a :class:`DemonstrationPlan` (an abstract parameter: set it per episode with
    :meth:`set_plan`), sampled every ``period`` s.

    Ports: ``state`` [q, v] (2n) in; ``action`` (n, desired accelerations, held over
    [t_k, t_k+1)) and ``phase`` (1: 0 moving under the lip, 1 opening; evaluation only) out.
    The phase is discrete state: the hand switches once, at the first sample where the arm
    has arrived under the lip.
    """

    def __init__(self, num_joints: int, period: float):
        super().__init__()
        if num_joints < 1:
            raise ValueError(f"num_joints must be >= 1, got {num_joints}")
        if not period > 0:
            raise ValueError(f"period must be > 0 s, got {period}")
        self._n = num_joints
        self.period = period
        self.state_input_port = self.DeclareVectorInputPort("state", 2 * num_joints)
        zeros = np.zeros(num_joints)
        self._plan = self.DeclareAbstractParameter(AbstractValue.Make(DemonstrationPlan(
            zeros, zeros, zeros, 1.0, 1.0, 1.0)))
        self._action = self.DeclareDiscreteState(num_joints)
        self._phase = self.DeclareDiscreteState(1)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.action_output_port = self.DeclareStateOutputPort("action", self._action)
        self.phase_output_port = self.DeclareStateOutputPort("phase", self._phase)

    def set_plan(self, context, plan: DemonstrationPlan):
        """Sets this episode's plan in the demonstrator's (sub)context."""
        if len(plan.start) != self._n:
            raise ValueError(f"plan has {len(plan.start)} joints, the demonstrator {self._n}")
        context.get_mutable_abstract_parameter(self._plan).set_value(plan)

    def plan(self, context) -> DemonstrationPlan:
        return context.get_abstract_parameter(self._plan).get_value()

    def _update(self, context, discrete_state):
        plan = self.plan(context)
        x = self.state_input_port.Eval(context)
        q, v = x[: self._n], x[self._n:]
        phase = int(context.get_discrete_state(self._phase).get_value()[0])
        if phase == MOVE_UNDER_LIP and plan.arrived(q):
            phase = OPEN_LID
        discrete_state.set_value(self._action, plan.action(phase, q, v))
        discrete_state.set_value(self._phase, [phase])
