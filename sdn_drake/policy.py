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


class _NumpyCnn:
    """Evaluates ``models.image.conv_encoder`` from its state-dict arrays (one image at a time
    or a batch), in float32 as torch does."""

    def __init__(self, arrays: dict, cnn: dict, path):
        indices = sorted({int(k.split(".")[1]) for k in arrays
                          if k.startswith("encoder.") and k.endswith(".weight")})
        self.layers = [(arrays[f"encoder.{i}.weight"].astype(np.float32),
                        arrays[f"encoder.{i}.bias"].astype(np.float32)) for i in indices]
        self.strides = list(cnn["strides"])
        self.image_size = int(cnn["image_size"])
        if sum(w.ndim == 4 for w, _ in self.layers) != len(self.strides):
            raise CheckpointError(f"{path}: conv layers do not match the config's CNN")

    def __call__(self, images: np.ndarray) -> np.ndarray:
        x = images.astype(np.float32).transpose(0, 3, 1, 2) / np.float32(255.0) - np.float32(0.5)
        conv = 0
        last = len(self.layers) - 1
        for i, (w, b) in enumerate(self.layers):
            if w.ndim == 4:
                k, stride = w.shape[-1], self.strides[conv]
                conv += 1
                x = np.pad(x, ((0, 0), (0, 0), (k // 2, k // 2), (k // 2, k // 2)))
                windows = np.lib.stride_tricks.sliding_window_view(x, (k, k), axis=(2, 3))
                windows = windows[:, :, ::stride, ::stride]
                x = np.einsum("bchwij,ocij->bohw", windows, w, optimize=True) + b[:, None, None]
            else:
                x = x.reshape(len(x), -1) @ w.T + b
            if i < last:
                x = np.maximum(x, 0.0)
        return x


class Policy:
    """A checkpoint evaluated with numpy. ``kind`` is "sdn", "fc", "mdn" or "cnn";
    ``observation`` is "state" (the encoder reads the joint state) or "image" (it reads an RGB
    camera image; the PD law still reads the joint state)."""

    def __init__(self, path):
        config, arrays = read_checkpoint(path)
        self.path = str(path)
        self.config = config
        self.kind = config["kind"]
        self.observation = config.get("observation", "state")
        if self.observation == "image":
            self._init_image(config, arrays, path)
            return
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

    def _init_image(self, config, arrays, path):
        try:
            self.family = PidLawFamily.from_json(config["family"])
            self._cnn = _NumpyCnn(arrays, config["cnn"], path)
            if self.kind == "sdn":
                self.mode_table = arrays["mode_parameters.weight"].T.astype(float).copy()
                if self.mode_table.shape != (config["num_modes"], self.family.num_learned):
                    raise CheckpointError(f"{path}: mode table has shape "
                                          f"{self.mode_table.shape}, the config says "
                                          f"({config['num_modes']}, {self.family.num_learned})")
            else:
                self._offset = arrays["output_offset"]
        except (KeyError, TypeError, ValueError) as err:
            if isinstance(err, CheckpointError):
                raise
            raise CheckpointError(f"{path}: checkpoint does not fit its config ({err})") from err

    def _check_image(self, image) -> np.ndarray:
        image = np.asarray(image)
        size = self._cnn.image_size
        if image.ndim == 3:
            image = image[None]
        if image.ndim != 4 or image.shape[1:3] != (size, size) or image.shape[3] not in (3, 4):
            raise ValueError(f"image must be ({size}, {size}, 3 or 4) RGB(A), or a batch of "
                             f"them, got shape {image.shape}")
        return image[..., :3]

    def goal(self, image) -> np.ndarray:
        """Image models: the predicted learned parameters (the goal), (n,) or (B, n)."""
        if self.observation != "image":
            raise ValueError(f"{self.path} is a state-input checkpoint: it has no image goal")
        batch = self._check_image(image)
        out = self._cnn(batch).astype(float)
        if self.kind == "sdn":
            goals = self.mode_table[out.argmax(-1)]
        elif self.kind == "cnn":
            goals = out + self._offset
        else:
            k = self.config["num_components"]
            refs = out[:, k:].reshape(len(out), k, -1) + self._offset
            goals = refs[np.arange(len(out)), out[:, :k].argmax(-1)]
        return goals[0] if np.ndim(image) == 3 else goals

    def switch_probabilities(self, image) -> np.ndarray:
        """Image SDN: softmax of the switch logits; image MDN: mixture weights; (K,) or (B, K)."""
        if self.observation != "image" or self.kind not in ("sdn", "mdn"):
            raise ValueError(f"{self.path} is not an image SDN or MDN: it has no switch")
        batch = self._check_image(image)
        k = self.num_modes if self.kind == "sdn" else self.config["num_components"]
        logits = self._cnn(batch)[:, :k].astype(float)
        p = np.exp(logits - logits.max(-1, keepdims=True))
        p /= p.sum(-1, keepdims=True)
        return p[0] if np.ndim(image) == 3 else p

    def image_mode(self, image):
        """Image SDN: argmax mode; image MDN: most probable component (int, or array)."""
        modes = np.atleast_2d(self.switch_probabilities(image)).argmax(-1)
        return int(modes[0]) if np.ndim(image) == 3 else modes

    @property
    def num_joints(self) -> int:
        return self.family.num_joints

    @property
    def num_modes(self) -> int:
        return len(self.mode_table) if self.kind == "sdn" else 1

    def _require_state_model(self, what: str):
        if self.observation == "image":
            raise ValueError(f"{self.path} is an image model: {what} needs the camera image; "
                             "use act(state, image) or goal(image)")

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
        self._require_state_model("mode(state)")
        state = self._check_state(state)
        out = self._net(state)
        if self.kind == "fc":
            return np.zeros(state.shape[:-1], dtype=int) if state.ndim > 1 else 0
        k = self.num_modes if self.kind == "sdn" else self.config["num_components"]
        mode = out[..., :k].argmax(-1)
        return mode if state.ndim > 1 else int(mode)

    def action(self, state) -> np.ndarray:
        """Saturated action (..., n) in N·m for state(s) (..., 2n)."""
        self._require_state_model("action(state)")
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

    def act(self, state, image=None):
        """(action (n,), mode) for one state (and, for image models, one camera image): the
        plain-Python controller step."""
        if self.observation == "image":
            if image is None:
                raise ValueError(f"{self.path} is an image model: pass image=")
            state = self._check_state(state)
            n = self.num_joints
            params = self.family.unpack(self.goal(image))
            action = self.family.action(params, state[:n], state[n:])
            return action, (self.image_mode(image) if self.kind in ("sdn", "mdn") else 0)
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
