import numpy as np
import pytest
import torch

from sdn_drake.models.engine import fit


def _flushing() -> bool:
    """Whether this thread treats subnormal floats as zero (1e-41 is subnormal in float32)."""
    return bool(np.float32(1e-38) / np.float32(1e3) == 0)


def _fit(batch_loss, model=None):
    """Two epochs of two batches of ``model`` (default: a fresh one) under ``batch_loss``."""
    return fit(torch.nn.Linear(1, 1) if model is None else model, batch_loss, 8, epochs=2,
               batch_size=4, learning_rate=1e-2, learning_rate_decay=True,
               generator=torch.Generator().manual_seed(0))


def test_training_flushes_subnormals_and_restores_the_mode_after():
    seen = []
    model = torch.nn.Linear(1, 1)

    def batch_loss(indices, temperature):
        seen.append(_flushing())
        loss = model(torch.ones(len(indices), 1)).pow(2).mean()
        return loss, {"loss": loss}

    assert not _flushing()
    history = _fit(batch_loss, model)
    assert seen == [True] * 4 and len(history["loss"]) == 2
    assert not _flushing()


def test_an_interrupted_training_restores_the_mode_too():
    def interrupted(indices, temperature):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _fit(interrupted)
    assert not _flushing()

    torch.set_flush_denormal(True)      # a caller that flushes keeps flushing
    try:
        with pytest.raises(KeyboardInterrupt):
            _fit(interrupted)
        assert _flushing()
    finally:
        torch.set_flush_denormal(False)
