"""Plain-numpy evaluation of any checkpoint, outside any diagram: ``sdn_drake.load(path)``.

State convention: the joint state ``[q, v]`` in Drake's order. For the pendulum that is
``[theta, theta_dot]`` with theta in rad measured from *hanging down* (Drake's PendulumPlant), so
upright is theta = pi. Actions are in the law family's units (N·m for the pendulum), saturated at
its limit. An *observation* is what the model's encoder reads: the state itself for a state
encoder, or an RGB camera image (H, W, 3 or 4) uint8 for an image encoder; the PID law always
reads the state.
"""

import os

import numpy as np

from sdn_drake.checkpoint import CheckpointError, ModelDescription, read_checkpoint
from sdn_drake.features import StateFeatureMap, quadratic_terms


_ZERO = np.zeros(())   # np.maximum converts a Python 0.0 at every call; this it does not


def _relu_layers(layers, h):
    """Dense layers ``h @ w_t + b`` (weights stored transposed), ReLU between them."""
    for w_t, b in layers[:-1]:
        h = np.dot(h, w_t)
        h += b
        np.maximum(h, _ZERO, out=h)
    w_t, b = layers[-1]
    h = np.dot(h, w_t)
    h += b
    return h


class _StateEncoder:
    """Evaluates the torch StateEncoder layout (features, standardisation, products if
    quadratic, MLP) from arrays, the weights stored transposed once at load time. (A state
    SDN's controller runs its switch in Drake's MLP instead:
    :class:`~sdn_drake.systems.learned.SwitchPerceptron`.)"""

    def __init__(self, description: ModelDescription, arrays: dict):
        family = description.family
        self.features = StateFeatureMap(family.num_joints, family.wrap_mask)
        self.quadratic = description.encoder.quadratic
        self.mean = arrays["encoder.feature_mean"]
        self.std = arrays["encoder.feature_std"]
        depth = len(description.encoder.hidden) + 1
        self.layers = [(np.ascontiguousarray(arrays[f"encoder.net.{2 * i}.weight"].T),
                        arrays[f"encoder.net.{2 * i}.bias"]) for i in range(depth)]

    def standardised_features(self, states: np.ndarray) -> np.ndarray:
        """(..., D) standardised features."""
        return (self.features(states) - self.mean) / self.std

    def __call__(self, states: np.ndarray) -> np.ndarray:
        z = self.standardised_features(states)
        return _relu_layers(self.layers, quadratic_terms(z) if self.quadratic else z)


