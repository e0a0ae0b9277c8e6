"""The inspection demonstrator: visits the goals in a fixed order with a joint-space PD law."""

import numpy as np

from sdn_drake.systems.sampled_law_controller import SampledLawController


class InspectionTeacher(SampledLawController):
    """Reaches goal k with ``u = -kp (q - goal_k) - kd v``; once every joint is within
    ``reached_tolerance`` of goal k (the arm has settled there), switches to goal k + 1 (mod K).

    The active goal is the ``mode`` discrete state (starts at 0). Ports as SampledLawController:
    ``state`` [q, v] in; ``action`` (desired accelerations), ``mode``, ``parameters`` out.
    """

    def __init__(self, spec, goals):
        family = spec.law_family()
        goals = np.asarray(goals, dtype=float)
        super().__init__(family, goals, spec.control_period)   # packed parameters = goal
        self.goals = goals
        self.tolerance = spec.reached_tolerance

    def select_mode(self, context, state):
        active = int(context.get_discrete_state(self._mode).get_value()[0])
        q = state[: self._n]
        if np.max(np.abs(q - self.goals[active])) < self.tolerance:
            return (active + 1) % len(self.goals)
        return active
