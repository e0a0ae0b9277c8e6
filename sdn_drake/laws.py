"""The PID law family: one definition of the control law that every mode of an SDN owns.

A mode's law acts on a joint state ``x = [q, v]`` (``n`` positions, ``n`` velocities; Drake's
ordering of a plant's state port) and gives an ``n``-dimensional action (fully actuated)::

    e = wrap(q - reference)                 # wrapped to [-pi, pi) on the joints that wrap
    I = dt * sum_{l=1..L} (q_{k-l} - reference)   # windowed integral, L = ``integral_window``
    u = kp * e + kd * v + ki * I            # element-wise gains (diagonal), signed as in the paper
    u = clip(u, -limit, limit)              # per joint (``action_limit`` or ``action_limits``)
    observed u ~ N(u, noise^2) before the clip (saturated samples are censored observations)

Gains are *signed* (the paper's ``u = Kp (x - mu)`` convention), so positive velocity feedback (a
pendulum's pump law) is ``kd > 0``. Units: ``q`` in rad (or m for prismatic joints), ``v`` in rad/s,
``u`` in N·m (or N), ``kp`` in N·m/rad, ``kd`` in N·m·s/rad, ``ki`` in N·m/(rad·s), noise in N·m.
A family with ``actuation: acceleration`` gives desired accelerations instead (``u`` in rad/s^2,
``kp`` in 1/s^2, ``kd`` in 1/s, noise in rad/s^2), which the plant side turns into torques with
Drake's ``InverseDynamics`` (as the inspection arm's PD does).

Which of ``kp, kd, ki, reference, log_noise`` a model learns per mode, and the fixed values of the
rest, are the family's choice. The learned ones are packed, in :data:`PARAMETER_NAMES` order, into one
vector of ``num_learned`` numbers per mode: the columns of an SDN's bias-free output layer.

This module holds the numpy evaluation (used by the Drake systems and the analysis) and the torch
evaluation (used by training); tests keep them equal.
"""


import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from sdn_drake.checks import Checked, at_least, one_of, positive, require

PARAMETER_NAMES = ("kp", "kd", "ki", "reference", "log_noise")
"""The law's parameters, each a vector of ``num_joints`` numbers, in packing order."""
ACTUATIONS = ("torque", "acceleration")

_SATURATION_TOLERANCE = 1e-6


def wrap_angle(angle):
    """Wraps angles (rad) to [-pi, pi). Works on numpy arrays and torch tensors."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def check_action_limits(family, count: int, per: str):
    """Checks a family's ``action_limits`` (``count`` entries, a limit > 0 or None each, one
    per ``per``: "joint" or "actuator"), given only without ``action_limit``; stores them as
    floats."""
    if not family.action_limits:
        return
    name = type(family).__name__
    if family.action_limit is not None:
        raise ValueError(f"{name}: give action_limit (every {per}) or action_limits (per "
                         f"{per}), not both")
    require(family, len(family.action_limits) == count, "action_limits",
            f"{count} entries (a limit or null per {per})")
    for j, limit in enumerate(family.action_limits):
        if limit is not None and not (math.isfinite(limit) and limit > 0):
            raise ValueError(f"{name}.action_limits[{j}] must be > 0 or null, got {limit!r}")
    family.action_limits = [None if x is None else float(x) for x in family.action_limits]


class LawFamilyBase:
    """What every law family shares: its actuator limits, and how it packs one mode's
    parameters: the learned parameters (``learned``, in that order), each one value per
    actuator (``num_actions``), side by side in one vector (a column of the SDN's bias-free
    output layer); the others take ``default(name)``. A family gives ``parameter_names`` (all
    of them), ``learned``, ``num_actions``, ``default``, ``action_limit`` and
    ``action_limits``."""

    @property
    def limit_vector(self) -> np.ndarray | None:
        """(m,) actuator limits with inf where unlimited, or None when nothing saturates."""
        if self.action_limits:
            limits = np.array([np.inf if x is None else x for x in self.action_limits])
            return None if np.all(np.isinf(limits)) else limits
        if self.action_limit is None:
            return None
        return np.full(self.num_actions, float(self.action_limit))

    @property
    def num_learned(self) -> int:
        """Length of one mode's packed parameter vector."""
        return self.num_actions * len(self.learned)

    def packed_slices(self) -> dict[str, slice]:
        """Where each learned parameter lies in a packed vector."""
        m = self.num_actions
        return {name: slice(i * m, (i + 1) * m) for i, name in enumerate(self.learned)}

    def unpack(self, packed) -> dict[str, np.ndarray]:
        """Packed parameters (..., num_learned) -> every parameter (..., m)."""
        packed = np.asarray(packed, dtype=float)
        if packed.shape[-1] != self.num_learned:
            raise ValueError(f"expected {self.num_learned} packed law parameters, "
                             f"got shape {packed.shape}")
        slices = self.packed_slices()
        shape = packed.shape[:-1] + (self.num_actions,)
        params = {}
        for name in self.parameter_names:
            if name in slices:
                params[name] = packed[..., slices[name]]
            else:
                value = self.default(name)
                # (A single law needs no broadcast: this runs at every controller step.)
                params[name] = value if value.shape == shape else np.broadcast_to(value, shape)
        return params

    def unpack_torch(self, packed):
        """Torch version of :meth:`unpack` (keeps gradients)."""
        import torch  # torch only when training: the Drake side never needs it
        slices = self.packed_slices()
        shape = packed.shape[:-1] + (self.num_actions,)
        return {name: packed[..., slices[name]] if name in slices
                else torch.as_tensor(self.default(name), dtype=packed.dtype).expand(shape)
                for name in self.parameter_names}

    def pack(self, params: Mapping[str, np.ndarray]) -> np.ndarray:
        """Inverse of :meth:`unpack` for the learned parameters."""
        return np.concatenate([np.asarray(params[name], dtype=float).reshape(-1)
                               for name in self.learned]) if self.learned else np.zeros(0)


