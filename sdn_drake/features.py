"""What a model's encoder reads, shared by training (torch) and inference (numpy, no torch).

The encoder specs are typed configs that travel in every checkpoint. For a state encoder and a
family whose position error wraps (continuous revolute joints), positions enter as
``[cos q, sin q]`` so that the map is continuous on the circle; velocities enter as they are.
The result is then standardised with the training set's mean and standard deviation, which
travel in the checkpoint.
"""

from dataclasses import dataclass, field

import numpy as np

from sdn_drake.checks import Checked, at_least, require


def _periodic_mask(periodic, num_joints: int) -> np.ndarray:
    mask = np.asarray(periodic, dtype=bool)
    if mask.ndim == 0:
        return np.full(num_joints, bool(mask))
    if mask.shape != (num_joints,):
        raise ValueError(f"periodic must be one bool or {num_joints}, got shape {mask.shape}")
    return mask


class StateFeatureMap:
    """The map (..., 2n) states -> features ``[cos q_w, sin q_w, q_r, v]``, where ``q_w`` are
    the positions of the periodic joints and ``q_r`` the others (so all periodic: ``[cos q,
    sin q, v]``; none: the states themselves). Works for numpy arrays and torch tensors; the
    joint split is computed once.
    """

    def __init__(self, num_joints: int, periodic):
        mask = _periodic_mask(periodic, num_joints)
        self.num_joints = num_joints
        self.any_periodic = bool(mask.any())
        # Indices into the whole state, computed once: the periodic positions, and the plain
        # positions followed by every velocity; basic slices (no copy) where they suffice.
        self.wrapped = slice(0, num_joints) if mask.all() else np.flatnonzero(mask)
        self.rest = (slice(num_joints, 2 * num_joints) if mask.all() else
                     np.concatenate([np.flatnonzero(~mask), np.arange(num_joints, 2 * num_joints)]))

    def __call__(self, states):
        if not self.any_periodic:
            return states
        if isinstance(states, np.ndarray):
            qw = states[..., self.wrapped]
            return np.concatenate((np.cos(qw), np.sin(qw), states[..., self.rest]), axis=-1)
        import torch  # only reached with torch tensors: inference never imports torch
        wrapped, rest = ((s if isinstance(s, slice) else torch.as_tensor(s))
                         for s in (self.wrapped, self.rest))
        qw = states[..., wrapped]
        return torch.cat([torch.cos(qw), torch.sin(qw), states[..., rest]], dim=-1)


def state_features(states, periodic):
    """:class:`StateFeatureMap` of ``states`` (..., 2n); ``periodic`` is one bool for every
    joint or one per joint."""
    return StateFeatureMap(states.shape[-1] // 2, periodic)(states)


def feature_dim(num_joints: int, periodic) -> int:
    """Width of :func:`state_features`."""
    return 2 * num_joints + int(_periodic_mask(periodic, num_joints).sum())


def quadratic_terms(z):
    """(..., d) standardised features -> (..., d + d (d + 1) / 2): ``z`` followed by every
    product ``z_i z_j`` with i <= j (row-major upper triangle). Numpy arrays or torch tensors."""
    i, j = np.triu_indices(z.shape[-1])
    if isinstance(z, np.ndarray):
        return np.concatenate([z, z[..., i] * z[..., j]], axis=-1)
    import torch  # only reached with torch tensors: inference never imports torch
    i, j = torch.as_tensor(i), torch.as_tensor(j)
    return torch.cat([z, z[..., i] * z[..., j]], dim=-1)


@dataclass
class StateEncoderSpec(Checked):
    """A ReLU MLP on standardised state features (``hidden``: the hidden layer widths).

    With ``quadratic`` the MLP reads the standardised features and their pairwise products
    (:func:`quadratic_terms`); with ``hidden`` empty the encoder is then a quadratic log-linear
    map, the gate of a mixture of experts (:mod:`sdn_drake.models.experts`).
    """

    hidden: list[int] = field(default_factory=lambda: [16, 16, 16])
    quadratic: bool = False

    type = "state"

    def validate(self):
        require(self, all(h >= 1 for h in self.hidden), "hidden", "positive widths")

    def input_dim(self, num_joints: int, periodic) -> int:
        """Width of what the MLP reads: the state features, and their products if
        ``quadratic``."""
        d = feature_dim(num_joints, periodic)
        return d + d * (d + 1) // 2 if self.quadratic else d


@dataclass
class ImageEncoderSpec(Checked):
    """A small CNN: conv layers (``channels``, ``kernels``, ``strides``), then ``dense`` units."""

    image_size: int = 64
    channels: list[int] = field(default_factory=lambda: [16, 32, 32])
    kernels: list[int] = field(default_factory=lambda: [5, 5, 3])
    strides: list[int] = field(default_factory=lambda: [2, 2, 2])
    dense: int = 64

    type = "image"

    def validate(self):
        lengths = {len(self.channels), len(self.kernels), len(self.strides)}
        if len(lengths) != 1 or 0 in lengths:
            raise ValueError("ImageEncoderSpec.channels, kernels and strides must be non-empty "
                             "lists of the same length")
        for name in ("channels", "kernels", "strides"):
            require(self, all(x >= 1 for x in getattr(self, name)), name, "positive")
        at_least(self, 1, "image_size", "dense")

    def conv_output_size(self) -> int:
        size = self.image_size
        for kernel, stride in zip(self.kernels, self.strides):
            size = (size + 2 * (kernel // 2) - kernel) // stride + 1
        return size


EncoderSpec = StateEncoderSpec | ImageEncoderSpec
ENCODER_SPECS = {"state": StateEncoderSpec, "image": ImageEncoderSpec}
