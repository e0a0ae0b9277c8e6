"""Drake LeafSystems that run learned checkpoints (numpy only; no torch in the hot path)."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem
from pydrake.systems.primitives import MultilayerPerceptron, PerceptronActivationType
from pydrake.systems.sensors import ImageRgba8U

from sdn_drake.checkpoint import CheckpointError
from sdn_drake.policy import Policy
from sdn_drake.systems.sampled_law_controller import SampledLawController

SWITCH_RULES = ("argmax", "sample")


def check_switch(switch: str, seed: int):
    """ValueError unless ``switch`` is one of SWITCH_RULES and ``seed`` a whole number >= 0."""
    if switch not in SWITCH_RULES:
        raise ValueError(f"switch must be one of {SWITCH_RULES}, got {switch!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a whole number >= 0, got {seed!r}")


def as_policy(checkpoint) -> Policy:
    """A Policy from a checkpoint path, or the Policy itself."""
    return checkpoint if isinstance(checkpoint, Policy) else Policy(checkpoint)


class SwitchPerceptron:
    """A state SDN's switch network as Drake's MultilayerPerceptron (C++), for a controller's
    step: one call where the numpy evaluation of :class:`~sdn_drake.policy.Policy` makes about
    ten (each numpy call costs about a microsecond whatever its size).

    It reads the state ``[q, v]`` itself: the periodic joints go through the MLP's own
    ``[sin q, cos q]`` input transform, and the features' standardisation is folded into the
    first layer. :meth:`logits` equals ``Policy.switch_logits`` to about 1e-14 (C++ sums in
    another order and the fold rounds differently), not bit for bit. Drake's MLP has no
    product features, so an encoder with ``quadratic`` features raises ValueError.

    Attributes: ``system`` (the MultilayerPerceptron) and ``context`` (holding the weights).
    It keeps one context and scratch buffers: not thread-safe, use one per thread.
    """

    def __init__(self, policy: Policy):
        if policy.model != "sdn":
            raise ValueError(f"{policy.path}: SwitchPerceptron needs an sdn checkpoint, got "
                             f"{policy.model!r}")
        encoder = policy.state_encoder
        if encoder.quadratic:
            raise ValueError(f"{policy.path}: Drake's MultilayerPerceptron has no product "
                             "features; this encoder's features are quadratic")
        n = policy.num_joints
        periodic = np.asarray(policy.family.wrap_mask, dtype=bool)
        first = np.asarray(encoder.layers[0][0]).T / encoder.std      # (H, D) on raw features
        first_bias = encoder.layers[0][1] - first @ encoder.mean
        self.system = MultilayerPerceptron(
            [*periodic.tolist(), *[False] * n], [w.shape[1] for w, _ in encoder.layers],
            [PerceptronActivationType.kReLU] * (len(encoder.layers) - 1)
            + [PerceptronActivationType.kIdentity])
        self.context = self.system.CreateDefaultContext()
        self.system.SetWeights(self.context, 0, first[:, _perceptron_input_order(periodic)])
        self.system.SetBiases(self.context, 0, first_bias)
        for i, (w_t, b) in enumerate(encoder.layers[1:], start=1):
            self.system.SetWeights(self.context, i, np.asarray(w_t).T)
            self.system.SetBiases(self.context, i, b)
        self._state = np.zeros((2 * n, 1), order="F")
        self._logits = np.zeros((policy.num_modes, 1), order="F")

    def _evaluate(self, state: np.ndarray) -> np.ndarray:
        self._state[:, 0] = state
        self.system.BatchOutput(self.context, self._state, self._logits)
        return self._logits

    def logits(self, state: np.ndarray) -> np.ndarray:
        """The switch logits (K,) of one state (2n,); the state is not checked."""
        return self._evaluate(state)[:, 0].copy()

    def mode(self, state: np.ndarray, gumbel=None) -> int:
        """The argmax mode of one state (2n,), of the logits plus ``gumbel`` (K,) where given
        (a mode drawn from the switch's probabilities); the state is not checked."""
        logits = self._evaluate(state)[:, 0]
        return int(logits.argmax() if gumbel is None else (logits + gumbel).argmax())


def _perceptron_input_order(periodic: np.ndarray) -> list[int]:
    """For each input of Drake's MLP on the state [q, v] (``[sin q_i, cos q_i]`` for a
    periodic joint, ``q_i`` otherwise, then ``v``), its index in the policy's features
    ``[cos q_w, sin q_w, q_r, v]`` (see :class:`~sdn_drake.features.StateFeatureMap`)."""
    num_periodic = int(periodic.sum())
    order, wrapped, plain = [], 0, 0
    for is_periodic in periodic:
        if is_periodic:
            order += [num_periodic + wrapped, wrapped]
            wrapped += 1
        else:
            order.append(2 * num_periodic + plain)
            plain += 1
    return order + list(range(2 * num_periodic + plain, 2 * num_periodic + plain + len(periodic)))


class LawPolicyController(SampledLawController):
    """Any checkpoint that predicts PID law parameters (an SDN, or a regressor or MDN with
    ``target="law"``) as a sampled controller: every period the model reads its observation
    and the law with the predicted parameters acts on the state, through the one PID code of
    :class:`SampledLawController`.

    Ports: ``state`` in ([q, v], Drake order); for image checkpoints also ``image`` in (an
    ImageRgba8U, e.g. an RgbdSensor's colour image); ``action``, ``mode`` (SDN: the active
    mode; MDN: the component applied; regressor: 0) and ``parameters`` out, sampled at
    ``period`` seconds (default: the law family's ``dt``). A non-finite state or a wrong image
    stops the simulation with an error naming the port.

    Args:
        checkpoint: a path, or a :class:`~sdn_drake.policy.Policy` loaded from one.
        switch: ``"argmax"`` (default) applies the most probable mode (MDN: component) at
            every sample; ``"sample"`` draws it from the switch's probabilities, the SDN's
            own density over modes (Gumbel-max). The draw at sample k (t = k period) is a
            function of ``(seed, stream, k)`` alone, ``stream`` being a numeric parameter of
            the context (default 0; :meth:`set_draw_stream`), so a simulation from t = 0
            repeats exactly and does not depend on what ran before it, and episodes given
            different streams draw independently.
        seed: the draws' seed (``switch="sample"``).
    """

    def __init__(self, checkpoint, period: float | None = None, switch: str = "argmax",
                 seed: int = 0):
        policy = as_policy(checkpoint)
        if policy.target != "law":
            raise CheckpointError(f"{policy.path}: a {policy.model!r} checkpoint that predicts "
                                  "actions has no law parameters; use PolicyController")
        check_switch(switch, seed)
        if switch == "sample" and not policy.has_switch:
            raise ValueError(f"{policy.path}: switch='sample' needs a checkpoint with a switch "
                             f"(sdn or mdn); a {policy.model!r} has no switch")
        table = policy.mode_table if policy.model == "sdn" else np.zeros(
            (policy.num_modes, policy.family.num_learned))
        super().__init__(policy.family, table, policy.family.dt if period is None else period,
                         table_laws=policy.model == "sdn")
        self.policy = policy
        self.switch, self.seed = switch, int(seed)
        self._draw_stream = self.DeclareNumericParameter(BasicVector([0.0]))
        # A state SDN's switch runs in Drake's C++ MLP at every step where it can.
        self._switch = (SwitchPerceptron(policy) if policy.model == "sdn"
                        and policy.observation == "state"
                        and not policy.state_encoder.quadratic else None)
        self.image_input_port = None
        if policy.observation == "image":
            size = policy.image_size
            self.image_input_port = self.DeclareAbstractInputPort(
                "image", AbstractValue.Make(ImageRgba8U(size, size)))

    def set_draw_stream(self, context, stream: int):
        """Sets the stream of the mode draws in ``context`` (this system's context, or the
        root context of a diagram holding it): a whole number >= 0, e.g. the episode's index,
        so that episodes draw independently."""
        if isinstance(stream, bool) or not isinstance(stream, (int, np.integer)) \
                or not 0 <= stream < 2 ** 52:
            raise ValueError(f"stream must be a whole number in [0, 2**52), got {stream!r}")
        try:                        # never another system's parameter 0 (a plant's mass, say)
            self.ValidateContext(context)
            mine = context
        except RuntimeError:
            try:
                mine = self.GetMyMutableContextFromRoot(context)
            except RuntimeError as err:
                raise ValueError("set_draw_stream needs this controller's context or the root "
                                 "context of its diagram, not another system's") from err
        mine.get_mutable_numeric_parameter(self._draw_stream).SetAtIndex(0, float(stream))

    def gumbel(self, context) -> np.ndarray | None:
        """The standard Gumbel noise (K,) added to the switch logits at this sample (None for
        ``switch="argmax"``): drawn from ``(seed, stream, k)``, k the sample's index
        ``t / period``."""
        if self.switch == "argmax":
            return None
        k = int(round(context.get_time() / self.period))
        stream = int(context.get_numeric_parameter(self._draw_stream).GetAtIndex(0))
        return np.random.default_rng((self.seed, stream, k)).gumbel(size=self.policy.num_modes)

    def select_law(self, context, state):
        # A state observation needs no checks: the state port has 2n entries and _update has
        # checked that they are finite.
        gumbel = self.gumbel(context)
        if self._switch is not None:
            mode = self._switch.mode(state, gumbel)
            return mode, self.mode_parameters[mode]
        if self.image_input_port is None:
            return self.policy.mode_and_law_parameters(state, checked=True, gumbel=gumbel)
        try:
            return self.policy.mode_and_law_parameters(
                np.asarray(self.image_input_port.Eval(context).data), gumbel=gumbel)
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
        period: the sample period (s); default the law family's ``dt``.
        switch: the most probable mode (``"argmax"``, default) or one drawn from the
            switch's probabilities (``"sample"``), as :class:`LawPolicyController`.
        seed: the seed of the drawn modes (``switch="sample"``).
    """

    def __init__(self, checkpoint, period: float | None = None, switch: str = "argmax",
                 seed: int = 0):
        policy = as_policy(checkpoint)
        if policy.model != "sdn":
            raise CheckpointError(f"{policy.path}: SdnController needs an sdn checkpoint, got "
                                  f"{policy.model!r}")
        super().__init__(policy, period, switch, seed)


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


def controller_for(checkpoint, period: float | None = None, switch: str = "argmax",
                   seed: int = 0):
    """The Drake controller for any checkpoint: SdnController for an SDN, LawPolicyController
    for an image baseline that predicts law parameters (or any such baseline whose mode is
    drawn), else PolicyController. ``switch`` and
    ``seed`` as :class:`LawPolicyController`'s; a checkpoint without a switch (a regressor)
    applies its one prediction whatever ``switch`` says."""
    check_switch(switch, seed)
    policy = as_policy(checkpoint)
    switch = switch if policy.has_switch else "argmax"
    if policy.model == "sdn":
        return SdnController(policy, period, switch, seed)
    if policy.target == "law" and (policy.observation == "image" or switch != "argmax"):
        return LawPolicyController(policy, period, switch, seed)
    if switch != "argmax":
        raise ValueError(f"{policy.path}: switch={switch!r} needs a checkpoint that predicts "
                         "law parameters; this one predicts actions")
    return PolicyController(policy, period)
