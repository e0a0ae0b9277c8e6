"""The one training engine: epochs of shuffled mini-batches, Adam, a cosine schedule, progress and
a per-epoch history. Every model in sdn-drake is trained by :func:`fit`, with its loss as the
argument."""

import contextlib
import time
from collections import defaultdict
from typing import Callable

import numpy as np
import torch
from tqdm import tqdm

from sdn_drake.checks import TrainingDiverged
from sdn_drake.models.switching import TemperatureSchedule


def shuffled_batches(num: int, batch_size: int, generator: torch.Generator,
                     max_batches: int | None = None):
    """Shuffled index batches; an incomplete last batch is dropped (``drop_last``), since the
    batch cross-entropy regulariser assumes a batch large enough to show every mode. With
    ``max_batches`` only the first that many of the epoch's batches (a random part of the
    data, another each epoch)."""
    order = torch.randperm(num, generator=generator)
    stop = max(num - num % batch_size, min(num, batch_size))
    if max_batches is not None:
        stop = min(stop, max_batches * batch_size)
    for i in range(0, stop, batch_size):
        yield order[i:i + batch_size]


@contextlib.contextmanager
def flushing_denormals():
    """Treats subnormal floats as zero in this thread while training, and restores the previous
    mode after.

    A Gumbel-softmax at low temperature gives mode probabilities around 1e-40, subnormal in
    float32; the CPU handles those in microcode, and every convolution of the image encoder's
    backward pass that touches them ran about twice as slowly (a 64x64 image SDN: 14.1 s ->
    7.2 s for 15 epochs, the same trained weights). Numbers below 1.2e-38 (float32) or
    2.2e-308 (float64) are what changes; no loss term is that small. The flag is per thread
    (x86's MXCSR), which is why it is set and undone here rather than once per process.
    """
    was_flushing = bool(np.float32(1e-38) / np.float32(1e3) == 0)
    torch.set_flush_denormal(True)
    try:
        yield
    finally:
        torch.set_flush_denormal(was_flushing)


def fit(model: torch.nn.Module, batch_loss: Callable, num_samples: int, *, epochs: int,
        batch_size: int, learning_rate: float, learning_rate_decay: bool,
        generator: torch.Generator, temperature: TemperatureSchedule | None = None,
        after_epoch: Callable[[], dict] | None = None, progress: str | None = None,
        steps_per_epoch: int | None = None) -> dict:
    """Trains ``model`` in place and returns its history.

    Args:
        batch_loss: ``batch_loss(indices, temperature) -> (loss, terms)``: the loss of one
            mini-batch (a scalar tensor) and a dict of scalar tensors to log (e.g. nll).
        temperature: the Gumbel-softmax schedule (None for models without a switch).
        after_epoch: called in eval mode after every epoch; its dict entries are logged.
        progress: a tqdm label, or None for no bar.
        steps_per_epoch: at most this many Adam steps per epoch (None: one pass over the
            data), so that the budget, epochs x steps, does not grow with the samples.
    Returns:
        history: per-epoch lists (each term's batch mean, ``temperature``, after_epoch's
        entries) and ``seconds``.
    Raises:
        TrainingDiverged: where an epoch's logged term is NaN or infinite.
    """
    optimiser = torch.optim.Adam(model.parameters(), lr=learning_rate, foreach=True)
    schedule = (torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, epochs)
                if learning_rate_decay else None)
    history = defaultdict(list)
    start = time.perf_counter()
    with flushing_denormals():
        for epoch in tqdm(range(epochs), desc=progress, disable=progress is None, leave=False,
                          unit="epoch"):
            tau = None if temperature is None else temperature(epoch, epochs)
            model.train()
            sums, batches = defaultdict(float), 0
            for idx in shuffled_batches(num_samples, batch_size, generator, steps_per_epoch):
                loss, terms = batch_loss(idx, tau)
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                for name, value in terms.items():
                    sums[name] += float(value.detach())
                batches += 1
            if schedule is not None:
                schedule.step()
            for name, total in sums.items():
                history[name].append(total / batches)
                if not np.isfinite(total):
                    raise TrainingDiverged(
                        f"training diverged at epoch {epoch + 1} of {epochs}: the mean {name} "
                        f"is {total / batches} (learning rate {learning_rate}); lower the "
                        f"learning rate, or check the scale of the demonstrations")
            if tau is not None:
                history["temperature"].append(tau)
            if after_epoch is not None:
                model.eval()
                with torch.no_grad():
                    for name, value in after_epoch().items():
                        history[name].append(value)
    history = dict(history)
    history["seconds"] = time.perf_counter() - start
    model.eval()
    return history
