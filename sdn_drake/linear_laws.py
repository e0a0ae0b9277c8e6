"""Law families linear in their parameters over named features of the state.

One mode's law acts on the joint state ``x = [q, v]`` (n positions, n velocities, Drake's order)
and gives the m actuators' efforts (m <= n: underactuated plants included)::

    u = sum_f  w_f * phi_f(x)                                     # direct terms
      + A^-1(x) (sum_g  w_g * psi_g(x))  +  w_bias * beta(x)      # through collocated PFL
    u = clip(u, -limit, limit)                                    # per actuator
    observed u ~ N(u, sigma^2), sigma^2 = exp(2 log_noise) + min_noise^2   (censored at limits)

Each term's weight ``w`` has one number per actuator, learned per mode unless ``fixed`` gives
it: the columns of an SDN's bias-free output layer, as for the PID family. A *feature* is a
product of factors written with ``*``:

===================  =====================================================================
factor               value
===================  =====================================================================
``1``                a constant (feedforward)
``q<i>``, ``v<i>``   joint i's position (rad, m) and velocity (rad/s, m/s), as measured
``e<i>``             state entry i (0 .. 2n-1) minus ``reference[i]``; a position error on a
                     joint of ``wrap_joints`` is wrapped to [-pi, pi)
``cos(q<i>)``        cosine (``sin(q<i>)``: sine) of joint i's position
``energy``           E(x) - E(energy_reference): the plant's kinetic plus potential energy (J)
``energy_unactuated``  the same with the actuated joints' velocities set to zero
===================  =====================================================================

``features`` are direct terms; ``pfl_features`` are desired accelerations of the actuated joints
turned into torques by collocated partial feedback linearisation with the plant's mass matrix
and bias terms (:mod:`sdn_drake.plant_terms`); a family with PFL terms also has the term
``pfl_bias`` (``beta = A^-1 P M^-1 h``, the torque that cancels the bias on the actuated
joints; weight 1 for an exact PFL). Terms that need the plant (``energy``, PFL) read the model
file ``plant``. Term names: the feature as written, ``pfl:<feature>``, ``pfl_bias``,
``log_noise``.

Examples: an LQR about x* is ``features: [e0, e1, e2, e3]`` (its m x 2n gain matrix, negated, is
the weights); Drake's ``AcrobotSpongController`` swing-up is ``pfl_features: [q1, v1]`` (weights
-k_p, -k_d) with ``pfl_bias`` (weight 1) and ``energy*v1`` (weight -k_e); a PD law per joint is
``features: [e0, e1]`` with one weight per joint.

The numpy evaluation (controllers, analysis; any Drake scalar type, for ``Linearize``) and the
torch evaluation (training, on features computed once per demonstration set) are one definition,
:func:`law_mean`; tests keep the two equal.
"""

import contextlib
import math
import re
from dataclasses import dataclass, field

import numpy as np

from sdn_drake.checks import Checked, at_least, positive, require
from sdn_drake.laws import (LawFamilyBase, censored_normal_log_prob, check_action_limits,
                            wrap_angle)

LAW_KIND = "linear"
PFL_BIAS = "pfl_bias"
PFL_PREFIX = "pfl:"
_FACTOR = re.compile(r"^(?:(1)|([qve])(\d+)|(cos|sin)\(q(\d+)\)|(energy|energy_unactuated))$")
PLANT_FACTORS = ("energy", "energy_unactuated")


def parse_feature(text: str, num_joints: int) -> list[tuple]:
    """A feature's factors: ("one",), ("q"|"v"|"e", i), ("cos"|"sin", i), ("energy",) or
    ("energy_unactuated",); ValueError naming the factor that is not one of them."""
    factors = []
    for part in str(text).replace(" ", "").split("*"):
        match = _FACTOR.match(part)
        if match is None:
            raise ValueError(f"feature {text!r}: factor {part!r} is not one of 1, q<i>, v<i>, "
                             "e<i>, cos(q<i>), sin(q<i>), energy, energy_unactuated")
        one, kind, index, trig, trig_index, energy = match.groups()
        if one:
            factors.append(("one",))
        elif energy:
            factors.append((energy,))
        else:
            kind, index = (kind, int(index)) if kind else (trig, int(trig_index))
            top = 2 * num_joints if kind == "e" else num_joints
            if index >= top:
                raise ValueError(f"feature {text!r}: {part} needs an index below {top} "
                                 f"({num_joints} joints)")
            factors.append((kind, index))
    return factors


