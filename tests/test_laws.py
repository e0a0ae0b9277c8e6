import math
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.stats import norm

import sdn_drake
from sdn_drake.config import config_from_dict, config_from_yaml, config_to_dict, dump_config
from sdn_drake.features import feature_dim, state_features
from sdn_drake.laws import PidLawFamily, censored_normal_log_prob, history_sums, wrap_angle


def _random_family_and_params(rng, integral):
    n = 3
    family = PidLawFamily(num_joints=n, learned=("kp", "kd", "reference", "log_noise")
                          + (("ki",) if integral else ()), wrap_error=True, action_limit=1.5,
                          integral_window=4 if integral else 0, dt=0.05)
    packed = rng.normal(size=(7, family.num_learned))
    return family, packed


@pytest.mark.parametrize("integral", [False, True])
def test_torch_and_numpy_laws_agree(integral):
    rng = np.random.default_rng(0)
    family, packed = _random_family_and_params(rng, integral)
    q, v = rng.normal(size=(7, 3)) * 4, rng.normal(size=(7, 3))
    hsum, hcount = rng.normal(size=(7, 3)), rng.integers(0, 5, size=7).astype(float)
    args = (hsum, hcount) if integral else (None, None)
    expected = family.action_mean(family.unpack(packed), q, v, *args)
    t = torch.as_tensor
    got = family.action_mean_torch(family.unpack_torch(t(packed)), t(q), t(v),
                                   *(t(a) if a is not None else None for a in args))
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-12, atol=1e-12)


def test_pack_unpack_round_trip_and_fixed_values():
    family = PidLawFamily(num_joints=2, learned=("reference",), fixed={"kp": (-3.0, -4.0)})
    packed = np.array([0.1, 0.2])
    params = family.unpack(packed)
    np.testing.assert_array_equal(params["kp"], [-3.0, -4.0])
    np.testing.assert_array_equal(params["kd"], [0.0, 0.0])
    np.testing.assert_array_equal(family.pack(params), packed)
    assert config_from_yaml(PidLawFamily, dump_config(family), "test") == family
    assert config_from_dict(PidLawFamily, config_to_dict(family), "test") == family


def test_law_wraps_and_saturates():
    family = PidLawFamily(num_joints=1, learned=("kp",), fixed={"reference": (math.pi,)},
                          wrap_error=True, action_limit=2.0)
    params = family.unpack(np.array([1.0]))
    # theta = -pi + 0.1 is 0.1 rad past upright the other way round: error +0.1, not -2pi+0.1.
    assert family.action(params, np.array([-math.pi + 0.1]), np.array([0.0]))[0] == \
        pytest.approx(0.1)
    # error +3 rad gives 3 N·m before the 2 N·m limit
    assert family.action(params, np.array([math.pi + 3.0]), np.array([0.0]))[0] == 2.0
    assert wrap_angle(np.array([math.pi + 3.0 - math.pi]))[0] == pytest.approx(3.0)


def test_censored_likelihood_keeps_gradient_when_saturated():
    mean = torch.tensor([1.0, 3.0], dtype=torch.float64, requires_grad=True)
    log_sigma = torch.zeros(2, dtype=torch.float64)
    ll = censored_normal_log_prob(mean, log_sigma, torch.tensor([2.0, 2.0], dtype=torch.float64),
                                  2.0)
    ll.sum().backward()
    assert torch.all(mean.grad > 0)          # pushing the mean up raises P(u >= limit)
    # the censored probability is a probability: log <= 0 and matches the normal tail
    from scipy.stats import norm
    np.testing.assert_allclose(ll.detach().numpy(), norm.logcdf([-1.0, 1.0]), rtol=1e-10)


def test_history_sums_respect_episodes():
    q = np.arange(6, dtype=float)[:, None]
    episode = np.array([0, 0, 0, 1, 1, 1])
    total, count = history_sums(q, episode, window=2)
    np.testing.assert_array_equal(total[:, 0], [0, 0, 1, 0, 3, 7])
    np.testing.assert_array_equal(count, [0, 1, 2, 0, 1, 2])


@pytest.mark.parametrize("bad", [dict(learned=("kq",)), dict(action_limit=0.0),
                                 dict(learned=("ki",)), dict(learned=("kp",), fixed={"kp": 1.0})])
def test_family_rejects_bad_config(bad):
    kwargs = dict(num_joints=1, learned=("kp",))
    kwargs.update(bad)
    with pytest.raises(ValueError):
        PidLawFamily(**kwargs)


