import math
import zipfile

import numpy as np
import pytest
import torch

import sdn_drake
from sdn_drake.checkpoint import CheckpointError, read_checkpoint, write_checkpoint
from sdn_drake.demonstrations import Demonstrations
from sdn_drake.laws import PidLawFamily, history_sums
from sdn_drake.diagrams import PendulumClosedLoop
from sdn_drake.models.io import describe, load_model, save_model
from sdn_drake.models.training import BaselineConfig, SdnConfig, train_baseline, train_sdn
from sdn_drake.pendulum import GYM_PENDULUM
from sdn_drake.features import StateEncoderSpec
from sdn_drake.systems import (FixedLawController, LawPolicyController, PolicyController,
                               SdnController, SwitchPerceptron, controller_for)


@pytest.fixture(scope="module")
def small_models(tmp_path_factory):
    rng = np.random.default_rng(0)
    states = np.stack([rng.uniform(-math.pi, math.pi, 400), rng.uniform(-6, 6, 400)], 1)
    actions = np.clip(-2.0 * np.sin(states[:, :1]) + 0.3 * states[:, 1:], -2, 2)
    family = GYM_PENDULUM.law_family()
    demos = Demonstrations.from_arrays(states, actions, family.dt)
    folder = tmp_path_factory.mktemp("ckpt")
    paths = {}
    sdn, _ = train_sdn(demos, family, config=SdnConfig(epochs=3), seed=0)
    fc, _ = train_baseline("regressor", demos, family, config=BaselineConfig(epochs=3), seed=0)
    mdn, _ = train_baseline("mdn", demos, family, config=BaselineConfig(epochs=3), seed=0)
    mdn_law, _ = train_baseline("mdn", demos, family,
                                config=BaselineConfig(epochs=3, target="law"), seed=0)
    for name, model in (("sdn", sdn), ("fc", fc), ("mdn", mdn), ("mdn_law", mdn_law)):
        paths[name] = folder / f"{name}.npz"
        save_model(model, paths[name], {"seed": 0})
    return states, {"sdn": sdn, "fc": fc, "mdn": mdn}, paths


def _torch_action(kind, model, states):
    family = GYM_PENDULUM.law_family()
    s = torch.as_tensor(states)
    with torch.no_grad():
        if kind == "sdn":
            _, _, packed = model(s)
            params = family.unpack_torch(packed)
            return family.saturate(family.action_mean_torch(params, s[:, :1], s[:, 1:])).numpy()
        if kind == "fc":
            return model(s).numpy()
        logits, means, _ = model(s)
        best = logits.argmax(-1)
        return family.saturate(means[torch.arange(len(s)), best]).numpy()


@pytest.mark.parametrize("kind", ["sdn", "fc", "mdn"])
def test_round_trip_gives_identical_actions(small_models, kind):
    states, models, paths = small_models
    expected = _torch_action(kind, models[kind], states)
    np.testing.assert_allclose(sdn_drake.load(paths[kind]).action(states), expected,
                               rtol=1e-12, atol=1e-12)
    reloaded, config = load_model(paths[kind])
    assert config["model"] == {"sdn": "sdn", "fc": "regressor", "mdn": "mdn"}[kind]
    np.testing.assert_array_equal(_torch_action(kind, reloaded, states), expected)


def test_sdn_controller_in_diagram_matches_plain_python(small_models):
    _, _, paths = small_models
    policy = sdn_drake.load(paths["sdn"])
    loop = PendulumClosedLoop(SdnController(paths["sdn"]))
    r = loop.rollout([0.4, 1.0], steps=80)
    for state, action, mode in zip(r.states, r.actions, r.modes):
        a, m = policy.act(state)
        assert m == mode
        assert a[0] == pytest.approx(action, abs=1e-12)


def test_sdn_controller_outputs_active_parameters(small_models):
    _, _, paths = small_models
    controller = SdnController(paths["sdn"])
    context = controller.CreateDefaultContext()
    controller.get_input_port(0).FixValue(context, [math.pi + 0.1, 0.2])
    state = controller.EvalUniquePeriodicDiscreteUpdate(context)
    context.SetDiscreteState(state)
    mode = int(controller.GetOutputPort("mode").Eval(context)[0])
    np.testing.assert_array_equal(controller.GetOutputPort("parameters").Eval(context),
                                  controller.mode_parameters[mode])


