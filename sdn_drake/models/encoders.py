"""Observation encoders: the part of every model that reads the observation.

An encoder maps an observation to a vector (the switch logits of an SDN, or a baseline's raw
outputs). Two kinds, each described by a typed spec (:mod:`sdn_drake.features`) that travels in
the checkpoint:

- :class:`StateEncoderSpec`: the joint state ``[q, v]`` -> features (``[cos q, sin q, v]`` for
  a family whose error wraps) -> standardised with the training set's mean and standard
  deviation (buffers) -> (with ``quadratic``: followed by their pairwise products) -> a ReLU
  MLP. Float64.
- :class:`ImageEncoderSpec`: a (B, H, W, 3) uint8 RGB image -> scaled to [-0.5, 0.5] -> conv
  layers (kernel k, stride s, padding k // 2, ReLU) -> dense + ReLU -> linear. Float32.

``sdn_drake.policy`` evaluates exactly these layouts with numpy; tests keep the two equal.
"""

import numpy as np
import torch
from torch import nn

from sdn_drake.features import (EncoderSpec, ImageEncoderSpec, StateEncoderSpec,
                                StateFeatureMap, feature_dim, quadratic_terms, state_features)
from sdn_drake.laws import PidLawFamily


def mlp(in_dim: int, hidden: list[int], out_dim: int) -> nn.Sequential:
    """Fully connected ReLU layers, then a linear output layer."""
    layers, d = [], in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ReLU()]
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


def build_encoder(spec: EncoderSpec, family: PidLawFamily, out_dim: int) -> nn.Module:
    """The torch module that a spec describes, with ``out_dim`` outputs."""
    if spec.type == "image":
        return ImageEncoder(spec, out_dim)
    return StateEncoder(family.num_joints, family.wrap_mask, spec.hidden, out_dim, spec.quadratic)



class StateEncoder(nn.Module):
    """Raw joint states (B, 2n) -> standardised features (and their products, if
    ``quadratic``) -> MLP -> (B, out_dim), float64."""

    observation = "state"
    eval_batch = None          # evaluates any number of states at once

    def __init__(self, num_joints: int, periodic, hidden: list[int], out_dim: int,
                 quadratic: bool = False):
        super().__init__()
        self.num_joints = num_joints
        self.periodic = periodic
        self.feature_map = StateFeatureMap(num_joints, periodic)
        self.spec = StateEncoderSpec(list(hidden), quadratic)
        d = feature_dim(num_joints, periodic)
        self.register_buffer("feature_mean", torch.zeros(d))
        self.register_buffer("feature_std", torch.ones(d))
        self.net = mlp(self.spec.input_dim(num_joints, periodic), hidden, out_dim)
        self.double()

    def fit_normalisation(self, states: torch.Tensor):
        """Sets the standardisation to the mean and standard deviation of ``states``' features."""
        mean, std = standardisation(states, self.periodic)
        self.feature_mean.copy_(mean)
        self.feature_std.copy_(std)

    def features(self, states):
        """What the MLP reads: standardised features (and their products if quadratic)."""
        z = (self.feature_map(states) - self.feature_mean) / self.feature_std
        return quadratic_terms(z) if self.spec.quadratic else z

    def forward(self, states):
        return self.net(self.features(states))


def standardisation(states: torch.Tensor, periodic):
    """(mean, std) of the state features; std floored at 1e-6 for constant features."""
    f = state_features(states, periodic)
    return f.mean(0), f.std(0).clamp_min(1e-6)


def image_tensor(images) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float32 in [-0.5, 0.5]."""
    x = torch.as_tensor(np.asarray(images))
    return x.permute(0, 3, 1, 2).to(torch.float32) / 255.0 - 0.5


class ImageEncoder(nn.Module):
    """RGB images (B, H, W, 3) uint8 -> CNN -> (B, out_dim), float32."""

    observation = "image"
    eval_batch = 256           # images are evaluated in chunks of this many

    def __init__(self, spec: ImageEncoderSpec, out_dim: int):
        super().__init__()
        self.spec = spec
        layers, c = [], 3
        for channels, kernel, stride in zip(spec.channels, spec.kernels, spec.strides):
            layers += [nn.Conv2d(c, channels, kernel, stride, kernel // 2), nn.ReLU()]
            c = channels
        size = spec.conv_output_size()
        layers += [nn.Flatten(), nn.Linear(c * size * size, spec.dense), nn.ReLU(),
                   nn.Linear(spec.dense, out_dim)]
        self.net = nn.Sequential(*layers)

    def forward(self, images):
        return self.net(image_tensor(images))
