import math

import numpy as np
import pytest
import torch

import sdn_drake
from sdn_drake.demonstrations import Demonstrations
from sdn_drake.evaluation import best_mode_matching, gain_relative_errors, mode_agreement
from sdn_drake.models.experts import MixtureOfExpertsConfig, fit_mixture_of_experts
from sdn_drake.models.io import save_model
from sdn_drake.pendulum import GYM_PENDULUM

FAMILY = GYM_PENDULUM.law_family()
# Two PD laws (packed [kp, kd, log_noise]): a pump u = +2 v used at low speed, and a brake
# u = -3 e - 0.5 v at high speed. Both saturate at 2 N·m on most of their samples.
TRUE_TABLE = np.array([[0.0, 2.0, math.log(0.05)], [-3.0, -0.5, math.log(0.05)]])


@pytest.fixture(scope="module")
def two_mode_data():
    """1500 pairs from the two laws, switched on the speed (|v| < 2.5 rad/s: pump), which a
    quadratic gate on [cos q, sin q, v] can represent and a linear one cannot."""
    rng = np.random.default_rng(3)
    n = 1500
    states = np.stack([rng.uniform(0.0, 2.0 * math.pi, n), rng.uniform(-4.0, 4.0, n)], 1)
    modes = (np.abs(states[:, 1]) >= 2.5).astype(int)
    laws = [FAMILY.unpack(row) for row in TRUE_TABLE]
    means = np.choose(modes[:, None], [FAMILY.action_mean(law, states[:, :1], states[:, 1:])
                                       for law in laws])
    actions = FAMILY.saturate(means + 0.05 * rng.standard_normal((n, 1)))
    assert np.mean(np.abs(actions) >= 2.0 - 1e-9) > 0.5      # saturation matters here
    return Demonstrations.from_arrays(states, actions, FAMILY.dt), modes


def _scores(model, demos, modes):
    with torch.no_grad():
        predicted = model.logits(torch.as_tensor(demos.states)).argmax(-1).numpy()
    table = model.mode_table().numpy()
    matching = best_mode_matching(predicted, modes, 2, 2)
    errors = gain_relative_errors(FAMILY, table, TRUE_TABLE, matching)
    return mode_agreement(predicted, modes, 2, 2), max(errors.values())


@pytest.fixture(scope="module")
def censored_fit(two_mode_data):
    demos, _ = two_mode_data
    return fit_mixture_of_experts(demos, FAMILY, MixtureOfExpertsConfig(num_modes=2), seed=0)


def test_censored_em_recovers_both_laws_and_the_switch(two_mode_data, censored_fit):
    demos, modes = two_mode_data
    model, history = censored_fit
    agreement, gain_error = _scores(model, demos, modes)
    assert agreement > 0.98
    assert gain_error < 0.02
    assert history["converged"]
    objective = np.array(history["objective"])
    assert np.all(np.diff(objective) > -1e-9)         # EM never lowers its objective


def test_without_censoring_the_saturating_gains_come_out_wrong(two_mode_data, censored_fit):
    demos, modes = two_mode_data
    uncensored, _ = fit_mixture_of_experts(
        demos, FAMILY, MixtureOfExpertsConfig(num_modes=2, censored=False), seed=0)
    _, censored_error = _scores(censored_fit[0], demos, modes)
    _, uncensored_error = _scores(uncensored, demos, modes)
    assert uncensored_error > 0.2 > 10 * censored_error


def test_linear_gate_cannot_switch_on_speed(two_mode_data, censored_fit):
    demos, modes = two_mode_data
    linear, _ = fit_mixture_of_experts(
        demos, FAMILY, MixtureOfExpertsConfig(num_modes=2, quadratic_gate=False,
                                              iterations=30), seed=0)
    assert _scores(linear, demos, modes)[0] < _scores(censored_fit[0], demos, modes)[0] - 0.1


def test_saved_mixture_runs_as_an_sdn_checkpoint(two_mode_data, censored_fit, tmp_path):
    demos, _ = two_mode_data
    model, _ = censored_fit
    save_model(model, tmp_path / "moe.npz", {"seed": 0})
    policy = sdn_drake.load(tmp_path / "moe.npz")
    assert policy.model == "sdn" and policy.description.encoder.quadratic
    states = torch.as_tensor(demos.states)
    with torch.no_grad():
        logits = model.logits(states).numpy()
        _, _, packed = model(states)
    np.testing.assert_allclose(policy.switch_logits(demos.states), logits, rtol=1e-12,
                               atol=1e-12)
    np.testing.assert_array_equal(policy.mode(demos.states), logits.argmax(-1))
    np.testing.assert_array_equal(policy.law_parameters(demos.states), packed.numpy())


def test_same_seed_gives_the_same_fit(two_mode_data):
    demos, _ = two_mode_data
    config = MixtureOfExpertsConfig(num_modes=2, iterations=5)
    first, h1 = fit_mixture_of_experts(demos, FAMILY, config, seed=4)
    second, h2 = fit_mixture_of_experts(demos, FAMILY, config, seed=4)
    assert h1["nll"] == h2["nll"]
    assert torch.equal(first.mode_table(), second.mode_table())


@pytest.mark.parametrize("field, value", [("num_modes", 0), ("iterations", 0),
                                          ("tolerance", 0.0), ("expert_steps", 1.5),
                                          ("gate_l2", -1.0), ("censored", "yes"),
                                          ("init", "kmeans"), ("init_candidates", 1)])
def test_bad_config_is_rejected_naming_the_field(field, value):
    with pytest.raises(ValueError, match=f"MixtureOfExpertsConfig.{field}"):
        MixtureOfExpertsConfig(**{field: value})
