"""Tiny training runs must identify synthetic switched laws (no Drake involved), with every
option of the SDN's training."""

import numpy as np
import pytest
import torch

from sdn_drake.demonstrations import Demonstrations
from sdn_drake.features import StateEncoderSpec
from sdn_drake.evaluation import best_mode_matching, gain_relative_errors, mode_agreement
from sdn_drake.laws import PidLawFamily
from sdn_drake.models.initialisation import (LawSamples, applicable_strategy,
                                            initial_mode_parameters, kmeans)
from sdn_drake.models.training import SdnConfig, TrainingData, predict_modes, train_sdn

GAIN_FAMILY = PidLawFamily(num_joints=1, learned=("kp", "kd", "log_noise"), action_limit=None)


def _two_gain_laws(seed=1, count=1500):
    rng = np.random.default_rng(seed)
    q, v = rng.uniform(-1, 1, count), rng.uniform(-1, 1, count)
    true_mode = (q > 0).astype(int)                     # switching surface q = 0
    table = np.array([[-3.0, -1.0, np.log(0.02)], [2.0, 0.5, np.log(0.02)]])
    gains = table[true_mode]
    actions = gains[:, 0] * q + gains[:, 1] * v + 0.02 * rng.normal(size=q.shape)
    return Demonstrations.from_arrays(np.stack([q, v], 1), actions, 0.05), true_mode, table


def _identified(model, demos, true_mode, table, family=GAIN_FAMILY):
    predicted = predict_modes(model, TrainingData(demos, family, StateEncoderSpec())).numpy()
    matching = best_mode_matching(predicted, true_mode, 2, 2)
    errors = gain_relative_errors(family, model.mode_table().numpy(), table, matching)
    return mode_agreement(predicted, true_mode, 2, 2), max(errors.values())


@pytest.mark.parametrize("options", [{}, {"hard_switch": True}, {"relaxation": "parameters"}])
def test_tiny_sdn_identifies_two_mode_switched_law(options):
    demos, true_mode, table = _two_gain_laws()
    model, history = train_sdn(demos, GAIN_FAMILY, config=SdnConfig(
        num_modes=2, epochs=150, batch_size=128, **options), seed=0)
    agreement, gain_error = _identified(model, demos, true_mode, table)
    assert agreement > 0.97 and gain_error < 0.05
    assert len(history["nll"]) == 150 and np.isfinite(history["final_nll"])


def test_random_initialisation_is_honoured_and_still_trains():
    demos, true_mode, table = _two_gain_laws()
    config = SdnConfig(num_modes=2, epochs=1, batch_size=128, learning_rate=1e-12,
                       init="random", init_gain_std=0.5)
    model, _ = train_sdn(demos, GAIN_FAMILY, config=config, seed=0)
    kp = np.sort(model.mode_table().numpy()[:, 0])
    assert np.abs(kp - [-3.0, 2.0]).max() > 0.5   # N(0, 0.5^2) draws, not the local fit
    local, _ = train_sdn(demos, GAIN_FAMILY, config=SdnConfig(
        num_modes=2, epochs=1, batch_size=128, learning_rate=1e-12), seed=0)
    np.testing.assert_allclose(np.sort(local.mode_table().numpy()[:, 0]), [-3.0, 2.0], atol=0.1)


def test_state_sdn_learns_references_with_fixed_gains():
    """The implied-goal initialisation works for a state encoder too (a tour of two goals)."""
    rng = np.random.default_rng(2)
    family = PidLawFamily(num_joints=1, learned=("reference",),
                          fixed={"kp": (-4.0,), "kd": (-1.0,), "log_noise": (np.log(0.05),)})
    goals = np.array([-0.8, 0.9])
    q, v = rng.uniform(-1.5, 1.5, 2000), rng.uniform(-1, 1, 2000)
    true_mode = (v > 0).astype(int)                     # the goal depends on the direction
    actions = -4.0 * (q - goals[true_mode]) - v + 0.05 * rng.normal(size=q.shape)
    demos = Demonstrations.from_arrays(np.stack([q, v], 1), actions, 0.05)
    assert applicable_strategy(family, "auto") == "implied_goals"
    model, _ = train_sdn(demos, family, config=SdnConfig(num_modes=2, epochs=60,
                                                         batch_size=128), seed=0)
    np.testing.assert_allclose(np.sort(model.mode_table().numpy()[:, 0]), goals, atol=0.02)
    predicted = predict_modes(model, TrainingData(demos, family, StateEncoderSpec())).numpy()
    assert mode_agreement(predicted, true_mode, 2, 2) > 0.97


def test_kmeans_keeps_the_best_of_several_seedings_and_the_training_draws():
    """Two clusters of goals and a few outliers (a demonstration jammed against the case):
    one D² seeding can start a centre on the outliers and leave the clusters merged; the best
    of several seedings separates them at every seed. The first seeding draws from the
    training's generator as before, and nothing else does."""
    rng = np.random.default_rng(0)
    points = torch.as_tensor(np.vstack([rng.normal([0, 0], 0.05, (500, 2)),
                                        rng.normal([1, 0], 0.05, (500, 2)),
                                        rng.normal([0.5, 2], 0.05, (30, 2))]))

    def separated(centres):
        return sorted(np.round(centres[:, 0].numpy()).tolist()) == [0.0, 1.0] and \
            bool(np.all(np.abs(centres[:, 1].numpy()) < 0.2))

    single = [kmeans(points, 2, torch.Generator().manual_seed(s), seedings=1)
              for s in range(10)]
    assert not all(separated(c) for c in single)          # one seeding fails somewhere
    for s in range(10):
        generator, alone = torch.Generator().manual_seed(s), torch.Generator().manual_seed(s)
        assert separated(kmeans(points, 2, generator))
        kmeans(points, 2, alone, seedings=1)
        assert torch.equal(generator.get_state(), alone.get_state())


def test_initialisation_strategy_must_fit_the_family():
    with pytest.raises(ValueError, match="local_fit"):
        applicable_strategy(PidLawFamily(learned=("reference",), fixed={"kp": (-1.0,)}),
                            "local_fit")
    with pytest.raises(ValueError, match="implied_goals"):
        applicable_strategy(GAIN_FAMILY, "implied_goals")
    assert applicable_strategy(GAIN_FAMILY, "auto") == "local_fit"


def test_the_local_law_start_gives_the_same_bits_at_any_memory_address():
    """The local-law-fit start (least squares on each anchor's neighbours) must not depend on
    where its arrays sit in memory: the same data at 8 different 8-byte offsets gives the same
    bits (LAPACK's least squares did not, and training carried that into printed digits)."""
    demos, _, _ = _two_gain_laws()
    data = TrainingData(demos, GAIN_FAMILY, StateEncoderSpec())
    config = SdnConfig(num_modes=2)
    starts = []
    for offset in range(8):
        def placed(tensor):
            buffer = torch.empty(tensor.numel() + offset, dtype=tensor.dtype)
            return buffer[offset:].view(tensor.shape).copy_(tensor)
        starts.append(initial_mode_parameters(
            LawSamples(GAIN_FAMILY, placed(data.states), placed(data.actions)), 2, config,
            torch.Generator().manual_seed(0)))
    for start in starts[1:]:
        assert torch.equal(start, starts[0])
