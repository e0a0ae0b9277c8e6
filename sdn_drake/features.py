"""What a model's encoder reads, shared by training (torch) and inference (numpy, no torch).

The encoder specs are typed configs that travel in every checkpoint. For a state encoder and a
family whose position error wraps (continuous revolute joints), positions enter as
``[cos q, sin q]`` so that the map is continuous on the circle; velocities enter as they are.
The result is then standardised with the training set's mean and standard deviation, which
travel in the checkpoint.
"""

from dataclasses import dataclass, field

import numpy as np


def state_features(states, periodic: bool):
    """(..., 2n) states -> (..., 3n) features if ``periodic`` else the states themselves.

    Works for numpy arrays and torch tensors.
    """
    if not periodic:
        return states
    n = states.shape[-1] // 2
    q, v = states[..., :n], states[..., n:]
    if isinstance(states, np.ndarray):
        return np.concatenate([np.cos(q), np.sin(q), v], axis=-1)
    import torch  # only reached with torch tensors: inference never imports torch
    return torch.cat([torch.cos(q), torch.sin(q), v], dim=-1)


def feature_dim(num_joints: int, periodic: bool) -> int:
    return 3 * num_joints if periodic else 2 * num_joints


@dataclass
class StateEncoderSpec:
    """A ReLU MLP on standardised state features (``hidden``: the hidden layer widths)."""

    hidden: list[int] = field(default_factory=lambda: [16, 16, 16])

    type = "state"

    def validate(self):
        if any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in self.hidden):
            raise ValueError(f"StateEncoderSpec.hidden must be positive widths, got "
                             f"{self.hidden!r}")

    def __post_init__(self):
        self.hidden = list(self.hidden)
        self.validate()


@dataclass
class ImageEncoderSpec:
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
            if any(int(x) < 1 for x in getattr(self, name)):
                raise ValueError(f"ImageEncoderSpec.{name} must be positive, got "
                                 f"{getattr(self, name)!r}")
        if self.image_size < 1 or self.dense < 1:
            raise ValueError("ImageEncoderSpec.image_size and dense must be >= 1")

    def __post_init__(self):
        self.channels, self.kernels, self.strides = (list(self.channels), list(self.kernels),
                                                     list(self.strides))
        self.validate()

    def conv_output_size(self) -> int:
        size = self.image_size
        for kernel, stride in zip(self.kernels, self.strides):
            size = (size + 2 * (kernel // 2) - kernel) // stride + 1
        return size


EncoderSpec = StateEncoderSpec | ImageEncoderSpec
ENCODER_SPECS = {"state": StateEncoderSpec, "image": ImageEncoderSpec}