def _feature_unit(factors, joint_units) -> str:
    """The unit of a feature's value (rad, m, J and products), for the law table."""
    parts = []
    n = len(joint_units)
    for factor in factors:
        kind = factor[0]
        if kind in ("q", "v") or (kind == "e"):
            i = factor[1] % n
            velocity = kind == "v" or (kind == "e" and factor[1] >= n)
            parts.append(f"{joint_units[i]}/s" if velocity else joint_units[i])
        elif kind in PLANT_FACTORS:
            parts.append("J")
    return "·".join(parts) if parts else "1"


@dataclass
class LinearLawFamily(LawFamilyBase, Checked):
    """A law family linear in its parameters over named features (see the module docstring).

    A typed config: it reads from and writes to YAML (``law: linear`` selects it in a family
    file) and checks itself on construction and after every load.

    Attributes:
        law: "linear" (what tells this family from the PID family in a file).
        num_joints: n, the positions (= velocities) of the state.
        actuated_joints: the joints the m actuators drive, in the plant's actuator order;
            empty: every joint (m = n).
        features: the direct terms (each a product of factors).
        pfl_features: desired accelerations of the actuated joints, through collocated PFL.
        fixed: term name -> its weight (m numbers, or one for every actuator); every other term
            is learned per mode. ``log_noise`` missing from both means learned.
        reference: x* (2n) from which the ``e<i>`` factors are taken; empty: zeros.
        energy_reference: the state whose energy is the energy target; empty: ``reference``.
        wrap_joints: per joint, whether its position error wraps (and the switch reads it as
            cos/sin); empty: none.
        action_limit, action_limits: one limit for every actuator, or one (or null) each.
        min_noise: the noise floor sigma_0 (actuation units): the observation noise is
            sqrt(exp(2 log_noise) + sigma_0^2), so an exact fit of logged simulation data has a
            bounded likelihood.
        dt: the control period (s).
        plant: the plant's model file (path or package:// URL) for the terms that need it
            (``identify --plant`` fills it in when empty).
    """

    law: str = LAW_KIND
    num_joints: int = 1
    actuated_joints: list[int] = field(default_factory=list)
    features: list[str] = field(default_factory=lambda: ["e0", "e1"])
    pfl_features: list[str] = field(default_factory=list)
    fixed: dict[str, list[float]] = field(default_factory=dict)
    reference: list[float] = field(default_factory=list)
    energy_reference: list[float] = field(default_factory=list)
    wrap_joints: list[bool] = field(default_factory=list)
    action_limit: float | None = None
    action_limits: list[float | None] = field(default_factory=list)
    min_noise: float = 1e-3
    dt: float = 0.05
    plant: str = ""

    actuation = "torque"
    integral_window = 0
    has_integral = False

    def validate(self):
        require(self, self.law == LAW_KIND, "law", f"{LAW_KIND!r}")
        at_least(self, 1, "num_joints")
        n = self.num_joints
        if not self.actuated_joints:
            self.actuated_joints = list(range(n))
        require(self, len(set(self.actuated_joints)) == len(self.actuated_joints)
                and all(0 <= j < n for j in self.actuated_joints), "actuated_joints",
                f"distinct joint indices in [0, {n})")
        self._parsed = {}
        for name in ("features", "pfl_features"):
            for text in getattr(self, name):
                try:
                    self._parsed[text] = parse_feature(text, n)
                except ValueError as err:
                    raise ValueError(f"LinearLawFamily.{name}: {err}") from None
            require(self, len(set(getattr(self, name))) == len(getattr(self, name)), name,
                    "distinct features")
        require(self, bool(self.features or self.pfl_features), "features",
                "at least one feature (or pfl_features)")
        m = self.num_actions
        for name, length in (("reference", 2 * n), ("energy_reference", 2 * n)):
            value = getattr(self, name)
            require(self, len(value) in (0, length) and all(math.isfinite(x) for x in value),
                    name, f"{length} finite numbers (a state [q, v]) or empty")
        if self.wrap_joints:
            require(self, len(self.wrap_joints) == n, "wrap_joints",
                    f"{n} booleans (one per joint) or empty")
        terms = self.terms
        fixed = {}
        for name, value in dict(self.fixed).items():
            if name not in terms:
                raise ValueError(f"LinearLawFamily.fixed has unknown term {name!r}; the terms "
                                 f"are {terms}")
            fixed[name] = _numbers(f"LinearLawFamily.fixed[{name!r}]", value, m)
        self.fixed = fixed
        require(self, bool(self.learned), "fixed", "to leave at least one term learned")
        if self.action_limit is not None:
            positive(self, "action_limit")
        check_action_limits(self, m, "actuator")
        positive(self, "min_noise", unit="actuation units")
        positive(self, "dt", unit="s")
        if self.needs_plant and self.plant:
            self.plant_terms()      # a model that does not fit the family is refused here

    # ------------------------------------------------------------------ structure
    def __getstate__(self):
        # The cached plant terms hold Drake plants, which do not pickle: a copy rebuilds them.
        state = dict(self.__dict__)
        state.pop("_terms_cache", None)
        return state

    @property
    def num_actions(self) -> int:
        """m, the actuators (the action's length)."""
        return len(self.actuated_joints)

    @property
    def terms(self) -> list[str]:
        """Every term's name, in packing order."""
        names = list(self.features) + [PFL_PREFIX + f for f in self.pfl_features]
        if self.pfl_features:
            names.append(PFL_BIAS)
        return names + ["log_noise"]

    @property
    def learned(self) -> list[str]:
        """The terms learned per mode (those ``fixed`` does not give)."""
        return [t for t in self.terms if t not in self.fixed]

    @property
    def parameter_names(self) -> list[str]:
        """Every term's name (:attr:`terms`): the parameters of the law."""
        return self.terms

    @property
    def needs_plant(self) -> bool:
        """Whether some term reads the plant model (energy factors or PFL)."""
        return bool(self.pfl_features) or any(
            factor[0] in PLANT_FACTORS for text in self.features + self.pfl_features
            for factor in self._parsed[text])

    @property
    def wrap_mask(self) -> np.ndarray:
        """(n,) bool: the joints whose position error wraps to [-pi, pi)."""
        if self.wrap_joints:
            return np.array(self.wrap_joints, dtype=bool)
        return np.zeros(self.num_joints, dtype=bool)

    @property
    def reference_state(self) -> np.ndarray:
        return (np.asarray(self.reference, dtype=float) if self.reference
                else np.zeros(2 * self.num_joints))

    def default(self, name: str) -> np.ndarray:
        """The weight of a term that is not learned: ``fixed``'s, else 1 for ``pfl_bias``,
        log(0.1) for ``log_noise``, 0 for the others."""
        if name in self.fixed:
            return np.asarray(self.fixed[name], dtype=float)
        fill = 1.0 if name == PFL_BIAS else math.log(0.1) if name == "log_noise" else 0.0
        return np.full(self.num_actions, fill)

    def noise(self, log_noise) -> np.ndarray:
        """The observation noise sigma (actuation units) of a mode's ``log_noise``."""
        return np.sqrt(np.exp(2 * np.asarray(log_noise, float)) + self.min_noise ** 2)

    # ------------------------------------------------------------------ features
    def plant_terms(self):
        """The :class:`~sdn_drake.plant_terms.PlantTerms` of ``plant`` (loaded once)."""
        cached = self.__dict__.get("_terms_cache")
        if cached is None or cached.model != self.plant:
            if not self.plant:
                raise ValueError("this law family's terms (energy, PFL) need the plant: set "
                                 "plant in the family file, or pass --plant")
            from sdn_drake.plant_terms import PlantTerms
            energy_reference = (self.energy_reference if self.energy_reference
                                else self.reference_state)
            cached = PlantTerms(self.plant, self.actuated_joints, energy_reference)
            self.__dict__["_terms_cache"] = cached
        return cached

    def _factor(self, factor, x, errors, energies):
        kind = factor[0]
        if kind == "one":
            return 1.0
        if kind in PLANT_FACTORS:
            return energies[kind]
        n = self.num_joints
        if kind == "q":
            return x[..., factor[1]]
        if kind == "v":
            return x[..., n + factor[1]]
        if kind == "e":
            return errors[..., factor[1]]
        return (np.cos if kind == "cos" else np.sin)(x[..., factor[1]])

    def _state_errors(self, x):
        e = x - self.reference_state
        mask = self.wrap_mask
        if not mask.any():
            return e
        e = np.array(e)
        for j in np.flatnonzero(mask):
            e[..., j] = _wrap(e[..., j])
        return e

    def _values(self, texts, x, errors, energies):
        columns = []
        for text in texts:
            value = 1.0
            for factor in self._parsed[text]:
                value = value * self._factor(factor, x, errors, energies)
            columns.append(value * np.ones(x.shape[:-1]) if np.ndim(value) == 0
                           and x.ndim > 1 else value)
        return np.stack(columns, -1) if columns else np.zeros(x.shape[:-1] + (0,))

    def law_inputs(self, states, episode=None):
        """The features the law reads at each state: (direct (..., F), pfl (..., G) or None,
        A^-1 (..., m, m) or None, beta (..., m) or None). ``states`` (..., 2n) of floats, or
        one state of AutoDiffXd / Expression (an object array). ``episode`` is unused (the
        PID family's integral needs it)."""
        x = np.asarray(states)
        scalar = x.dtype == object
        if not scalar:
            x = x.astype(float)
        with drake_scalar_arithmetic(x):
            return self._law_inputs(x, scalar)

    def _law_inputs(self, x, scalar):
        flat = x.reshape(-1, x.shape[-1]) if not scalar else x[None]
        needs = {f[0] for t in self.features + self.pfl_features for f in self._parsed[t]}
        energies = {}
        gain = bias = None
        if self.needs_plant:
            terms = self.plant_terms()
            for kind in PLANT_FACTORS:
                if kind in needs:
                    unactuated = kind == "energy_unactuated"
                    target = (terms.reference_energy_unactuated if unactuated
                              else terms.reference_energy)
                    energies[kind] = np.array([terms.energy(s, unactuated) - target
                                               for s in flat], dtype=flat.dtype)
            if self.pfl_features:
                pairs = [terms.pfl(s) for s in flat]
                gain = np.stack([p[0] for p in pairs]).astype(flat.dtype)
                bias = np.stack([p[1] for p in pairs]).astype(flat.dtype)
        errors = self._state_errors(flat) if "e" in needs else None
        direct = self._values(self.features, flat, errors, energies)
        pfl = self._values(self.pfl_features, flat, errors, energies) if self.pfl_features \
            else None
        lead = x.shape[:-1]
        reshape = (lambda a: a[0]) if scalar else (lambda a: a.reshape(lead + a.shape[1:]))
        return tuple(None if a is None else reshape(a) for a in (direct, pfl, gain, bias))

    # ------------------------------------------------------------------ evaluation
    def action_mean(self, params, q, v, history_sum=None, history_count=None):
        """Unsaturated law output (m) at joint positions ``q`` and velocities ``v`` (the same
        signature as the PID family's; the history arguments are unused)."""
        x = np.concatenate([np.asarray(q), np.asarray(v)], axis=-1)
        return law_mean(self, params, self.law_inputs(x))

    def saturate(self, u):
        """Clips an action to the actuator limits (numpy, torch, or objects of a Drake scalar
        type: those are left unclipped where no value is known, as for symbolic forms)."""
        limits = self.limit_vector
        if limits is None:
            return u
        if isinstance(u, np.ndarray) and u.dtype == object:
            return np.array([clip_scalar(value, limit) for value, limit in zip(u, limits)],
                            dtype=object)
        if not isinstance(u, np.ndarray) and hasattr(u, "clamp"):
            import torch  # only reached with torch tensors (training)
            limits = torch.as_tensor(limits, dtype=u.dtype)
            return torch.maximum(torch.minimum(u, limits), -limits)
        return np.clip(u, -limits, limits)

    def action(self, params, q, v, history_sum=None, history_count=None):
        """Saturated law output (m)."""
        return self.saturate(self.action_mean(params, q, v))

    def batch_log_likelihood_torch(self, params, states, actions, law_inputs):
        """Log-likelihood (per sample, summed over actuators) of ``actions`` given the law
        inputs (torch tensors from :meth:`law_inputs`); the states are not read again."""
        import torch  # torch only when training: the Drake side never needs it
        mean = law_mean(self, params, law_inputs)
        log_sigma = 0.5 * torch.logaddexp(2 * params["log_noise"],
                                          torch.full_like(params["log_noise"],
                                                          2 * math.log(self.min_noise)))
        return censored_normal_log_prob(mean, log_sigma, actions, self.limit_vector).sum(-1)