def test_policy_controller_runs_baselines(small_models):
    _, _, paths = small_models
    for kind in ("fc", "mdn"):
        r = PendulumClosedLoop(PolicyController(paths[kind])).rollout([0.1, 0.0], steps=10)
        np.testing.assert_allclose(r.actions, sdn_drake.load(paths[kind]).action(r.states)[:, 0])


def test_wrong_shaped_state_is_rejected(small_models):
    _, _, paths = small_models
    policy = sdn_drake.load(paths["sdn"])
    with pytest.raises(ValueError, match="with 2 entries"):
        policy.act([0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="NaN"):
        policy.act([float("nan"), 0.0])
    for bad in (-1, 3, True, 1.0):
        with pytest.raises(ValueError, match="mode must be an integer"):
            policy.parameters(bad)


def test_missing_and_corrupt_checkpoints_raise_clear_errors(small_models, tmp_path):
    _, _, paths = small_models
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        sdn_drake.load(tmp_path / "nope.npz")
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(paths["sdn"].read_bytes()[:200])
    with pytest.raises(CheckpointError, match="corrupt"):
        sdn_drake.load(corrupt)
    not_ours = tmp_path / "other.npz"
    np.savez(not_ours, x=np.zeros(3))
    with pytest.raises(CheckpointError, match="not an"):
        sdn_drake.load(not_ours)


def test_mismatched_checkpoint_raises_clear_error(small_models, tmp_path):
    _, models, paths = small_models
    description, _, arrays = read_checkpoint(paths["sdn"])
    description.num_modes = 5
    bad = tmp_path / "bad.npz"
    write_checkpoint(bad, description, arrays)
    for loader in (sdn_drake.load, load_model):
        with pytest.raises(CheckpointError, match="has shape .* the config implies"):
            loader(bad)
    arrays = dict(arrays)
    arrays["mode_parameters.weight"] = np.full_like(arrays["mode_parameters.weight"], np.nan)
    write_checkpoint(bad, describe(models["sdn"]), arrays)
    with pytest.raises(CheckpointError, match="NaN"):
        sdn_drake.load(bad)
    with pytest.raises(CheckpointError, match="needs an sdn"):
        SdnController(paths["fc"])


def test_expected_array_shapes_match_every_torch_model(small_models):
    """The shapes a checkpoint is checked against are exactly the torch models' state_dicts."""
    _, models, _ = small_models
    for model in models.values():
        assert describe(model).array_shapes() == {k: tuple(v.shape)
                                                  for k, v in model.state_dict().items()}


def test_old_checkpoint_format_is_named(tmp_path):
    old = tmp_path / "old.npz"
    np.savez(old, format=np.array("sdn-drake-checkpoint-v1"), config=np.array("{}"))
    with pytest.raises(CheckpointError, match="sdn-drake-checkpoint-v1 is not read"):
        sdn_drake.load(old)


def test_nan_state_stops_the_simulation_naming_the_port(small_models):
    _, _, paths = small_models
    for controller in (SdnController(paths["sdn"]), PolicyController(paths["fc"]),
                       FixedLawController(GYM_PENDULUM.law_family(), [-10.0, -2.0, -3.0], 0.05)):
        context = controller.CreateDefaultContext()
        controller.GetInputPort("state").FixValue(context, [float("nan"), 0.0])
        with pytest.raises(ValueError, match="'state'.*NaN"):
            controller.EvalUniquePeriodicDiscreteUpdate(context)


def test_checkpoint_loading_never_unpickles(small_models, tmp_path):
    _, _, paths = small_models
    with zipfile.ZipFile(paths["sdn"]) as z:
        assert all(name.endswith(".npy") for name in z.namelist())
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, format=np.array("sdn-drake-checkpoint-v2"),
             config=np.array([{"kind": "sdn"}], dtype=object))
    with pytest.raises(CheckpointError, match="Python objects") as err:
        sdn_drake.load(pickled)
    assert "allow_pickle" not in str(err.value)


