"""Kinesthetic suitcase demonstrations: smooth human-like joint motions, not a PID law.

A person guiding the arm by hand moves it along minimum-jerk segments (Flash & Hogan): from the
start posture to a via point under the suitcase's lip, a short pause, then up to a goal above the
case, which lifts the lid. :class:`DemonstrationPlan` is one such motion (per-episode timing,
via point, goal and a smooth path deviation); :class:`KinestheticDemonstrator` makes the arm
follow it in the contact simulation: every control period it emits the desired acceleration

    u = a_ref(t) + kp_track (q_ref(t) - q) + kd_track (v_ref(t) - v)

(stiff tracking: the person's hand), held until the next sample, and the demonstration phase
(0: moving under the lip, 1: opening). Units: rad, rad/s, rad/s^2 (m, m/s, m/s^2 for the
torso), s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

MOVE_UNDER_LIP = 0
OPEN_LID = 1


def minimum_jerk(s):
    """Minimum-jerk profile on s in [0, 1]: value, d/ds, d2/ds2 (clipped outside)."""
    s = np.clip(s, 0.0, 1.0)
    return (10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4,
            60 * s - 180 * s**2 + 120 * s**3)


def _bump(s):
    """64 s^3 (1 - s)^3 on [0, 1] (peak 1 at s = 1/2; zero value, slope and curvature at both
    ends, so a deviation scaled by it joins the segments smoothly): value, d/ds, d2/ds2."""
    s = np.clip(s, 0.0, 1.0)
    u = 1.0 - s
    return (64 * s**3 * u**3, 192 * (s**2 * u**3 - s**3 * u**2),
            384 * (s * u**3 - 3 * s**2 * u**2 + s**3 * u))


@dataclass(frozen=True)
class DemonstrationPlan:
    """One kinesthetic motion: start -> via (``reach_time`` s), pause (``pause_time`` s),
    via -> goal (``open_time`` s), then hold the goal. Each segment is minimum-jerk plus
    ``deviation`` (n) times a smooth bump, so the path is not the straight joint-space line.
    Positions in rad (m for the torso), times in s."""

    start: np.ndarray            # (n,)
    via: np.ndarray              # (n,)
    goal: np.ndarray             # (n,)
    reach_time: float
    pause_time: float
    open_time: float
    reach_deviation: np.ndarray  # (n,)
    open_deviation: np.ndarray   # (n,)

    def __post_init__(self):
        n = len(self.start)
        for name in ("via", "goal", "reach_deviation", "open_deviation"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"DemonstrationPlan.{name} must have shape ({n},), got "
                                 f"{np.shape(getattr(self, name))}")
        for name in ("reach_time", "open_time"):
            if not getattr(self, name) > 0:
                raise ValueError(f"DemonstrationPlan.{name} must be > 0 s")
        if self.pause_time < 0:
            raise ValueError("DemonstrationPlan.pause_time must be >= 0 s")

    @property
    def open_start(self) -> float:
        """Time (s) the opening segment starts: phase 1 from then on."""
        return self.reach_time + self.pause_time

    @property
    def motion_end(self) -> float:
        return self.open_start + self.open_time

    def phase(self, t: float) -> int:
        return OPEN_LID if t >= self.open_start else MOVE_UNDER_LIP

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference position, velocity and acceleration at time ``t`` (s)."""
        if t < self.reach_time:
            a, b, duration, deviation, s = self.start, self.via, self.reach_time, \
                self.reach_deviation, t / self.reach_time
        elif t < self.open_start:
            return self.via.copy(), np.zeros_like(self.via), np.zeros_like(self.via)
        else:
            a, b, duration, deviation, s = self.via, self.goal, self.open_time, \
                self.open_deviation, (t - self.open_start) / self.open_time
        p, dp, ddp = minimum_jerk(s)
        h, dh, ddh = _bump(s)
        q = a + (b - a) * p + deviation * h
        v = ((b - a) * dp + deviation * dh) / duration
        acc = ((b - a) * ddp + deviation * ddh) / duration**2
        return q, v, acc


@dataclass(frozen=True)
class DemonstrationNoise:
    """Per-episode variation of the kinesthetic demonstrations (s, rad)."""

    reach_time: tuple[float, float] = (1.2, 1.8)    # s, uniform
    pause_time: tuple[float, float] = (0.1, 0.4)    # s, uniform
    open_time: tuple[float, float] = (1.8, 2.6)     # s, uniform
    via_noise: float = 0.01                         # rad, Gaussian on the via point
    goal_noise: float = 0.03                        # rad, Gaussian on the goal
    reach_deviation: float = 0.02                   # rad, Gaussian path bump, reaching
    open_deviation: float = 0.05                    # rad, Gaussian path bump, opening
    hold_time: float = 0.6                          # s, the goal held at the end


def sample_plan(start, goals, rng: np.random.Generator,
                noise: DemonstrationNoise = DemonstrationNoise()) -> DemonstrationPlan:
    """A plan from ``start`` through ``goals[0]`` (via point) to ``goals[1]`` (goal), both
    perturbed, with random timing and path deviations."""
    goals = np.asarray(goals, dtype=float)
    start = np.asarray(start, dtype=float)
    if goals.ndim != 2 or goals.shape[0] != 2 or goals.shape[1] != len(start):
        raise ValueError(f"goals must have shape (2, {len(start)}) (via, goal), got "
                         f"{goals.shape}")
    n = len(start)
    return DemonstrationPlan(
        start=start, via=goals[0] + rng.normal(0.0, noise.via_noise, n),
        goal=goals[1] + rng.normal(0.0, noise.goal_noise, n),
        reach_time=rng.uniform(*noise.reach_time), pause_time=rng.uniform(*noise.pause_time),
        open_time=rng.uniform(*noise.open_time),
        reach_deviation=rng.normal(0.0, noise.reach_deviation, n),
        open_deviation=rng.normal(0.0, noise.open_deviation, n))


class KinestheticDemonstrator(LeafSystem):
    """Follows a :class:`DemonstrationPlan` (an abstract parameter: set it per episode with
    :meth:`set_plan`) with stiff tracking, sampled every ``period`` s.

    Ports: ``state`` [q, v] (2n) in; ``action`` (n, desired accelerations, held over
    [t_k, t_k+1)) and ``phase`` (1: 0 moving under the lip, 1 opening; evaluation only) out.
    ``kp`` (1/s^2) and ``kd`` (1/s) are the tracking gains of the guiding hand.
    """

    def __init__(self, num_joints: int, period: float, kp: float = 100.0, kd: float = 20.0):
        super().__init__()
        if num_joints < 1:
            raise ValueError(f"num_joints must be >= 1, got {num_joints}")
        if not period > 0:
            raise ValueError(f"period must be > 0 s, got {period}")
        self._n = num_joints
        self.period, self.kp, self.kd = period, kp, kd
        self.state_input_port = self.DeclareVectorInputPort("state", 2 * num_joints)
        zeros = np.zeros(num_joints)
        self._plan = self.DeclareAbstractParameter(AbstractValue.Make(DemonstrationPlan(
            zeros, zeros, zeros, 1.0, 0.0, 1.0, zeros, zeros)))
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
        t = context.get_time()
        x = self.state_input_port.Eval(context)
        q, v = x[: self._n], x[self._n:]
        q_ref, v_ref, a_ref = plan.reference(t)
        discrete_state.set_value(self._action,
                                 a_ref + self.kp * (q_ref - q) + self.kd * (v_ref - v))
        discrete_state.set_value(self._phase, [plan.phase(t)])
