"""Plain-numpy evaluation of checkpoints, outside any diagram: ``sdn_drake.load(path)``.

State convention: the joint state ``[q, v]`` in Drake's order. For the pendulum that is
``[theta, theta_dot]`` with theta in rad measured from *hanging down* (Drake's PendulumPlant), so
upright is theta = pi. Actions are in N·m, saturated at the law family's limit.
"""

from __future__ import annotations

import numpy as np

from sdn_drake.checkpoint import CheckpointError, read_checkpoint
from sdn_drake.features import feature_dim, state_features
from sdn_drake.laws import PidLawFamily


class _NumpyMlp:
    """Evaluates the ``models.networks.mlp`` layout from its state-dict arrays."""

    def __init__(self, arrays: dict, prefix: str, path):
        indices = sorted({int(k[len(prefix):].split(".")[0]) for k in arrays
                          if k.startswith(prefix) and k.endswith(".weight")})
        if not indices:
            raise CheckpointError(f"{path}: no layers named {prefix}*")
        self.layers = [(arrays[f"{prefix}{i}.weight"], arrays[f"{prefix}{i}.bias"])
                       for i in indices]

    def __call__(self, h):
        last = len(self.layers) - 1
        for i, (w, b) in enumerate(self.layers):
            h = h @ w.T + b
            if i < last:
                h = np.maximum(h, 0.0)
        return h


class Policy:
    """A checkpoint evaluated with numpy. ``kind`` is "sdn", "fc" or "mdn"."""

    def __init__(self, path):
        config, arrays = read_checkpoint(path)
        self.path = str(path)
        self.config = config
        self.kind = config["kind"]
        try:
            self.family = PidLawFamily.from_json(config["family"])
            self.periodic = bool(config["periodic_features"])
            self._mean = arrays["feature_mean"]
            self._std = arrays["feature_std"]
            net_prefix = "encoder." if self.kind == "sdn" else "net."
            self._mlp = _NumpyMlp(arrays, net_prefix, path)
            if self.kind == "sdn":
                self.mode_table = arrays["mode_parameters.weight"].T.copy()   # (K, P)
                if self.mode_table.shape != (config["num_modes"], self.family.num_learned):
                    raise CheckpointError(f"{path}: mode table has shape "
                                          f"{self.mode_table.shape}, the config says "
                                          f"({config['num_modes']}, {self.family.num_learned})")
                self.mode_laws = [self.family.unpack(p) for p in self.mode_table]
        except (KeyError, TypeError, ValueError) as err:
            if isinstance(err, CheckpointError):
                raise
            raise CheckpointError(f"{path}: checkpoint does not fit its config ({err})") from err
        n = self.family.num_joints
        if self._mean.shape != (feature_dim(n, self.periodic),):
            raise CheckpointError(f"{path}: input normalisation has shape {self._mean.shape}, "
                                  f"expected ({feature_dim(n, self.periodic)},)")

    @property
    def num_joints(self) -> int:
        return self.family.num_joints

    @property
    def num_modes(self) -> int:
        return len(self.mode_table) if self.kind == "sdn" else 1

    def _check_state(self, state) -> np.ndarray:
        state = np.asarray(state, dtype=float)
        n2 = 2 * self.num_joints
        if state.shape[-1:] != (n2,):
            raise ValueError(f"state must have {n2} entries [q ({self.num_joints}), "
                             f"v ({self.num_joints})] in its last axis, got shape {state.shape}")
        if not np.all(np.isfinite(state)):
            raise ValueError(f"state holds NaN or inf: {state!r}")
        return state

    def _net(self, state):
        return self._mlp((state_features(state, self.periodic) - self._mean) / self._std)

    def mode(self, state) -> np.ndarray | int:
        """Active mode index (SDN: argmax of the switch logits; MDN: most probable component)."""
        state = self._check_state(state)
        out = self._net(state)
        if self.kind == "fc":
            return np.zeros(state.shape[:-1], dtype=int) if state.ndim > 1 else 0
        k = self.num_modes if self.kind == "sdn" else self.config["num_components"]
        mode = out[..., :k].argmax(-1)
        return mode if state.ndim > 1 else int(mode)

    def action(self, state) -> np.ndarray:
        """Saturated action (..., n) in N·m for state(s) (..., 2n)."""
        state = self._check_state(state)
        out = self._net(state)
        n = self.num_joints
        if self.kind == "fc":
            return out if self.family.action_limit is None else (
                self.family.action_limit * np.tanh(out))
        if self.kind == "mdn":
            k = self.config["num_components"]
            best = out[..., :k].argmax(-1)
            means = out[..., k:k + k * n].reshape(out.shape[:-1] + (k, n))
            return self.family.saturate(np.take_along_axis(
                means, best[..., None, None], axis=-2)[..., 0, :])
        mode = out[..., :self.num_modes].argmax(-1)
        params = self.family.unpack(self.mode_table[mode])
        return self.family.action(params, state[..., :n], state[..., n:])

    def act(self, state):
        """(action (n,), mode) for one state: the plain-Python controller step."""
        return self.action(state), self.mode(state)

    def parameters(self, mode: int) -> dict[str, np.ndarray]:
        """All law parameters (kp, kd, ki, reference, log_noise) of an SDN mode."""
        if self.kind != "sdn":
            raise ValueError(f"{self.path} is an {self.kind} checkpoint: it has no modes")
        return self.family.unpack(self.mode_table[mode])


def load(path) -> Policy:
    """Loads a checkpoint for numpy evaluation. ``load(p).act(state)`` -> (action, mode).

    Raises CheckpointError naming the file when it is missing, corrupt or inconsistent.
    """
    return Policy(path)
