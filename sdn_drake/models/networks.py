"""The learned models: the switching density network and its two baselines, on any encoder.

Every model is an encoder (:mod:`sdn_drake.models.encoders`: state MLP or image CNN) followed by a
head, and every model has ``log_likelihood(observations, states, actions, law_inputs)``: the
per-sample log-likelihood of the demonstrated actions, the quantity all of them are trained on
(the FC regressor of actions, trained by squared error, is the one exception).

- :class:`SwitchingDensityNetwork`: logits (K) -> Gumbel switch -> bias-free ``Linear(K, P)``;
  column k of its weight is mode k's packed law parameters, so a one-hot switch selects one law.
- :class:`MixtureDensityNetwork`: K mixture weights and K components, each either a Gaussian
  over the action (``target="action"``) or a set of law parameters (``target="law"``).
- :class:`Regressor`: the observation -> the action (``"action"``, the paper's FC baseline) or
  the law parameters (``"law"``, the CNN baseline) directly, no switch.

States are ``[q, v]`` (B, 2n) in Drake's order; actions (B, n) in the family's units.
"""

import math

import numpy as np
import torch
from torch import nn

from sdn_drake.laws import PidLawFamily, censored_normal_log_prob
from sdn_drake.models.encoders import build_encoder
from sdn_drake.models.switching import GumbelSwitch

TARGETS = ("action", "law")


def mixture_log_likelihood(log_weights, component_log_likelihoods):
    """log sum_k w_k p_k per sample: (B, K) log weights and (B, K) log-likelihoods -> (B,)."""
    return torch.logsumexp(log_weights + component_log_likelihoods, dim=-1)


def law_log_likelihood(family, states, actions, packed, law_inputs=None):
    """Log-likelihood of ``actions`` (..., m) at ``states`` (..., 2n) under the laws with
    packed parameters ``packed`` (..., P), summed over actuators; the leading axes broadcast.
    ``law_inputs``: what the family's law reads besides the state (see
    :class:`~sdn_drake.models.training.TrainingData`)."""
    return family.batch_log_likelihood_torch(family.unpack_torch(packed), states, actions,
                                             law_inputs)


def _per_mode(law_inputs):
    """Law inputs given a mode axis (after the sample axis), to broadcast over K laws."""
    return None if law_inputs is None else tuple(None if a is None else a[:, None]
                                                 for a in law_inputs)


def table_log_likelihoods(family, table, states, actions, law_inputs=None):
    """(B, K) log-likelihood of every sample under every row of the (K, P) parameter table
    (one broadcast evaluation of all K laws)."""
    return law_log_likelihood(family, states[:, None], actions[:, None], table[None],
                              _per_mode(law_inputs))


def _check_target(target: str):
    if target not in TARGETS:
        raise ValueError(f"target must be one of {TARGETS}, got {target!r}")


class SwitchingDensityNetwork(nn.Module):
    """Observation -> one of K modes -> that mode's PID law parameters.

    Args:
        encoder: a spec from :mod:`sdn_drake.features` (what the switch reads).
        family: the PID law family of every mode.
        num_modes: K.
        hard_switch: straight-through Gumbel-softmax (one-hot forward) during training.
    """

    kind = "sdn"

    def __init__(self, encoder, family: PidLawFamily, num_modes: int = 3,
                 hard_switch: bool = False):
        if num_modes < 1:
            raise ValueError(f"num_modes must be >= 1, got {num_modes}")
        super().__init__()
        self.family = family
        self.num_modes = num_modes
        self.encoder = build_encoder(encoder, family, num_modes)
        self.switch = GumbelSwitch(hard=hard_switch)
        self.mode_parameters = nn.Linear(num_modes, family.num_learned, bias=False).double()

    def logits(self, observations):
        """(B, K) switch logits."""
        return self.encoder(observations)

    def forward(self, observations, temperature: float = 1.0):
        """Returns (logits (B, K), switch (B, K), packed law parameters (B, P))."""
        logits = self.logits(observations)
        switch = self.switch(logits, temperature)
        return logits, switch, self.mode_parameters(switch.double())

    def mode_table(self) -> torch.Tensor:
        """(K, P) packed parameters of every mode."""
        return self.mode_parameters.weight.detach().T.clone()

    def mode_log_likelihoods(self, states, actions, law_inputs=None):
        """(B, K) log-likelihood of every sample under every mode's law."""
        return table_log_likelihoods(self.family, self.mode_parameters.weight.T, states,
                                     actions, law_inputs)

    def log_likelihood(self, observations, states, actions, law_inputs=None):
        """(B,) log marginal likelihood with the softmax switch, log sum_k p_k p(u | law k)."""
        log_weights = torch.log_softmax(self.logits(observations).double(), -1)
        return mixture_log_likelihood(log_weights, self.mode_log_likelihoods(states, actions,
                                                                             law_inputs))