def law_mean(family: LinearLawFamily, params, law_inputs):
    """The unsaturated law output (..., m) from the weights ``params`` (term -> (..., m)) and
    the law inputs of :meth:`LinearLawFamily.law_inputs`; numpy arrays (of any Drake scalar
    type) or torch tensors, broadcast over their leading axes."""
    with drake_scalar_arithmetic(law_inputs[0] if law_inputs[0] is not None
                                 else law_inputs[1]):
        return _law_mean(family, params, law_inputs)


def _law_mean(family, params, law_inputs):
    direct, pfl, gain, bias = law_inputs
    stack = _stack_for(direct)
    u = 0.0
    if family.features:
        weights = stack([params[t] for t in family.features], -1)              # (..., m, F)
        u = (direct[..., None, :] * weights).sum(-1)
    if family.pfl_features:
        weights = stack([params[PFL_PREFIX + t] for t in family.pfl_features], -1)
        desired = (pfl[..., None, :] * weights).sum(-1)                         # (..., m)
        u = u + (gain * desired[..., None, :]).sum(-1) + params[PFL_BIAS] * bias
    return u


def drake_scalar_arithmetic(array):
    """A context for arithmetic on ``array``: for object arrays (Drake's AutoDiffXd or
    Expression) it hides numpy's "invalid value" warning, which Drake's symbolic arithmetic
    raises on every operation (its constants are NaN-boxed); float and torch arithmetic keep
    every warning."""
    if isinstance(array, np.ndarray) and array.dtype == object:
        return np.errstate(invalid="ignore")
    return contextlib.nullcontext()