def test_integral_history_is_drake_state_and_matches_the_law():
    """A family with an integral term keeps its last L positions as discrete state; the actions
    in closed loop equal the law evaluated on the logged history."""
    family = PidLawFamily(num_joints=1, learned=("kp", "kd", "ki"),
                          fixed={"reference": (math.pi,)}, wrap_error=True, action_limit=2.0,
                          integral_window=3, dt=GYM_PENDULUM.control_period)

    controller = FixedLawController(family, [-10.0, -2.0, -1.5], family.dt)
    assert controller.num_discrete_state_groups() == 4          # action, mode, params, history
    r = PendulumClosedLoop(controller).rollout([math.pi + 0.3, 0.0], steps=40)
    total, count = history_sums(r.states[:, :1], np.zeros(len(r.states), int), 3)
    expected = family.action(family.unpack(np.array([-10.0, -2.0, -1.5])), r.states[:, :1],
                             r.states[:, 1:], total, count)[:, 0]
    np.testing.assert_allclose(r.actions, expected, atol=1e-12)


@pytest.mark.parametrize("kind", ["sdn", "regressor", "mdn"])
def test_per_joint_limits_and_wrap_agree_between_torch_and_numpy(kind, tmp_path):
    """A two-joint family with one wrapped, saturated joint and one plain, unlimited joint:
    the numpy Policy gives the torch model's actions."""
    family = PidLawFamily(num_joints=2, learned=["kp", "kd", "log_noise"],
                          wrap_joints=[True, False], action_limits=[1.0, None])
    rng = np.random.default_rng(3)
    states = rng.normal(size=(300, 4)) * 3
    actions = family.saturate(-2.0 * states[:, :2] - 0.5 * states[:, 2:])
    demos = Demonstrations.from_arrays(states, actions, family.dt)
    if kind == "sdn":
        model, _ = train_sdn(demos, family, config=SdnConfig(num_modes=2, epochs=2), seed=0)
    else:
        model, _ = train_baseline(kind, demos, family, config=BaselineConfig(epochs=2), seed=0)
    save_model(model, tmp_path / "m.npz")
    s = torch.as_tensor(states)
    with torch.no_grad():
        if kind == "sdn":
            params = family.unpack_torch(model(s)[2])
            expected = family.saturate(family.action_mean_torch(params, s[:, :2], s[:, 2:]))
        elif kind == "regressor":
            expected = model(s)
        else:
            logits, means, _ = model(s)
            expected = family.saturate(means[torch.arange(len(s)), logits.argmax(-1)])
    got = sdn_drake.load(tmp_path / "m.npz").action(states)
    np.testing.assert_allclose(got, expected.numpy(), rtol=1e-12, atol=1e-12)
    assert np.abs(got[:, 0]).max() <= 1.0


@pytest.mark.parametrize("wrap,hidden", [([True, True], [16, 16]), ([True, False], [8]),
                                         ([False, False], [])])
def test_controller_switch_in_drakes_mlp_is_the_policys(wrap, hidden, tmp_path):
    """A state SDN's controller runs its switch in Drake's MultilayerPerceptron (its own
    [sin, cos] inputs, the standardisation folded in): its logits must be the policy's to
    rounding, for periodic, mixed and plain joints and any depth, and the controller's mode
    and law the policy's."""
    family = PidLawFamily(num_joints=2, learned=["kp", "kd", "log_noise"], wrap_joints=wrap,
                          action_limits=[1.0, None])
    rng = np.random.default_rng(5)
    states = rng.normal(size=(500, 4)) * 4
    actions = family.saturate(-2.0 * states[:, :2] - 0.5 * states[:, 2:])
    demos = Demonstrations.from_arrays(states, actions, family.dt)
    model, _ = train_sdn(demos, family, StateEncoderSpec(hidden=hidden),
                         SdnConfig(num_modes=3, epochs=2), seed=0)
    save_model(model, tmp_path / "m.npz")
    policy = sdn_drake.load(tmp_path / "m.npz")
    switch = SwitchPerceptron(policy)
    logits = policy.switch_logits(states)
    assert len(np.unique(logits.argmax(-1))) > 1    # the modes to compare are not all one
    np.testing.assert_allclose([switch.logits(x) for x in states], logits, rtol=0, atol=1e-12)
    controller = SdnController(policy)
    context = controller.CreateDefaultContext()
    for state in states[:50]:
        mode, params = controller.select_law(context, state)
        assert mode == policy.mode(state)
        np.testing.assert_array_equal(params, policy.mode_table[mode])


