"""Drake LeafSystems that run learned checkpoints (numpy only; no torch in the hot path)."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from sdn_drake.checkpoint import CheckpointError
from sdn_drake.policy import Policy
from sdn_drake.systems.sampled_law_controller import SampledLawController


def as_policy(checkpoint) -> Policy:
    """A Policy from a checkpoint path, or the Policy itself."""
    return checkpoint if isinstance(checkpoint, Policy) else Policy(checkpoint)


class LawPolicyController(SampledLawController):
    """Any checkpoint that predicts PID law parameters (an SDN, or a regressor or MDN with
    ``target="law"``) as a sampled controller: every period the model reads its observation
    and the law with the predicted parameters acts on the state, through the one PID code of
    :class:`SampledLawController`.

    Ports: ``state`` in ([q, v], Drake order); for image checkpoints also ``image`` in (an
    ImageRgba8U, e.g. an RgbdSensor's colour image); ``action``, ``mode`` (SDN: the active
    mode; MDN: the most probable component; regressor: 0) and ``parameters`` out, sampled at
    ``period`` seconds (default: the law family's ``dt``). A non-finite state or a wrong image
    stops the simulation with an error naming the port.

    Args:
        checkpoint: a path, or a :class:`~sdn_drake.policy.Policy` loaded from one.
    """

    def __init__(self, checkpoint, period: float | None = None):
        policy = as_policy(checkpoint)
        if policy.target != "law":
            raise CheckpointError(f"{policy.path}: a {policy.model!r} checkpoint that predicts "
                                  "actions has no law parameters; use PolicyController")
        table = policy.mode_table if policy.model == "sdn" else np.zeros(
            (policy.num_modes, policy.family.num_learned))
        super().__init__(policy.family, table, policy.family.dt if period is None else period,
                         table_laws=policy.model == "sdn")
        self.policy = policy
        self.image_input_port = None
        if policy.observation == "image":
            size = policy.image_size
            self.image_input_port = self.DeclareAbstractInputPort(
                "image", AbstractValue.Make(ImageRgba8U(size, size)))

    def select_law(self, context, state):
        if self.image_input_port is None:
            # The state port has 2n entries and _update has checked that they are finite,
            # so the policy has nothing left to check.
            return self.policy.mode_and_law_parameters(state, checked=True)
        try:
            return self.policy.mode_and_law_parameters(
                np.asarray(self.image_input_port.Eval(context).data))
        except ValueError as err:
            raise ValueError(f"{type(self).__name__} {self.get_name()!r}: input port "
                             f"'image': {err}") from err


class SdnController(LawPolicyController):
    """The learned hybrid controller: the SDN's switch picks a mode, that mode's PID law acts.

    Works for any SDN checkpoint; the checkpoint says what the switch reads. Ports as
    :class:`LawPolicyController`; ``parameters`` is the active mode's column of the bias-free
    layer.

    Args:
        checkpoint: a path, or a :class:`~sdn_drake.policy.Policy` loaded from one.
    """

    def __init__(self, checkpoint, period: float | None = None):
        policy = as_policy(checkpoint)
        if policy.model != "sdn":
            raise CheckpointError(f"{policy.path}: SdnController needs an sdn checkpoint, got "
                                  f"{policy.model!r}")
        super().__init__(policy, period)


class PolicyController(LeafSystem):
    """A sampled (zero-order-hold) controller for state-input baseline checkpoints (regressor,
    mdn).

    Ports: ``state`` in; ``action`` out and ``mode`` out (MDN: the most probable component;
    regressor: always 0).
    """

    def __init__(self, checkpoint, period: float | None = None):
        super().__init__()
        self.policy = as_policy(checkpoint)
        if self.policy.observation != "state":
            raise CheckpointError(f"{self.policy.path}: PolicyController runs state-input "
                                  f"baselines; this is an image {self.policy.model!r} model")
        n = self.policy.num_joints
        period = self.policy.family.dt if period is None else period
        self.state_input_port = self.DeclareVectorInputPort("state", 2 * n)
        self._action = self.DeclareDiscreteState(n)
        self._mode = self.DeclareDiscreteState(1)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.action_output_port = self.DeclareStateOutputPort("action", self._action)
        self.mode_output_port = self.DeclareStateOutputPort("mode", self._mode)

    def _update(self, context, discrete_state):
        x = self.state_input_port.Eval(context)
        try:
            action, mode = self.policy.action(x), self.policy.mode(x)
        except ValueError as err:
            raise ValueError(f"PolicyController {self.get_name()!r}: input port 'state': "
                             f"{err}") from err
        discrete_state.set_value(self._action, action)
        discrete_state.set_value(self._mode, [mode])


def controller_for(checkpoint, period: float | None = None):
    """The Drake controller for any checkpoint: SdnController for an SDN, LawPolicyController
    for an image baseline that predicts law parameters, else PolicyController."""
    policy = as_policy(checkpoint)
    if policy.model == "sdn":
        return SdnController(policy, period)
    if policy.observation == "image" and policy.target == "law":
        return LawPolicyController(policy, period)
    return PolicyController(policy, period)