@dataclass
class PidLawFamily(LawFamilyBase, Checked):
    """Which PID parameters are learned per mode and the fixed values of the others.

    A typed config (see :mod:`sdn_drake.config`): it reads from and writes to YAML, and
    :meth:`validate` runs on construction and after every load.

    Attributes:
        num_joints: n, the number of positions (= velocities = actions).
        learned: names from :data:`PARAMETER_NAMES` learned per mode (kept in that order).
        fixed: values (length n, or one value for every joint) of the parameters that are not
            learned; missing ones are 0 (``log_noise`` missing means log(0.1)).
        wrap_error: wrap the position error to [-pi, pi) on every joint (continuous revolute
            joints).
        wrap_joints: per joint, whether its error wraps (length n); empty: ``wrap_error``
            decides for all joints. Giving both with ``wrap_error`` true is an error.
        action_limit: symmetric actuator limit of every joint (N·m, or rad/s^2 for an
            acceleration-level law), or None for no saturation.
        action_limits: per joint, its symmetric limit or None (no limit on that joint);
            empty: ``action_limit`` decides. Giving both is an error.
        integral_window: L, the number of past samples in the integral term (0: no integral).
        dt: sample (control) period of the law (s), used by the integral term and by the
            controllers that run the law.
        actuation: "torque" (the law's output is the joint effort) or "acceleration" (desired
            joint accelerations, turned into efforts by inverse dynamics on the plant side).
    """

    num_joints: int = 1
    learned: list[str] = field(default_factory=lambda: ["kp", "kd", "log_noise"])
    fixed: dict[str, list[float]] = field(default_factory=dict)
    wrap_error: bool = False
    action_limit: float | None = None
    integral_window: int = 0
    dt: float = 0.05
    wrap_joints: list[bool] = field(default_factory=list)
    action_limits: list[float | None] = field(default_factory=list)
    actuation: str = "torque"

    def validate(self):
        """Checks the fields' values and puts them in canonical form; ValueError naming the
        field (their types are checked on construction, see :class:`~sdn_drake.checks.Checked`)."""
        at_least(self, 1, "num_joints")
        unknown = set(self.learned) - set(PARAMETER_NAMES)
        require(self, bool(self.learned) and not unknown, "learned",
                f"a non-empty subset of {list(PARAMETER_NAMES)} (the parameters each mode "
                f"learns{'; unknown: ' + str(sorted(unknown)) if unknown else ''})")
        self.learned = [n for n in PARAMETER_NAMES if n in self.learned]
        fixed = {}
        for name, value in dict(self.fixed).items():
            if name not in PARAMETER_NAMES:
                raise ValueError(f"PidLawFamily.fixed has unknown name {name!r}")
            if name in self.learned:
                raise ValueError(f"PidLawFamily: {name!r} is both learned and fixed")
            try:
                value = np.broadcast_to(np.asarray(value, dtype=float), (self.num_joints,))
            except (TypeError, ValueError) as err:
                raise ValueError(f"PidLawFamily.fixed[{name!r}] must be {self.num_joints} "
                                 f"numbers, got {value!r}") from err
            if not np.all(np.isfinite(value)):
                raise ValueError(f"PidLawFamily.fixed[{name!r}] must be finite, got {value!r}")
            fixed[name] = [float(x) for x in value]
        self.fixed = fixed
        if self.action_limit is not None:
            positive(self, "action_limit")
        one_of(self, "actuation", ACTUATIONS)
        at_least(self, 0, "integral_window")
        if ("ki" in self.learned or "ki" in self.fixed) and self.integral_window == 0:
            raise ValueError("PidLawFamily: a ki term needs integral_window >= 1")
        positive(self, "dt", unit="s")
        n = self.num_joints
        if self.wrap_joints:
            require(self, len(self.wrap_joints) == n, "wrap_joints",
                    f"{n} booleans (one per joint) or empty")
            if self.wrap_error and not all(self.wrap_joints):
                raise ValueError("PidLawFamily: wrap_error is true but wrap_joints leaves some "
                                 "joints unwrapped; give one of the two")
        check_action_limits(self, n, "joint")

    @property
    def wrap_mask(self) -> np.ndarray:
        """(n,) bool: the joints whose position error wraps to [-pi, pi)."""
        if self.wrap_joints:
            return np.array(self.wrap_joints, dtype=bool)
        return np.full(self.num_joints, bool(self.wrap_error))

    @property
    def num_actions(self) -> int:
        """m, the action's length: one per joint (a PID family is fully actuated)."""
        return self.num_joints

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Every parameter of the law, learned or not."""
        return PARAMETER_NAMES

    @property
    def has_integral(self) -> bool:
        return self.integral_window > 0

    def default(self, name: str) -> np.ndarray:
        """The value of a parameter that is not learned."""
        if name in self.fixed:
            return np.asarray(self.fixed[name], dtype=float)
        fill = math.log(0.1) if name == "log_noise" else 0.0
        return np.full(self.num_joints, fill)

    # ------------------------------------------------------------------ numpy evaluation
    def action_mean(self, params: Mapping[str, np.ndarray], q, v, history_sum=None,
                    history_count=None) -> np.ndarray:
        """Unsaturated law output (N·m) for joint positions ``q`` and velocities ``v``.

        ``history_sum`` is the sum of the last ``history_count`` (<= L) past positions, needed
        only when the family has an integral term.
        """
        e = np.asarray(q) - params["reference"]
        # (The one-setting-for-all-joints cases skip the per-joint mask: this runs at every
        # controller step, where each numpy call costs about a microsecond.)
        if self.wrap_joints:
            e = np.where(self.wrap_mask, wrap_angle(e), e)
        elif self.wrap_error:
            e = wrap_angle(e)
        u = params["kp"] * e + params["kd"] * np.asarray(v)
        if self.has_integral:
            if history_sum is None or history_count is None:
                raise ValueError("this law family has an integral term: pass history_sum and "
                                 "history_count")
            count = np.asarray(history_count)[..., None] if np.ndim(history_count) else history_count
            u = u + params["ki"] * self.dt * (np.asarray(history_sum) - count * params["reference"])
        return u

    def saturate(self, u):
        """Clips an action to the actuator limits, joint by joint (numpy or torch)."""
        if not self.action_limits and self.action_limit is None:
            return u
        if not self.action_limits and isinstance(u, np.ndarray):
            return np.clip(u, -self.action_limit, self.action_limit)
        limits = self.limit_vector
        if limits is None:
            return u
        if not isinstance(u, np.ndarray) and hasattr(u, "clamp"):
            import torch  # only reached with torch tensors (training)
            limits = torch.as_tensor(limits, dtype=u.dtype)
            return torch.maximum(torch.minimum(u, limits), -limits)
        return np.clip(u, -limits, limits)

    def action(self, params, q, v, history_sum=None, history_count=None) -> np.ndarray:
        """Saturated law output (N·m)."""
        return self.saturate(self.action_mean(params, q, v, history_sum, history_count))

    def law_inputs(self, states, episode):
        """What the law reads besides the state, for every sample: the integral history
        (:func:`history_sums`) when the family has an integral term, else None."""
        if not self.has_integral:
            return None
        return history_sums(np.asarray(states)[:, :self.num_joints], episode,
                            self.integral_window)

    def noise(self, log_noise) -> np.ndarray:
        """The observation noise (N·m, or rad/s^2) of a mode's ``log_noise``."""
        return np.exp(np.asarray(log_noise, float))

    # ------------------------------------------------------------------ torch evaluation
    def action_mean_torch(self, params, q, v, history_sum=None, history_count=None):
        """Torch version of :meth:`action_mean` (same formula, differentiable)."""
        e = q - params["reference"]
        mask = self.wrap_mask
        if mask.any():
            import torch  # only reached with torch tensors (training)
            e = torch.where(torch.as_tensor(mask), wrap_angle(e), e)
        u = params["kp"] * e + params["kd"] * v
        if self.has_integral:
            u = u + params["ki"] * self.dt * (history_sum - history_count[..., None]
                                              * params["reference"])
        return u

    def log_likelihood_torch(self, params, q, v, action, history_sum=None, history_count=None):
        """Log-likelihood (per sample, summed over joints) of demonstrated actions.

        The observation model is ``clip(mean + noise)``: an action strictly inside the limits has
        a Gaussian density; one at a limit is a censored observation with probability
        ``P(mean + noise >= limit)`` (or ``<= -limit``). This keeps gradients alive for laws that
        saturate, where a clipped Gaussian would have none.
        """
        mean = self.action_mean_torch(params, q, v, history_sum, history_count)
        return censored_normal_log_prob(mean, params["log_noise"], action,
                                        self.limit_vector).sum(-1)


    def batch_log_likelihood_torch(self, params, states, actions, law_inputs=None):
        """:meth:`log_likelihood_torch` of states ``[q, v]`` (..., 2n) and the law inputs of
        :meth:`law_inputs` (as torch tensors: (history_sum, history_count), or None)."""
        n = self.num_joints
        history_sum, history_count = law_inputs if law_inputs is not None else (None, None)
        return self.log_likelihood_torch(params, states[..., :n], states[..., n:], actions,
                                         history_sum, history_count)