def _stack_for(array):
    if isinstance(array, np.ndarray):
        return np.stack
    import torch  # only reached with torch tensors (training)
    return torch.stack


def _wrap(e):
    """wrap_angle for floats; AutoDiffXd shifted by the value's whole turns (derivative 1);
    Expression unwrapped (symbolic forms are for analysis near an equilibrium)."""
    e = np.asarray(e)
    if e.dtype != object:
        return wrap_angle(e)
    out = np.empty_like(e)
    for index, value in np.ndenumerate(e):
        if hasattr(value, "value"):
            turns = math.floor((value.value() + math.pi) / (2 * math.pi))
            out[index] = value - 2 * math.pi * turns
        else:
            out[index] = value
    return out


def clip_scalar(value, limit: float):
    """``value`` clipped to [-limit, limit] for a float or AutoDiffXd (a clipped AutoDiffXd
    is the constant limit); an Expression is returned unclipped (no value to compare)."""
    if not math.isfinite(limit):
        return value
    known = value.value() if hasattr(value, "value") else value
    if not isinstance(known, (int, float, np.floating)):
        return value
    if known > limit:
        return limit + 0.0 * value
    if known < -limit:
        return -limit + 0.0 * value
    return value


def _numbers(name: str, value, length: int) -> list[float]:
    try:
        array = np.broadcast_to(np.asarray(value, dtype=float), (length,))
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name} must be {length} numbers (one per actuator), got "
                         f"{value!r}") from err
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return [float(x) for x in array]


def term_units(family: LinearLawFamily, joint_units, action_unit: str = "N·m") -> dict:
    """Each term's weight unit: the action's unit over the feature's (PFL terms: the
    actuated joint's acceleration over the feature's)."""
    units = {}
    for text in family.features:
        units[text] = f"{action_unit}/({_feature_unit(family._parsed[text], joint_units)})"
    for text in family.pfl_features:
        accel = "/".join(sorted({f"{joint_units[j]}/s^2" for j in family.actuated_joints}))
        units[PFL_PREFIX + text] = f"({accel})/({_feature_unit(family._parsed[text], joint_units)})"
    if family.pfl_features:
        units[PFL_BIAS] = "1"
    units["log_noise"] = f"log {action_unit}"
    return units
