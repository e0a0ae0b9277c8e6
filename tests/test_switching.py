import numpy as np
import pytest
import torch

from sdn_drake.models.switching import GumbelSwitch, TemperatureSchedule


def test_hard_samples_are_one_hot_and_eval_is_argmax():
    torch.manual_seed(0)
    logits = torch.randn(64, 4)
    switch = GumbelSwitch(hard=True).train()
    y = switch(logits, 0.5)
    assert torch.all((y == 0) | (y == 1))
    assert torch.all(y.sum(-1) == 1)
    switch.eval()
    np.testing.assert_array_equal(switch(logits).argmax(-1), logits.argmax(-1))


def test_soft_samples_sharpen_as_temperature_falls():
    torch.manual_seed(0)
    logits = torch.randn(2000, 3)
    switch = GumbelSwitch().train()
    hot = switch(logits, 5.0).max(-1).values.mean()
    cold = switch(logits, 0.05).max(-1).values.mean()
    assert cold > 0.95 > hot


def test_schedule_is_monotone_from_start_to_end():
    schedule = TemperatureSchedule(2.0, 0.1)
    values = [schedule(e, 50) for e in range(50)]
    assert values[0] == pytest.approx(2.0) and values[-1] == pytest.approx(0.1)
    assert all(a >= b for a, b in zip(values, values[1:]))
    assert TemperatureSchedule(1.0, 0.1, anneal=False)(30, 50) == 1.0


def test_schedule_rejects_bad_values():
    with pytest.raises(ValueError):
        TemperatureSchedule(0.0, 0.1)
    with pytest.raises(ValueError):
        TemperatureSchedule(0.1, 1.0)
