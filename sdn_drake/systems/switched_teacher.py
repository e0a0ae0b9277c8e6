"""A demonstrator whose mode is a function of the state: any hybrid PID controller given as a
table of laws and a switch."""

from typing import Callable

import numpy as np

from sdn_drake.laws import PidLawFamily
from sdn_drake.systems.sampled_law_controller import SampledLawController


class SwitchedLawTeacher(SampledLawController):
    """Applies law ``switch(state)`` of ``mode_parameters`` every ``period`` s, plus Gaussian
    action noise of standard deviation ``action_noise`` (per joint, in the family's units)
    before saturation.

    Args:
        family: the PID law family of the laws.
        mode_parameters: (K, num_learned) packed parameters, one row per mode.
        switch: a function of a batch of states (B, 2n) -> (B,) mode indices (a module-level
            function, so that the teacher can be rebuilt in worker processes).
        period: control period (s); default the family's ``dt``.
        action_noise: noise standard deviation (0: a noise-free demonstrator).
        seed: seed of the noise (drawn in sample order).
    """

    def __init__(self, family: PidLawFamily, mode_parameters, switch: Callable,
                 period: float | None = None, action_noise: float = 0.0, seed: int = 0):
        super().__init__(family, mode_parameters, family.dt if period is None else period)
        if action_noise < 0:
            raise ValueError(f"action_noise must be >= 0, got {action_noise}")
        self.switch = switch
        self.action_noise = float(action_noise)
        self._rng = np.random.default_rng(seed)

    def select_mode(self, context, state):
        return int(self.switch(np.asarray(state)[None])[0])

    def perturbation(self, context):
        if self.action_noise == 0.0:
            return 0.0
        return self.action_noise * self._rng.standard_normal(self.family.num_actions)
