"""The Gumbel-softmax switching layer and its temperature schedules."""

import math
from dataclasses import dataclass

import torch.nn.functional as F
from torch import nn

from sdn_drake.checks import Checked, positive, require


@dataclass
class TemperatureSchedule(Checked):
    """Gumbel-softmax temperature per epoch: exponential decay from ``start`` to ``end``.

    With ``anneal=False`` the temperature stays at ``start`` (the ablation's "no annealing").
    """

    start: float = 1.0
    end: float = 0.1
    anneal: bool = True

    def validate(self):
        positive(self, "start", "end")
        require(self, not self.anneal or self.end <= self.start, "end",
                f"<= start ({self.start}): an annealed temperature must not rise")

    def __call__(self, epoch: int, num_epochs: int) -> float:
        if not self.anneal or num_epochs <= 1:
            return self.start
        fraction = min(max(epoch / (num_epochs - 1), 0.0), 1.0)
        return self.start * math.exp(fraction * math.log(self.end / self.start))


class GumbelSwitch(nn.Module):
    """Logits (B, K) -> a relaxed one-hot mode (B, K).

    In training mode it draws a Gumbel-softmax sample at ``temperature`` (``hard=True``: one-hot
    forward, relaxed gradient); in eval mode it returns the one-hot of the argmax.
    """

    def __init__(self, hard: bool = False):
        super().__init__()
        self.hard = hard

    def forward(self, logits, temperature: float = 1.0):
        if self.training:
            return F.gumbel_softmax(logits, tau=temperature, hard=self.hard, dim=-1)
        return F.one_hot(logits.argmax(-1), logits.shape[-1]).to(logits.dtype)
