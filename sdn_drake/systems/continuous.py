"""The learned controller in continuous time, for Drake's analysis tools.

:class:`ContinuousLawController` applies an SDN's law at every instant (no sample-and-hold): the
mode held (``mode=k``) or chosen by the switch at the current state (``mode=None``). It is a
templated Drake system (``float``, ``AutoDiffXd`` and ``Expression``), so a diagram of a plant
and this controller converts to AutoDiff and Drake's ``Linearize``,
``FirstOrderTaylorApproximation`` and ``RegionOfAttraction`` take it: ``Linearize`` of the loop
at a mode's equilibrium gives that mode's closed-loop A matrix. (The sampled
:class:`~sdn_drake.systems.learned.SdnController` is what runs on a robot; a diagram that mixes
its discrete state with a continuous plant is one ``Linearize`` refuses.)

- The switch is evaluated on the state's values, so a chosen mode is piecewise constant: its
  derivative is zero, as it is almost everywhere. The symbolic form needs the mode held.
- A position error on a wrapped joint wraps by whole turns of the value (derivative 1); the
  symbolic form does not wrap (it is for analysis about an equilibrium).
- With ``saturate`` (default) the action is clipped at the family's limits; a clipped
  AutoDiffXd is the constant limit, and the symbolic form is unclipped.

Ports: ``state`` ([q, v], 2n) in; ``action`` (m, direct feedthrough) and ``mode`` (1) out.
"""

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.systems.framework import LeafSystem_
from pydrake.systems.scalar_conversion import TemplateSystem

from sdn_drake.laws import PidLawFamily
from sdn_drake.linear_laws import _wrap, clip_scalar, drake_scalar_arithmetic
from sdn_drake.policy import Policy


def _as_policy(checkpoint) -> Policy:
    return checkpoint if isinstance(checkpoint, Policy) else Policy(checkpoint)


def _value(x):
    """The float value of a Drake scalar (float, AutoDiffXd); None for an Expression."""
    if isinstance(x, (float, int, np.floating)):
        return float(x)
    return float(x.value()) if hasattr(x, "value") else None


def pid_law_mean(family: PidLawFamily, params: dict, x):
    """u = kp e + kd v of a PID law without an integral term, for a state of any Drake
    scalar type (an object array; wrapped errors wrap by whole turns of the value)."""
    n = family.num_joints
    q, v = x[:n], x[n:]
    with drake_scalar_arithmetic(np.asarray(q, dtype=object)):
        e = np.asarray(q, dtype=object) - params["reference"]
        mask = family.wrap_mask
        if mask.any():
            e = np.array([_wrap(np.array([e_j], dtype=object))[0] if wrap else e_j
                          for e_j, wrap in zip(e, mask)], dtype=object)
        return params["kp"] * e + params["kd"] * np.asarray(v, dtype=object)


def _law_controller(T):

    class Impl(LeafSystem_[T]):
        """An SDN checkpoint's law in continuous time (see the module docstring).

        Args:
            checkpoint: a path or a :class:`~sdn_drake.policy.Policy` of an SDN.
            mode: the mode held, or None: the switch's (argmax) mode at the current state.
            saturate: clip at the family's limits.
        """

        def _construct(self, checkpoint, mode=None, saturate=True, converter=None):
            LeafSystem_[T].__init__(self, converter)
            policy = _as_policy(checkpoint)
            if policy.model != "sdn":
                raise ValueError(f"{policy.path}: ContinuousLawController needs an sdn "
                                 f"checkpoint, got {policy.model!r}")
            family = policy.family
            if family.has_integral:
                raise ValueError(f"{policy.path}: a law with an integral term has a state of "
                                 "its own (the past positions); it has no continuous form here")
            if mode is None and policy.observation != "state":
                raise ValueError(f"{policy.path}: an image switch cannot choose the mode from "
                                 "the state; hold one (mode=k)")
            if mode is not None and not (isinstance(mode, (int, np.integer))
                                         and 0 <= mode < policy.num_modes):
                raise ValueError(f"mode must be None or an integer in [0, "
                                 f"{policy.num_modes}), got {mode!r}")
            self.policy, self.mode, self.saturate = policy, mode, bool(saturate)
            self._laws = [family.unpack(row) for row in policy.mode_table]
            n, m = family.num_joints, family.num_actions
            self.state_input_port = self.DeclareVectorInputPort("state", 2 * n)
            self.action_output_port = self.DeclareVectorOutputPort("action", m,
                                                                   self._calc_action)
            self.mode_output_port = self.DeclareVectorOutputPort("mode", 1, self._calc_mode)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.policy, other.mode, other.saturate,
                            converter=converter)

        def active_mode(self, x) -> int:
            """The mode applied at the state ``x`` (of this system's scalar type)."""
            if self.mode is not None:
                return int(self.mode)
            values = [_value(xi) for xi in x]
            if any(v is None for v in values):
                raise ValueError("the symbolic form of ContinuousLawController needs the mode "
                                 "held (mode=k): the switch needs the state's values")
            return int(self.policy.mode(np.asarray(values)))

        def law_output(self, x):
            """The law's action at the state ``x`` (an array of this system's scalar type)."""
            family = self.policy.family
            law = self._laws[self.active_mode(x)]
            if T == float:
                n = family.num_joints
                u = family.action_mean(law, x[:n], x[n:])
                return family.saturate(u) if self.saturate else u
            x = np.asarray(x, dtype=object)
            if isinstance(family, PidLawFamily):
                u = pid_law_mean(family, law, x)
            else:
                from sdn_drake.linear_laws import law_mean
                u = law_mean(family, law, family.law_inputs(x))
            limits = family.limit_vector
            if self.saturate and limits is not None:
                u = np.array([clip_scalar(value, limit) for value, limit in zip(u, limits)],
                             dtype=object)
            return u

        def _calc_action(self, context, output):
            x = self.state_input_port.Eval(context)
            output.SetFromVector(np.asarray(self.law_output(np.asarray(x))))

        def _calc_mode(self, context, output):
            x = self.state_input_port.Eval(context)
            output.SetFromVector(np.array([T(self.active_mode(np.asarray(x)))]))

    return Impl


ContinuousLawController_ = TemplateSystem.define("ContinuousLawController_")(_law_controller)
"""The template for every scalar type (float, AutoDiffXd, Expression); its symbolic form needs
the mode held."""
SwitchedLawController_ = TemplateSystem.define(
    "SwitchedLawController_", T_list=[float, AutoDiffXd])(_law_controller)
"""The template without a symbolic form: the switch chooses the mode from the state's values."""


def ContinuousLawController(checkpoint, mode: int | None = None, saturate: bool = True):
    """The continuous-time controller of the module docstring (``float``; Drake's scalar
    conversion makes the others): ``mode`` held (every scalar type) or None, the switch's mode
    at each state (``float`` and ``AutoDiffXd``)."""
    template = ContinuousLawController_ if mode is not None else SwitchedLawController_
    return template[float](checkpoint, mode, saturate)