def test_quadratic_switch_stays_in_numpy(tmp_path):
    """Drake's MLP has no product features: a quadratic-gate SDN checkpoint (the mixture of
    experts) is refused by SwitchPerceptron and its controller evaluates the policy."""
    family = GYM_PENDULUM.law_family()
    rng = np.random.default_rng(1)
    states = np.stack([rng.uniform(-3, 3, 200), rng.uniform(-6, 6, 200)], 1)
    demos = Demonstrations.from_arrays(states, np.clip(-states[:, 1:], -2, 2), family.dt)
    model, _ = train_sdn(demos, family, StateEncoderSpec(hidden=[], quadratic=True),
                         SdnConfig(epochs=1), seed=0)
    save_model(model, tmp_path / "q.npz")
    policy = sdn_drake.load(tmp_path / "q.npz")
    with pytest.raises(ValueError, match="product features"):
        SwitchPerceptron(policy)
    controller = SdnController(policy)
    context = controller.CreateDefaultContext()
    for state in states[:20]:
        assert controller.select_law(context, state)[0] == policy.mode(state)


def _switch_probabilities(policy, state):
    logits = policy.switch_logits(state)
    p = np.exp(logits - logits.max())
    return p / p.sum()


@pytest.mark.parametrize("kind", ["sdn", "mdn_law"])
def test_sampled_switch_draws_modes_with_the_switchs_probabilities(small_models, kind):
    """switch='sample': the mode at sample k is drawn from the switch's probabilities with
    noise that depends on (seed, k) alone; over many samples each mode's frequency is its
    probability (within 4 standard errors), the same seed repeats the draws, another seed
    gives others."""
    states, _, paths = small_models
    policy = sdn_drake.load(paths[kind])
    # a state where the switch is unsure, so that a draw differs from the argmax
    state = states[np.argmin([_switch_probabilities(policy, x).max() for x in states])]
    p = _switch_probabilities(policy, state)
    assert p.max() < 0.9
    controller = controller_for(paths[kind], switch="sample", seed=3)
    context = controller.CreateDefaultContext()
    draws = 4000
    modes = []
    for k in range(draws):
        context.SetTime(k * controller.period)
        modes.append(controller.select_law(context, state)[0])
    frequency = np.bincount(modes, minlength=len(p)) / draws
    np.testing.assert_allclose(frequency, p, atol=4 * np.sqrt(0.25 / draws))
    # the parameters are the drawn mode's (component's)
    mode, params = controller.select_law(context, state)
    expected = policy.mode_and_law_parameters(state, gumbel=controller.gumbel(context))
    assert mode == expected[0]
    np.testing.assert_array_equal(params, expected[1])
    # another stream draws independently: at one sample, across 4000 streams, the same law
    streams = []
    for stream in range(draws):
        controller.set_draw_stream(context, stream)
        streams.append(controller.select_law(context, state)[0])
    np.testing.assert_allclose(np.bincount(streams, minlength=len(p)) / draws, p,
                               atol=4 * np.sqrt(0.25 / draws))
    again = controller_for(paths[kind], switch="sample", seed=3)
    other = controller_for(paths[kind], switch="sample", seed=4)
    first = []
    for c, out in ((again, first), (other, [])):
        ctx = c.CreateDefaultContext()
        for k in range(200):
            ctx.SetTime(k * c.period)
            out.append(c.select_law(ctx, state)[0])
        if c is other:
            assert out != modes[:200]
    assert first == modes[:200]
    argmax = LawPolicyController(paths[kind])
    assert argmax.select_law(argmax.CreateDefaultContext(), state)[0] == int(p.argmax())


def test_sampled_switch_in_drakes_mlp_draws_what_the_policy_draws(small_models):
    """A state SDN's switch runs in Drake's MLP: with the same Gumbel noise it picks the mode
    the numpy Policy picks."""
    states, _, paths = small_models
    policy = sdn_drake.load(paths["sdn"])
    switch = SwitchPerceptron(policy)
    rng = np.random.default_rng(0)
    for state in states[:100]:
        gumbel = -np.log(-np.log(rng.random(policy.num_modes)))
        assert switch.mode(state, gumbel) == policy.mode_and_law_parameters(
            state, gumbel=gumbel)[0]


def test_sampled_closed_loop_repeats_exactly(small_models):
    """A simulation with switch='sample' from t = 0 gives the same modes and states however
    often it runs: the draws are not a stream that earlier runs advance."""
    _, _, paths = small_models
    def loop():
        return PendulumClosedLoop(controller_for(paths["sdn"], switch="sample", seed=1))
    first = loop().rollout([2.5, 0.0], steps=100)
    reused = loop()
    reused.rollout([-1.0, 3.0], steps=37)              # another run first
    second = reused.rollout([2.5, 0.0], steps=100)
    # the same draws (the states agree to the reused integrator's accuracy, not bit for bit)
    np.testing.assert_array_equal(first.modes, second.modes)
    np.testing.assert_array_equal(first.states, loop().rollout([2.5, 0.0], steps=100).states)
    argmax = PendulumClosedLoop(controller_for(paths["sdn"])).rollout([2.5, 0.0], steps=100)
    assert not np.array_equal(argmax.modes, first.modes)     # the draws did something


