"""Drake LeafSystems that run learned checkpoints (numpy only; no torch in the hot path)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from sdn_drake.checkpoint import CheckpointError
from sdn_drake.policy import Policy
from sdn_drake.systems.sampled_law_controller import SampledLawController


def _as_policy(checkpoint) -> Policy:
    return checkpoint if isinstance(checkpoint, Policy) else Policy(checkpoint)


class SdnController(SampledLawController):
    """The learned hybrid controller: the SDN's switch picks a mode, that mode's PID law acts.

    Works for any SDN checkpoint; the checkpoint says what the switch reads. Ports: ``state`` in
    ([q, v], Drake order); for image checkpoints also ``image`` in (an ImageRgba8U, e.g. an
    RgbdSensor's colour image); ``action``, ``mode`` and ``parameters`` out (see
    :class:`SampledLawController`), sampled at ``period`` seconds (default: the law family's
    ``dt``).

    Args:
        checkpoint: a path, or a :class:`~sdn_drake.policy.Policy` loaded from one.
    """

    def __init__(self, checkpoint, period: float | None = None):
        policy = _as_policy(checkpoint)
        if policy.kind != "sdn":
            raise CheckpointError(f"{policy.path}: SdnController needs an sdn checkpoint, got "
                                  f"{policy.kind!r}")
        super().__init__(policy.family, policy.mode_table,
                         policy.family.dt if period is None else period)
        self.policy = policy
        self.image_input_port = None
        if policy.observation == "image":
            from pydrake.common.value import AbstractValue
            from pydrake.systems.sensors import ImageRgba8U

            size = policy._cnn.image_size
            self.image_input_port = self.DeclareAbstractInputPort(
                "image", AbstractValue.Make(ImageRgba8U(size, size)))
            return
        self._layers = policy._mlp.layers
        self._mean, self._std = policy._mean, policy._std
        self._periodic = policy.periodic

    def select_mode(self, context, state):
        if self.image_input_port is not None:
            image = self.image_input_port.Eval(context)
            return self.policy.image_mode(np.asarray(image.data)[:, :, :3])
        n = self._n
        if self._periodic:
            h = np.concatenate((np.cos(state[:n]), np.sin(state[:n]), state[n:]))
        else:
            h = state
        h = (h - self._mean) / self._std
        last = len(self._layers) - 1
        for i, (w, b) in enumerate(self._layers):
            h = w @ h + b
            if i < last:
                h = np.maximum(h, 0.0)
        return int(h.argmax())


class PolicyController(LeafSystem):
    """A sampled (zero-order-hold) controller for baseline checkpoints (fc, mdn).

    Ports: ``state`` in; ``action`` out (N·m) and ``mode`` out (MDN: the most probable
    component; FC: always 0).
    """

    def __init__(self, checkpoint, period: float | None = None):
        super().__init__()
        self.policy = _as_policy(checkpoint)
        if self.policy.observation != "state":
            raise CheckpointError(f"{self.policy.path}: PolicyController runs state-input "
                                  f"baselines; this is an image {self.policy.kind!r} model")
        n = self.policy.num_joints
        period = self.policy.family.dt if period is None else period
        self.DeclareVectorInputPort("state", 2 * n)
        self._action = self.DeclareDiscreteState(n)
        self._mode = self.DeclareDiscreteState(1)
        self.DeclareInitializationDiscreteUpdateEvent(self._update)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("action", self._action)
        self.DeclareStateOutputPort("mode", self._mode)

    def _update(self, context, discrete_state):
        x = self.get_input_port(0).Eval(context)
        discrete_state.set_value(self._action, self.policy.action(x))
        discrete_state.set_value(self._mode, [self.policy.mode(x)])


def controller_for(checkpoint, period: float | None = None):
    """The Drake controller for any checkpoint: SdnController for sdn, else PolicyController."""
    policy = _as_policy(checkpoint)
    return (SdnController if policy.kind == "sdn" else PolicyController)(policy, period)
