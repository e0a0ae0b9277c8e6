"""The identified modes as options: a controller that applies the mode an outside scheduler
picks (a reinforcement learner, a planner), each mode's law with the checkpoint's parameters."""

import dataclasses

from sdn_drake.checkpoint import CheckpointError
from sdn_drake.systems.learned import as_policy
from sdn_drake.systems.sampled_law_controller import SampledLawController


class OptionLawController(SampledLawController):
    """Applies the law of the SDN mode given on its ``option`` input port.

    Every ``period`` seconds (default the family's ``dt``) it reads ``option`` (1: the mode
    index, a whole number in [0, K)) and ``state`` ([q, v]), and holds that mode's law output,
    the checkpoint's parameters unchanged, in ``action``; ``mode`` and ``parameters`` as
    :class:`~sdn_drake.systems.SampledLawController`. The switch of the checkpoint is not used:
    the scheduler outside is the switch.

    Args:
        checkpoint: a path, or a :class:`~sdn_drake.policy.Policy`, of an SDN.
        action_limit: the actuator limit the laws saturate at (the plant's, N·m or rad/s²),
            replacing the family's: the plant that runs the options may differ from the one
            that was demonstrated; None keeps the family's.
        period: the sample period (s); default the family's ``dt``.
    """

    def __init__(self, checkpoint, action_limit: float | None = None,
                 period: float | None = None):
        policy = as_policy(checkpoint)
        if policy.model != "sdn":
            raise CheckpointError(f"{policy.path}: options are the modes of an sdn "
                                  f"checkpoint, got {policy.model!r}")
        family = policy.family
        if action_limit is not None:
            family = dataclasses.replace(family, action_limit=float(action_limit),
                                         action_limits=[])
        super().__init__(family, policy.mode_table, family.dt if period is None else period)
        self.policy = policy
        self.option_input_port = self.DeclareVectorInputPort("option", 1)

    def select_mode(self, context, state):
        value = float(self.option_input_port.Eval(context)[0])
        option = int(round(value))
        if option != value or not 0 <= option < self.num_modes:
            raise ValueError(f"OptionLawController {self.get_name()!r}: input port 'option' "
                             f"must hold a mode in [0, {self.num_modes}), got {value}")
        return option