def test_bad_switch_settings_are_named(small_models, tmp_path):
    states, _, paths = small_models
    with pytest.raises(ValueError, match="switch must be one of"):
        SdnController(paths["sdn"], switch="mean")
    with pytest.raises(ValueError, match="seed must be"):
        SdnController(paths["sdn"], switch="sample", seed=-1)
    with pytest.raises(ValueError, match="needs a checkpoint that predicts law"):
        controller_for(paths["mdn"], switch="sample")     # a state MDN predicts actions
    with pytest.raises(ValueError, match="switch must be one of"):
        controller_for(paths["fc"], switch="Sample")
    controller = SdnController(paths["sdn"], switch="sample")
    with pytest.raises(ValueError, match="stream must be a whole number"):
        controller.set_draw_stream(controller.CreateDefaultContext(), -1)
    policy = sdn_drake.load(paths["sdn"])
    with pytest.raises(ValueError, match=r"gumbel must have shape \(\d+,\)"):
        policy.mode_and_law_parameters(states[0], gumbel=np.zeros((2, policy.num_modes)))
    with pytest.raises(ValueError, match="gumbel must have shape"):
        policy.mode_and_law_parameters(states[0], gumbel=np.zeros(policy.num_modes + 1))
    family = GYM_PENDULUM.law_family()
    demos = Demonstrations.from_arrays(states, -states[:, 1:], family.dt)
    regressor, _ = train_baseline("regressor", demos, family,
                                  config=BaselineConfig(epochs=1, target="law"), seed=0)
    save_model(regressor, tmp_path / "law_fc.npz")
    with pytest.raises(ValueError, match="no switch"):
        LawPolicyController(tmp_path / "law_fc.npz", switch="sample")
    with pytest.raises(ValueError, match="no switch"):
        sdn_drake.load(tmp_path / "law_fc.npz").mode_and_law_parameters(
            states[0], gumbel=np.zeros(1))
    controller_for(tmp_path / "law_fc.npz", switch="sample")   # nothing to draw: accepted


def test_draw_stream_is_set_in_the_controllers_context_never_another_systems(small_models):
    """A diagram's root context reaches the controller's own parameter; a plant's context is
    refused (it used to overwrite the plant's parameter 0, the pendulum's mass)."""
    _, _, paths = small_models
    loop = PendulumClosedLoop(SdnController(paths["sdn"], switch="sample"))
    root = loop.diagram.CreateDefaultContext()
    controller, plant = loop.controller, loop.plant
    controller.set_draw_stream(root, 7)
    assert controller.GetMyContextFromRoot(root).get_numeric_parameter(0).GetAtIndex(0) == 7
    mine = controller.GetMyMutableContextFromRoot(root)
    controller.set_draw_stream(mine, 4)
    assert mine.get_numeric_parameter(0).GetAtIndex(0) == 4
    mass = plant.get_parameters(plant.GetMyContextFromRoot(root)).mass()
    with pytest.raises(ValueError, match="this controller's context or the root context"):
        controller.set_draw_stream(plant.GetMyMutableContextFromRoot(root), 5)
    assert plant.get_parameters(plant.GetMyContextFromRoot(root)).mass() == mass


def test_an_image_checkpoint_is_refused_by_the_state_loop_and_named_by_policy(tmp_path):
    from sdn_drake.features import ImageEncoderSpec
    from sdn_drake.models.networks import SwitchingDensityNetwork
    path = tmp_path / "image_sdn.npz"
    save_model(SwitchingDensityNetwork(ImageEncoderSpec(), GYM_PENDULUM.law_family(), 2), path)
    with pytest.raises(ValueError, match="reads a camera image .* no camera"):
        PendulumClosedLoop(SdnController(path))
    with pytest.raises(ValueError, match="reads a camera image, not a state"):
        sdn_drake.load(path).mode(np.zeros(2))
    with pytest.raises(CheckpointError, match="is a folder, not a checkpoint file"):
        sdn_drake.load(tmp_path)