class MixtureDensityNetwork(nn.Module):
    """Observation -> K mixture weights and K components (see the module docstring)."""

    kind = "mdn"

    def __init__(self, encoder, family: PidLawFamily, num_components: int = 3,
                 target: str = "action"):
        _check_target(target)
        super().__init__()
        self.family = family
        self.num_components = num_components
        self.target = target
        n, k = family.num_actions, num_components
        per_component = 2 * n if target == "action" else family.num_learned
        self.encoder = build_encoder(encoder, family, k * (1 + per_component))
        if target == "law":
            self.register_buffer("output_offset",
                                 torch.zeros(family.num_learned, dtype=torch.float64))

    def forward(self, observations):
        """target "action": (logits (B, K), means (B, K, n), log_std (B, K, n));
        target "law": (logits (B, K), packed law parameters (B, K, P))."""
        out = self.encoder(observations).double()
        k, n = self.num_components, self.family.num_actions
        if self.target == "law":
            return out[:, :k], out[:, k:].reshape(len(out), k, -1) + self.output_offset
        means = out[:, k:k + k * n].reshape(-1, k, n)
        log_std = out[:, k + k * n:].reshape(-1, k, n).clamp(math.log(1e-3), math.log(10.0))
        return out[:, :k], means, log_std

    def log_likelihood(self, observations, states, actions, law_inputs=None):
        if self.target == "law":
            logits, params = self(observations)
            per_component = law_log_likelihood(self.family, states[:, None], actions[:, None],
                                               params, _per_mode(law_inputs))
        else:
            logits, means, log_std = self(observations)
            per_component = censored_normal_log_prob(means, log_std, actions[:, None, :],
                                                     self.family.limit_vector).sum(-1)
        return mixture_log_likelihood(torch.log_softmax(logits, -1), per_component)


class Regressor(nn.Module):
    """Observation -> the action (limit * tanh when the family saturates) or the packed law
    parameters, with no switch."""

    kind = "regressor"

    def __init__(self, encoder, family: PidLawFamily, target: str = "action"):
        _check_target(target)
        super().__init__()
        self.family = family
        self.target = target
        self.encoder = build_encoder(encoder, family, family.num_actions if target == "action"
                                     else family.num_learned)
        if target == "law":
            self.register_buffer("output_offset",
                                 torch.zeros(family.num_learned, dtype=torch.float64))

    def forward(self, observations):
        out = self.encoder(observations)
        if self.target == "law":
            return out.double() + self.output_offset
        limit = self.family.limit_vector
        if limit is None:
            return out
        finite = torch.as_tensor(np.isfinite(limit))
        return torch.where(finite, torch.as_tensor(np.nan_to_num(limit, posinf=0.0),
                                                   dtype=out.dtype) * torch.tanh(out), out)

    def log_likelihood(self, observations, states, actions, law_inputs=None):
        if self.target != "law":
            raise ValueError("an action regressor has no likelihood; it is fitted by squared "
                             "error")
        return law_log_likelihood(self.family, states, actions, self(observations), law_inputs)


MODEL_CLASSES = {cls.kind: cls for cls in (SwitchingDensityNetwork, MixtureDensityNetwork,
                                           Regressor)}
