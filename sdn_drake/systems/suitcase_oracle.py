"""The oracle switch of the suitcase task: the two-mode PD law a perfect SDN would apply."""

from __future__ import annotations

import numpy as np

from sdn_drake.systems.sampled_law_controller import SampledLawController


class OracleSwitchController(SampledLawController):
    """Applies ``u = -kp (q - goal_m) - kd v`` (the suitcase family's law) with mode 0 (goal 0,
    the via point under the lip) until every arm joint is within ``tolerance`` (rad, m for the
    torso) of goal 0, then mode 1 (goal 1, above the case) for good.

    It reads the arm's state only (never the lid): the switch a perfect image SDN would make.
    Ports as :class:`~sdn_drake.systems.SampledLawController`: ``state`` [q, v] (16) in;
    ``action`` (desired accelerations), ``mode``, ``parameters`` out.
    """

    def __init__(self, spec, goals, tolerance: float = 0.05):
        goals = np.asarray(goals, dtype=float)
        if goals.shape != (2, spec.law_family().num_joints):
            raise ValueError(f"goals must have shape (2, {spec.law_family().num_joints}) "
                             f"(via point, open goal), got {goals.shape}")
        if not tolerance > 0:
            raise ValueError(f"tolerance must be > 0, got {tolerance}")
        super().__init__(spec.law_family(), goals, spec.control_period)
        self.goals = goals
        self.tolerance = tolerance

    def select_mode(self, context, state):
        active = int(context.get_discrete_state(self._mode).get_value()[0])
        near_via = np.max(np.abs(state[: self._n] - self.goals[0])) < self.tolerance
        return 1 if active == 1 or near_via else 0