def _mixed_family(**overrides):
    settings = dict(num_joints=3, learned=["kp", "kd", "reference", "log_noise"],
                    wrap_joints=[True, False, True], action_limits=[1.5, None, 0.7])
    settings.update(overrides)
    return PidLawFamily(**settings)


def test_per_joint_wrap_and_limits_numpy_and_torch_agree():
    family = _mixed_family()
    rng = np.random.default_rng(1)
    packed = rng.normal(size=(50, family.num_learned))
    q, v = rng.normal(size=(50, 3)) * 5, rng.normal(size=(50, 3)) * 3
    params = family.unpack(packed)
    expected = family.action(params, q, v)
    t = torch.as_tensor
    got = family.saturate(family.action_mean_torch(family.unpack_torch(t(packed)), t(q), t(v)))
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-12, atol=1e-12)
    # joint 1 is neither wrapped nor limited; joints 0 and 2 are both
    e = q - params["reference"]
    np.testing.assert_allclose(expected[:, 1], params["kp"][:, 1] * e[:, 1]
                               + params["kd"][:, 1] * v[:, 1])
    assert np.abs(expected[:, 0]).max() <= 1.5 and np.abs(expected[:, 2]).max() <= 0.7
    assert np.abs(expected[:, 1]).max() > 1.5
    np.testing.assert_array_equal(family.wrap_mask, [True, False, True])
    np.testing.assert_array_equal(family.limit_vector, [1.5, np.inf, 0.7])


def test_per_joint_censoring_and_gradients_are_finite():
    family = _mixed_family(learned=["kp", "log_noise"])
    mean = torch.tensor([[5.0, 5.0, -5.0]], dtype=torch.float64, requires_grad=True)
    action = torch.tensor([[1.5, 5.0, -0.7]], dtype=torch.float64)
    ll = censored_normal_log_prob(mean, torch.zeros(1, 3, dtype=torch.float64), action,
                                  family.limit_vector)
    ll.sum().backward()
    assert torch.all(torch.isfinite(mean.grad))
    np.testing.assert_allclose(ll.detach().numpy()[0], [norm.logcdf(3.5), norm.logpdf(0.0),
                                                        norm.logcdf(4.3)], rtol=1e-10)


def test_per_joint_family_round_trips_yaml_and_features_match():
    family = _mixed_family(actuation="acceleration")
    text = dump_config(family)
    assert "action_limits: [1.5, null, 0.7]" in text
    assert config_from_yaml(PidLawFamily, text, "test") == family
    assert config_from_dict(PidLawFamily, config_to_dict(family), "test") == family
    states = np.random.default_rng(2).normal(size=(4, 6))
    features = state_features(states, family.wrap_mask)
    assert features.shape == (4, feature_dim(3, family.wrap_mask)) == (4, 8)
    np.testing.assert_allclose(features, np.c_[np.cos(states[:, [0, 2]]),
                                               np.sin(states[:, [0, 2]]), states[:, 1:2],
                                               states[:, 3:]])
    np.testing.assert_allclose(state_features(torch.as_tensor(states), family.wrap_mask).numpy(),
                               features)
    # all joints wrapped is the earlier layout exactly
    np.testing.assert_allclose(state_features(states, [True] * 3), state_features(states, True))


@pytest.mark.parametrize("bad", [dict(wrap_joints=[True]), dict(action_limits=[1.0, 0.0, None]),
                                 dict(action_limit=1.0), dict(actuation="velocity"),
                                 dict(wrap_error=True)])
def test_per_joint_family_rejects_bad_fields(bad):
    with pytest.raises(ValueError):
        _mixed_family(**bad)


@pytest.mark.parametrize("name", ["pendulum", "arm"])
def test_checkpoints_written_at_d7cc5e9_still_load_and_act_the_same(name):
    """Checkpoints made by the code at commit d7cc5e9 (before per-joint wrap and limits and
    the actuation field; see tests/data) load, and give the actions they gave then."""
    data = Path(__file__).parent / "data"
    policy = sdn_drake.load(data / f"d7cc5e9_{name}_sdn.npz")
    probe = np.load(data / f"d7cc5e9_{name}_probe.npz")
    np.testing.assert_array_equal(policy.mode(probe["states"]), probe["modes"])
    np.testing.assert_allclose(policy.action(probe["states"]), probe["actions"], rtol=1e-12)
    assert policy.family.actuation == "torque" and policy.family.action_limits == []
