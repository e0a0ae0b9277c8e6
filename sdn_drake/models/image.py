"""Image-input models for goal identification: SDN, CNN regressor and MDN with one encoder.

Images are (B, H, W, 3) uint8 RGB (the camera's colour image without alpha); the encoder scales
them to [-0.5, 0.5]. The laws' joint state [q, v] enters only the PD law, never the encoder.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from sdn_drake.laws import PidLawFamily
from sdn_drake.models.switching import GumbelSwitch


@dataclass(frozen=True)
class CnnSpec:
    """A small convolutional encoder: conv layers (channels, kernel, stride), then a dense layer."""

    image_size: int = 64
    channels: tuple[int, ...] = (16, 32, 32)
    kernels: tuple[int, ...] = (5, 5, 3)
    strides: tuple[int, ...] = (2, 2, 2)
    dense: int = 64

    def to_json(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_json(cls, d) -> "CnnSpec":
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


def conv_encoder(spec: CnnSpec, out_dim: int) -> nn.Sequential:
    """conv(k, stride s, padding k // 2) + ReLU per layer, flatten, dense + ReLU, linear."""
    layers, c, size = [], 3, spec.image_size
    for channels, kernel, stride in zip(spec.channels, spec.kernels, spec.strides):
        layers += [nn.Conv2d(c, channels, kernel, stride, kernel // 2), nn.ReLU()]
        c = channels
        size = (size + 2 * (kernel // 2) - kernel) // stride + 1
    layers += [nn.Flatten(), nn.Linear(c * size * size, spec.dense), nn.ReLU(),
               nn.Linear(spec.dense, out_dim)]
    return nn.Sequential(*layers)


def image_tensor(images) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float in [-0.5, 0.5]."""
    x = torch.as_tensor(images)
    return x.permute(0, 3, 1, 2).to(torch.float32) / 255.0 - 0.5


class ImageSwitchingDensityNetwork(nn.Module):
    """Image -> CNN -> logits (K) -> Gumbel switch -> bias-free layer -> that mode's law
    parameters (for the inspection family: the goal configuration)."""

    observation = "image"

    def __init__(self, family: PidLawFamily, num_modes: int, cnn: CnnSpec = CnnSpec(),
                 hard_switch: bool = False):
        super().__init__()
        self.family = family
        self.num_modes = num_modes
        self.cnn = cnn
        self.encoder = conv_encoder(cnn, num_modes)
        self.switch = GumbelSwitch(hard=hard_switch)
        self.mode_parameters = nn.Linear(num_modes, family.num_learned, bias=False)

    def logits(self, images):
        return self.encoder(image_tensor(images))

    def forward(self, images, temperature: float = 1.0):
        logits = self.logits(images)
        switch = self.switch(logits, temperature)
        return logits, switch, self.mode_parameters(switch.to(self.mode_parameters.weight.dtype))

    def mode_table(self) -> torch.Tensor:
        return self.mode_parameters.weight.detach().T.clone()


class ImageGoalRegressor(nn.Module):
    """The CNN baseline: image -> the law's learned parameters directly (no switch)."""

    observation = "image"

    def __init__(self, family: PidLawFamily, cnn: CnnSpec = CnnSpec()):
        super().__init__()
        self.family = family
        self.cnn = cnn
        self.encoder = conv_encoder(cnn, family.num_learned)
        self.register_buffer("output_offset", torch.zeros(family.num_learned, dtype=torch.float64))

    def forward(self, images):
        return self.encoder(image_tensor(images)).double() + self.output_offset


class ImageMixtureDensityNetwork(nn.Module):
    """The MDN baseline: image -> K mixture weights and K law parameter sets."""

    observation = "image"

    def __init__(self, family: PidLawFamily, num_components: int, cnn: CnnSpec = CnnSpec()):
        super().__init__()
        self.family = family
        self.num_components = num_components
        self.cnn = cnn
        self.encoder = conv_encoder(cnn, num_components * (1 + family.num_learned))
        self.register_buffer("output_offset", torch.zeros(family.num_learned, dtype=torch.float64))

    def forward(self, images):
        out = self.encoder(image_tensor(images)).double()
        k = self.num_components
        return out[:, :k], out[:, k:].reshape(len(out), k, -1) + self.output_offset
