"""Learned models: the switching density network and the baselines (fully connected, MDN).

All take standardised features (see :mod:`sdn_drake.features`) and carry their normalisation as
buffers, so a model maps raw joint states to outputs.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from sdn_drake.features import feature_dim, state_features
from sdn_drake.laws import PidLawFamily
from sdn_drake.models.switching import GumbelSwitch


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int) -> nn.Sequential:
    """Fully connected ReLU layers; the numpy policies evaluate exactly this layout."""
    layers, d = [], in_dim
    for h in hidden:
        layers += [nn.Linear(d, h), nn.ReLU()]
        d = h
    layers.append(nn.Linear(d, out_dim))
    return nn.Sequential(*layers)


class _StateInput(nn.Module):
    """Raw states -> standardised features."""

    def __init__(self, num_joints: int, periodic: bool):
        super().__init__()
        self.num_joints = num_joints
        self.periodic = periodic
        d = feature_dim(num_joints, periodic)
        self.register_buffer("feature_mean", torch.zeros(d))
        self.register_buffer("feature_std", torch.ones(d))

    def fit_normalisation(self, states: torch.Tensor):
        f = state_features(states, self.periodic)
        self.feature_mean.copy_(f.mean(0))
        self.feature_std.copy_(f.std(0).clamp_min(1e-6))

    def features(self, states):
        return (state_features(states, self.periodic) - self.feature_mean) / self.feature_std


class SwitchingDensityNetwork(_StateInput):
    """Observation -> one of K modes -> that mode's PID law parameters.

    encoder (ReLU MLP) -> logits (K) -> Gumbel switch -> bias-free ``nn.Linear(K, P)``. Column k
    of ``mode_parameters.weight`` is mode k's packed law parameters (see
    :class:`~sdn_drake.laws.PidLawFamily`), so a one-hot switch selects one law exactly.
    """

    def __init__(self, family: PidLawFamily, num_modes: int = 3,
                 hidden: tuple[int, ...] = (16, 16, 16), hard_switch: bool = False):
        if num_modes < 1:
            raise ValueError(f"num_modes must be >= 1, got {num_modes}")
        super().__init__(family.num_joints, family.wrap_error)
        self.family = family
        self.num_modes = num_modes
        self.encoder = mlp(feature_dim(family.num_joints, family.wrap_error), hidden, num_modes)
        self.switch = GumbelSwitch(hard=hard_switch)
        self.mode_parameters = nn.Linear(num_modes, family.num_learned, bias=False)

    def forward(self, states, temperature: float = 1.0):
        """Returns (logits (B, K), switch (B, K), packed law parameters (B, P))."""
        logits = self.encoder(self.features(states))
        switch = self.switch(logits, temperature)
        return logits, switch, self.mode_parameters(switch)

    def mode_table(self) -> torch.Tensor:
        """(K, P) packed parameters of every mode."""
        return self.mode_parameters.weight.detach().T.clone()


class FullyConnectedPolicy(_StateInput):
    """The paper's behaviour-cloning baseline: state -> action, ``limit * tanh`` output."""

    def __init__(self, num_joints: int, periodic: bool, action_limit: float | None,
                 hidden: tuple[int, ...] = (16, 16, 16)):
        super().__init__(num_joints, periodic)
        self.action_limit = action_limit
        self.net = mlp(feature_dim(num_joints, periodic), hidden, num_joints)

    def forward(self, states):
        out = self.net(self.features(states))
        return out if self.action_limit is None else self.action_limit * torch.tanh(out)


class MixtureDensityNetwork(_StateInput):
    """State -> K Gaussian components over the action (weights, means, log std devs)."""

    def __init__(self, num_joints: int, periodic: bool, num_components: int = 3,
                 hidden: tuple[int, ...] = (16, 16, 16)):
        super().__init__(num_joints, periodic)
        self.num_components = num_components
        self.net = mlp(feature_dim(num_joints, periodic), hidden,
                       num_components * (1 + 2 * num_joints))

    def forward(self, states):
        """Returns (logits (B, K), means (B, K, n), log_std (B, K, n))."""
        out = self.net(self.features(states))
        k, n = self.num_components, self.num_joints
        logits = out[:, :k]
        means = out[:, k:k + k * n].reshape(-1, k, n)
        log_std = out[:, k + k * n:].reshape(-1, k, n).clamp(math.log(1e-3), math.log(10.0))
        return logits, means, log_std