class _ImageEncoder:
    """Evaluates the torch ImageEncoder layout from arrays, in float32 as torch does; takes a
    batch (B, H, W, 3) uint8."""

    def __init__(self, description: ModelDescription, arrays: dict):
        spec = description.encoder
        self.strides = list(spec.strides)
        self.convs = [(arrays[f"encoder.net.{2 * i}.weight"].astype(np.float32),
                       arrays[f"encoder.net.{2 * i}.bias"].astype(np.float32))
                      for i in range(len(spec.channels))]
        dense = 2 * len(spec.channels) + 1
        self.dense = [(arrays[f"encoder.net.{i}.weight"].T.astype(np.float32),
                       arrays[f"encoder.net.{i}.bias"].astype(np.float32))
                      for i in (dense, dense + 2)]

    def __call__(self, images: np.ndarray) -> np.ndarray:
        x = images.astype(np.float32).transpose(0, 3, 1, 2) / np.float32(255.0) - np.float32(0.5)
        for (w, b), stride in zip(self.convs, self.strides):
            k = w.shape[-1]
            x = np.pad(x, ((0, 0), (0, 0), (k // 2, k // 2), (k // 2, k // 2)))
            windows = np.lib.stride_tricks.sliding_window_view(x, (k, k), axis=(2, 3))
            windows = windows[:, :, ::stride, ::stride]
            x = np.maximum(np.einsum("bchwij,ocij->bohw", windows, w, optimize=True)
                           + b[:, None, None], 0.0)
        return _relu_layers(self.dense, x.reshape(len(x), -1)).astype(float)


ENCODE_CHUNK = 65_536
"""States encoded at a time by :class:`Policy` (a batch of more goes in pieces)."""


class Policy:
    """A checkpoint evaluated with numpy.

    Attributes:
        model: "sdn", "mdn" or "regressor"; observation: "state" or "image"; target: "law"
            (the model predicts law parameters, as an SDN does) or "action"; family: the PID
            law family; mode_table: (K, P) packed parameters of an SDN's modes.
    """

    def __init__(self, path):
        if not isinstance(path, (str, os.PathLike)):
            raise CheckpointError(f"a checkpoint is a path to an .npz file (str or "
                                  f"os.PathLike), got {type(path).__name__} {path!r}")
        self.description, self.config, arrays = read_checkpoint(path)
        self.path = str(path)
        self.model = self.description.model
        self.observation = self.description.observation
        self.target = self.description.target
        self.family = self.description.family
        self._encoder = (_ImageEncoder if self.observation == "image" else _StateEncoder)(
            self.description, arrays)
        self.image_size = (self.description.encoder.image_size if self.observation == "image"
                           else None)
        self.mode_table = (arrays["mode_parameters.weight"].T.astype(float).copy()
                           if self.model == "sdn" else None)
        self._offset = arrays.get("output_offset")

    @property
    def state_encoder(self):
        """The state encoder's arrays (``features``: the StateFeatureMap, ``mean``/``std``: the
        feature standardisation, ``layers``: (transposed weight, bias) per dense layer, ReLU
        between them; ``quadratic``), e.g. to rebuild the network elsewhere; ValueError for an
        image model."""
        if self.observation != "state":
            raise ValueError(f"{self.path} is an image {self.model!r} checkpoint: it has no "
                             "state encoder")
        return self._encoder

    @property
    def num_joints(self) -> int:
        return self.family.num_joints

    @property
    def num_modes(self) -> int:
        """K of an SDN, the components of an MDN, 1 for a regressor."""
        return self.description.num_modes

    @property
    def has_switch(self) -> bool:
        return self.model in ("sdn", "mdn")

    # ------------------------------------------------------------------ input checks
    def check_state(self, state) -> np.ndarray:
        """``state`` as a float array (..., 2n); ValueError when its shape is wrong or it holds
        NaN or inf."""
        n2 = 2 * self.num_joints
        try:
            state = np.asarray(state)
        except ValueError:
            raise ValueError(f"state must be real numbers with {n2} entries per state, got a "
                             f"ragged sequence {state!r}") from None
        if state.dtype.kind not in "biuf" or state.shape[-1:] != (n2,):
            raise ValueError(f"state must be real numbers with {n2} entries [q "
                             f"({self.num_joints}), v ({self.num_joints})] in its last axis, got "
                             f"{state.dtype} of shape {state.shape}")
        state = state.astype(float, copy=False)
        if not np.isfinite(state).all():
            raise ValueError(f"state holds NaN or inf: {state!r}")
        return state

    def check_image(self, image) -> np.ndarray:
        """``image`` (H, W, 3 or 4) or a batch (B, H, W, 3 or 4) of uint8 RGB(A) -> the RGB
        batch; ValueError naming the expected shape and dtype otherwise."""
        if self.observation != "image":
            raise ValueError(f"{self.path} is a state-input checkpoint: it reads no image")
        image = np.asarray(image)
        size = self.image_size
        batch = image[None] if image.ndim == 3 else image
        if batch.ndim == 4 and len(batch) == 0:
            raise ValueError(f"the batch of images is empty (shape {image.shape}): give at "
                             f"least one ({size}, {size}, 3 or 4) uint8 image")
        if image.dtype != np.uint8 or batch.ndim != 4 or batch.shape[1:3] != (size, size) \
                or batch.shape[3] not in (3, 4):
            hint = ("; this checkpoint's switch reads a camera image, not a state"
                    if image.ndim <= 2 else "")
            raise ValueError(f"image must be uint8 ({size}, {size}, 3 or 4) RGB(A), or a batch "
                             f"of them, got {image.dtype} of shape {image.shape}{hint}")
        return batch[..., :3]

    def _encode(self, observation, checked: bool = False):
        """(encoder outputs (B or ..., D), whether the observation was a batch); ``checked``:
        a state observation is already a finite float array of the right shape."""
        if self.observation == "image":
            out = self._encoder(self.check_image(observation))
            batched = np.ndim(observation) == 4
            return (out if batched else out[0]), batched
        state = observation if checked else self.check_state(observation)
        if state.ndim == 2 and len(state) > ENCODE_CHUNK:
            # A long log in pieces: the hidden layers of all its rows at once would take
            # gigabytes; each row's output is the same either way.
            return np.concatenate([self._encoder(state[i:i + ENCODE_CHUNK])
                                   for i in range(0, len(state), ENCODE_CHUNK)]), True
        return self._encoder(state), state.ndim > 1

    # ------------------------------------------------------------------ the switch
    def switch_logits(self, observation) -> np.ndarray:
        """SDN: the switch logits; MDN: the mixture-weight logits; (K,) or (B, K)."""
        if not self.has_switch:
            raise ValueError(f"{self.path} is a {self.model} checkpoint: it has no switch")
        out, _ = self._encode(observation)
        return out[..., :self.num_modes]

    def switch_probabilities(self, observation) -> np.ndarray:
        """Softmax of :meth:`switch_logits`."""
        logits = self.switch_logits(observation)
        p = np.exp(logits - logits.max(-1, keepdims=True))
        return p / p.sum(-1, keepdims=True)

    def mode(self, observation):
        """The active mode (SDN) or most probable component (MDN): int, or an int array for a
        batch; 0 for a regressor."""
        if not self.has_switch:
            out, batched = self._encode(observation)
            return np.zeros(out.shape[:-1], dtype=int) if batched else 0
        mode = self.switch_logits(observation).argmax(-1)
        return mode if mode.ndim else int(mode)

    # ------------------------------------------------------------------ laws and actions
    def law_parameters(self, observation) -> np.ndarray:
        """The packed parameters of the law that acts (P,) or (B, P): the active SDN mode's,
        the regressor's prediction, or the most probable MDN component's."""
        return self.mode_and_law_parameters(observation)[1]

    def mode_and_law_parameters(self, observation, checked: bool = False, gumbel=None):
        """(:meth:`mode`, :meth:`law_parameters`) of an observation, encoded once (with
        ``gumbel``: the drawn mode and its law's parameters).

        ``checked=True`` skips the state checks, for a caller that has made sure the state is
        a finite float array (..., 2n) (a controller, whose input port has that size and which
        checks finiteness itself). ``gumbel`` (K,) or (..., K): standard Gumbel noise added to
        the switch logits before the argmax, which draws the mode (SDN) or component (MDN)
        from the switch's probabilities instead of taking the most probable one (the
        Gumbel-max trick); a regressor has no switch and rejects it."""
        if self.target != "law":
            raise ValueError(f"{self.path} predicts actions directly: it has no law parameters")
        if gumbel is not None and not self.has_switch:
            raise ValueError(f"{self.path} is a {self.model} checkpoint: it has no switch to "
                             "draw a mode from")
        out, _ = self._encode(observation, checked)
        if gumbel is not None:
            gumbel = np.asarray(gumbel, dtype=float)
            logits_shape = out.shape[:-1] + (self.num_modes,)
            try:
                fits = np.broadcast_shapes(gumbel.shape, logits_shape) == logits_shape
            except ValueError:
                fits = False
            if not fits:
                raise ValueError(f"gumbel must have shape {logits_shape} (or broadcast to it), "
                                 f"got {gumbel.shape}")
        if self.model == "sdn":
            logits = out if gumbel is None else out + gumbel
            if out.ndim == 1:
                mode = int(logits.argmax())
                return mode, self.mode_table[mode]
            mode = logits.argmax(-1)
            params = self.mode_table[mode]
        elif self.model == "regressor":
            mode, params = np.zeros(out.shape[:-1], dtype=int), out + self._offset
        else:
            k = self.num_modes
            logits = out[..., :k] if gumbel is None else out[..., :k] + gumbel
            mode = logits.argmax(-1)
            table = out[..., k:].reshape(out.shape[:-1] + (k, -1)) + self._offset
            params = np.take_along_axis(table, mode[..., None, None], axis=-2)[..., 0, :]
        return (mode if mode.ndim else int(mode)), params

    def action(self, state, image=None) -> np.ndarray:
        """Saturated action (..., m) for state(s) (..., 2n) (and, for image models, the
        matching image(s)); m = n for a PID family."""
        state = self.check_state(state)
        n = self.num_joints
        observation = state if self.observation == "state" else image
        if self.observation == "image":
            if image is None:
                raise ValueError(f"{self.path} is an image model: pass image=")
            images = len(self.check_image(image))
            expected = (images,) if np.ndim(image) == 4 else ()
            if state.shape[:-1] != expected:
                raise ValueError(f"state has shape {state.shape} for "
                                 f"{f'a batch of {images} images' if expected else 'one image'}"
                                 f": give one state per image")
        if self.target == "law":
            params = self.family.unpack(self.law_parameters(observation))
            return self.family.action(params, state[..., :n], state[..., n:])
        out, _ = self._encode(observation)
        if self.model == "regressor":
            limit = self.family.limit_vector
            if limit is None:
                return out
            finite = np.isfinite(limit)
            return np.where(finite, np.where(finite, limit, 0.0) * np.tanh(out), out)
        k, m = self.num_modes, self.family.num_actions
        means = out[..., k:k + k * m].reshape(out.shape[:-1] + (k, m))
        best = out[..., :k].argmax(-1)
        return self.family.saturate(np.take_along_axis(means, best[..., None, None],
                                                       axis=-2)[..., 0, :])

    def act(self, state, image=None):
        """(action (n,), mode) for one state (and one image for image models): the
        plain-Python controller step. A batch of states (B, 2n) gives (actions (B, n),
        modes (B,)), as :meth:`action` and :meth:`mode` do."""
        observation = image if self.observation == "image" else state
        return self.action(state, image), self.mode(observation)

    def parameters(self, mode) -> dict[str, np.ndarray]:
        """All law parameters of SDN mode ``mode``: kp, kd, ki, reference, log_noise (per
        joint) for a PID family, every term's weights (per actuator) for a linear one."""
        if self.model != "sdn":
            raise ValueError(f"{self.path} is a {self.model} checkpoint: it has no modes")
        if isinstance(mode, bool) or not isinstance(mode, (int, np.integer)) \
                or not 0 <= mode < self.num_modes:
            raise ValueError(f"mode must be an integer in [0, {self.num_modes}), got {mode!r}")
        return self.family.unpack(self.mode_table[mode])


def load(path) -> Policy:
    """Loads a checkpoint for numpy evaluation. ``load(p).act(state)`` -> (action, mode).

    Raises CheckpointError naming the file when it is missing, corrupt or inconsistent.
    """
    return Policy(path)


__all__ = ["Policy", "load", "CheckpointError"]