def censored_normal_log_prob(mean, log_sigma, action, limit):
    """Element-wise log-likelihood of ``action = clip(mean + N(0, sigma^2), -limit, limit)``.

    Inside the limits: the Gaussian log-density. At a limit (within 1e-6): the log-probability
    that the unclipped action lay beyond it, ``log Phi((mean - limit) / sigma)``. Torch tensors;
    ``limit`` is None, one number, or one per joint (last axis; inf: that joint never
    saturates).
    """
    import torch  # torch only when training: the Drake side never needs it
    sigma = log_sigma.exp()
    z = (action - mean) / sigma
    ll = -0.5 * z * z - log_sigma - 0.5 * math.log(2.0 * math.pi)
    if limit is not None:
        limit = np.broadcast_to(np.asarray(limit, dtype=float), mean.shape[-1:])
        finite = np.isfinite(limit)
        safe = torch.as_tensor(np.where(finite, limit, 0.0), dtype=mean.dtype)
        # An unlimited joint's bound is inf, so no action counts as saturated there.
        bound = torch.as_tensor(np.where(finite, limit, np.inf) - _SATURATION_TOLERANCE,
                                dtype=mean.dtype)
        upper, lower = action >= bound, action <= -bound
        # One tail per sample: P(mean + noise >= limit) above, P(... <= -limit) below. It is
        # evaluated only where it is used, so that no gradient sees inf.
        beyond = torch.where(upper, mean - safe, -safe - mean)
        saturated = upper | lower
        tail = torch.special.log_ndtr(torch.where(saturated, beyond / sigma,
                                                  torch.zeros_like(mean)))
        ll = torch.where(saturated, tail, ll)
    return ll


def history_sums(q: np.ndarray, episode: np.ndarray, window: int):
    """Sums of the last ``window`` past positions within each episode, for the integral term.

    Args:
        q: (N, n) positions in time order.
        episode: (N,) episode index of every sample (samples of one episode are contiguous).
        window: L.
    Returns:
        (history_sum (N, n), history_count (N,)): sum over q_{k-1..k-L} that lie in the same
        episode, and how many there were.
    """
    q = np.asarray(q, dtype=float)
    total = np.zeros_like(q)
    count = np.zeros(len(q))
    for lag in range(1, window + 1):
        same = np.zeros(len(q), dtype=bool)
        same[lag:] = episode[lag:] == episode[:-lag]
        total[lag:][same[lag:]] += q[:-lag][same[lag:]]
        count += same
    return total, count
