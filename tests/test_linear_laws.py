"""Law families linear in their weights over named features: parsing, the one numpy/torch
definition, the plant terms, Drake's AcrobotSpongController expressed exactly, the noise floor,
the continuous-time controller under Drake's Linearize and scalar conversion."""

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, InitializeAutoDiff
from pydrake.examples import AcrobotPlant, AcrobotSpongController
from pydrake.systems.primitives import Linearize

from sdn_drake.testing import systems as testing_systems
from sdn_drake.config import ConfigError, dump_config
from sdn_drake.demonstrations import Demonstrations
from sdn_drake.diagrams.fixed_mode import mode_closed_loop
from sdn_drake.families import family_from_dict, load_family
from sdn_drake.linear_laws import LinearLawFamily, law_mean, parse_feature
from sdn_drake.model_files import PlantModelError
from sdn_drake.models.io import save_model
from sdn_drake.models.training import SdnConfig, train_sdn
from sdn_drake.policy import Policy
from sdn_drake.systems.continuous import ContinuousLawController

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "families"


@pytest.fixture(scope="module")
def acrobot():
    return testing_systems.acrobot_spong()


def _random_states(count, seed=0):
    rng = np.random.default_rng(seed)
    return np.c_[rng.uniform(-8, 8, (count, 2)), rng.uniform(-5, 5, (count, 2))]


def test_features_parse_and_bad_ones_are_named():
    assert parse_feature("energy*v1", 2) == [("energy",), ("v", 1)]
    assert parse_feature("cos(q1) * e3", 2) == [("cos", 1), ("e", 3)]
    with pytest.raises(ValueError, match="factor 'w1' is not one of"):
        parse_feature("w1", 2)
    with pytest.raises(ValueError, match="needs an index below 2"):
        parse_feature("q2", 2)
    with pytest.raises(ValueError, match="unknown term 'kp'"):
        LinearLawFamily(num_joints=1, fixed={"kp": [1.0]})
    with pytest.raises(ValueError, match="reference must be 2 finite numbers"):
        LinearLawFamily(num_joints=1, reference=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="actuated_joints must be distinct joint indices"):
        LinearLawFamily(num_joints=2, actuated_joints=[2])
    with pytest.raises(ValueError, match="action_limits must be 1 entries"):
        LinearLawFamily(num_joints=2, actuated_joints=[1], action_limits=[1.0, 2.0])
    with pytest.raises(ValueError, match="fixed\\['e0'\\] must be 2 numbers"):
        LinearLawFamily(num_joints=2, fixed={"e0": [1.0, 2.0, 3.0]})


def test_family_files_read_both_kinds_and_the_shipped_ones_equal_the_demonstrators(tmp_path):
    """Every family file under examples/families is the family its demonstrator or task uses
    (so a file cannot drift from the code), and ``law: linear`` selects the linear family."""
    from sdn_drake.diagrams.inspection import DEFAULT_INSPECTION
    from sdn_drake.pendulum import GYM_PENDULUM
    from sdn_drake.tasks.suitcase import DEFAULT_SUITCASE
    expected = {name: make().family for name, make in testing_systems.SYSTEMS.items()}
    expected.update(pendulum=GYM_PENDULUM.law_family(),
                    inspection=DEFAULT_INSPECTION.law_family(),
                    suitcase=DEFAULT_SUITCASE.law_family())
    files = sorted(EXAMPLES.glob("*.yaml"))
    assert {f.stem for f in files} == set(expected)
    for path in files:
        assert load_family(path) == expected[path.stem], path.name
    linear = load_family(EXAMPLES / "acrobot_spong.yaml")
    assert isinstance(linear, LinearLawFamily) and linear.num_actions == 1
    path = tmp_path / "round.yaml"
    path.write_text(dump_config(linear))
    assert load_family(path) == linear
    path.write_text("law: linear\nnum_joints: 1\nfeatures: [x0]\n")
    with pytest.raises(ConfigError, match="round.yaml.*factor 'x0'"):
        load_family(path)
    assert family_from_dict({"law": "linear", "num_joints": 1}, "checkpoint") == \
        LinearLawFamily(num_joints=1)


def test_numpy_and_torch_give_the_same_law(acrobot):
    family = acrobot.family
    states = _random_states(64)
    inputs = family.law_inputs(states)
    rng = np.random.default_rng(1)
    packed = rng.normal(size=(3, family.num_learned))
    numpy_mean = law_mean(family, family.unpack(packed[:, None]),
                          tuple(None if a is None else a[None] for a in inputs))
    torch_inputs = tuple(None if a is None else torch.as_tensor(a)[None] for a in inputs)
    torch_mean = law_mean(family, family.unpack_torch(torch.as_tensor(packed)[:, None]),
                          torch_inputs)
    np.testing.assert_allclose(torch_mean.numpy(), numpy_mean, rtol=1e-12, atol=1e-12)
    assert numpy_mean.shape == (3, 64, 1)


def test_the_family_expresses_drakes_acrobot_spong_controller_exactly(acrobot):
    """Drake's controller's output equals the law of the branch its own rule picks, with the
    swing-up's k_e, k_p, k_d and the LQR gain as weights, to 1e-9 N·m (saturation included)."""
    controller = AcrobotSpongController()
    context = controller.CreateDefaultContext()
    family = acrobot.family
    states = _random_states(400, seed=3)
    expected = []
    for x in states:
        controller.get_input_port(0).FixValue(context, x)
        expected.append(controller.get_output_port(0).Eval(context)[0])
    modes = np.array([testing_systems.acrobot_spong_mode(x) for x in states])
    assert 0 < modes.mean() < 1
    laws = family.unpack(acrobot.laws[modes])
    learned = family.saturate(law_mean(family, laws, family.law_inputs(states)))[:, 0]
    np.testing.assert_allclose(learned, expected, atol=1e-9)


def test_plant_terms_are_the_acrobots_mass_matrix_bias_and_energy(acrobot):
    plant = AcrobotPlant()
    context = plant.CreateDefaultContext()
    terms = acrobot.family.plant_terms()
    for x in _random_states(5, seed=4):
        context.SetContinuousState(x)
        inverse = np.linalg.inv(plant.MassMatrix(context))
        bias = plant.DynamicsBiasTerm(context)
        gain, pfl_bias = terms.pfl(x)
        np.testing.assert_allclose(gain, [[1 / inverse[1, 1]]], rtol=1e-10)
        np.testing.assert_allclose(pfl_bias, [inverse[0, 1] * bias[0] / inverse[1, 1]
                                              + bias[1]], rtol=1e-9, atol=1e-9)
        assert terms.energy(x) == pytest.approx(plant.EvalKineticEnergy(context)
                                                + plant.EvalPotentialEnergy(context))


def test_a_plant_whose_actuators_do_not_fit_the_family_is_refused():
    with pytest.raises(PlantModelError, match=r"drive joints \[1\].*family says \[0\]; set actuated_joints to \[1\]"):
        LinearLawFamily(num_joints=2, actuated_joints=[0], pfl_features=["q0"],
                        plant=testing_systems.ACROBOT_URL)


def test_the_law_evaluates_in_autodiff_and_symbolic_form(acrobot):
    family = acrobot.family
    x = np.array([2.9, 0.2, 0.3, -0.4])
    law = family.unpack(acrobot.laws[0])
    value = law_mean(family, law, family.law_inputs(x))
    autodiff = InitializeAutoDiff(x)[:, 0]
    ad = law_mean(family, law, family.law_inputs(autodiff))
    assert ad[0].value() == pytest.approx(value[0], rel=1e-12)
    step = 1e-6
    numeric = [(law_mean(family, law, family.law_inputs(x + step * np.eye(4)[i]))[0]
                - value[0]) / step for i in range(4)]
    np.testing.assert_allclose(ExtractGradient(ad)[0], numeric, rtol=1e-4, atol=1e-3)


def test_the_noise_floor_bounds_an_exact_fits_likelihood():
    """Noise-free demonstrations of a law the family expresses: the likelihood stays bounded
    (the noise cannot shrink below min_noise), where without a floor it would grow without
    limit. Training approaches the bound from below; the exact law with a vanishing learned
    noise reaches it and no further."""
    family = LinearLawFamily(num_joints=1, features=["e0", "e1"], min_noise=0.01, dt=0.05)
    rng = np.random.default_rng(0)
    states = rng.uniform(-1, 1, (400, 2))
    actions = -3 * states[:, :1] - states[:, 1:]
    demos = Demonstrations.from_arrays(states, actions, 0.05, np.repeat(np.arange(8), 50))
    model, history = train_sdn(demos, family, config=SdnConfig(num_modes=1, epochs=40), seed=0)
    bound = -(-math.log(0.01) - 0.5 * math.log(2 * math.pi))   # NLL of sigma = min_noise
    assert bound <= history["final_nll"] < bound + 0.5
    # The start is the exact law; Adam's first steps are learning-rate sized however small
    # the (rounding-level) gradient, and the cosine decay brings the weights back.
    np.testing.assert_allclose(model.mode_table().numpy()[0, :2], [-3, -1], rtol=1e-3)
    assert history["start"] == "local_fit"
    inputs = [None if a is None else torch.as_tensor(a) for a in family.law_inputs(states)]
    exact = {"e0": torch.full((400, 1), -3.0, dtype=torch.float64),
             "e1": torch.full((400, 1), -1.0, dtype=torch.float64),
             "log_noise": torch.full((400, 1), -60.0, dtype=torch.float64)}
    nll = -family.batch_log_likelihood_torch(exact, torch.as_tensor(states),
                                             torch.as_tensor(actions), inputs).mean()
    assert float(nll) == pytest.approx(bound, abs=1e-9)


def _checkpoint(tmp_path, system) -> Policy:
    """An SDN checkpoint of ``system``'s family whose mode table is the true laws."""
    rng = np.random.default_rng(0)
    states = rng.uniform(-1, 1, (64, 4))
    demos = Demonstrations.from_arrays(states, rng.normal(size=(64, system.family.num_actions)),
                                       system.family.dt)
    model, _ = train_sdn(demos, system.family, config=SdnConfig(
        num_modes=system.num_modes, epochs=1, init="random"), seed=0)
    with torch.no_grad():
        model.mode_parameters.weight.copy_(torch.as_tensor(system.laws).T)
    save_model(model, tmp_path / "truth.npz")
    return Policy(tmp_path / "truth.npz")


def test_linearize_of_the_learned_loop_is_the_lqr_loop(tmp_path, acrobot):
    """Drake's Linearize of the plant with the continuous controller, its balance mode held or
    chosen by the switch, at upright: A - B K of AcrobotPlant's linearisation and Drake's LQR
    gain, to 1e-6. The symbolic form needs the mode held."""
    policy = _checkpoint(tmp_path, acrobot)
    plant = AcrobotPlant()
    context = plant.CreateDefaultContext()
    context.SetContinuousState([math.pi, 0, 0, 0])
    plant.get_input_port(0).FixValue(context, [0.0])
    linear = Linearize(plant, context)
    gain, _ = testing_systems._acrobot_lqr()
    expected = linear.A() - linear.B() @ gain
    for mode in (1, None):
        diagram = mode_closed_loop(acrobot.model, policy, mode)
        loop_context = diagram.CreateDefaultContext()
        loop_context.SetContinuousState([math.pi, 0, 0, 0])
        if mode is None:
            # the random switch of this checkpoint may pick either mode: hold what it picks
            if policy.mode(np.array([math.pi, 0, 0, 0])) != 1:
                continue
        np.testing.assert_allclose(Linearize(diagram, loop_context).A(), expected, atol=1e-6)
    held = ContinuousLawController(policy, 1)
    symbolic = held.ToSymbolic()
    assert symbolic.num_input_ports() == 1
    with pytest.raises(RuntimeError):
        ContinuousLawController(policy, None).ToSymbolic()
    autodiff = ContinuousLawController(policy, 0).ToAutoDiffXd()
    ad_context = autodiff.CreateDefaultContext()
    autodiff.get_input_port(0).FixValue(ad_context, [AutoDiffXd(v) for v in [0.1, 0, 0, 0]])
    assert np.isfinite(autodiff.get_output_port(0).Eval(ad_context)[0].value())



def test_a_gain_of_the_wrong_shape_is_one_line_naming_the_term(tmp_path):
    """A fixed weight with one number per joint where the family has one actuator, and a
    reference that is not a whole state: ConfigErrors naming the file, term and shape."""
    path = tmp_path / "family.yaml"
    path.write_text("law: linear\nnum_joints: 2\nactuated_joints: [1]\nfeatures: [e0, e1]\n"
                    "fixed: {e0: [1.0, 2.0]}\n")
    with pytest.raises(ConfigError, match=r"family.yaml.*fixed\['e0'\] must be 1 numbers "
                                          r"\(one per actuator\), got \[1.0, 2.0\]"):
        load_family(path)
    path.write_text("law: linear\nnum_joints: 2\nactuated_joints: [1]\nfeatures: [e0]\n"
                    "reference: [0.0, 0.0]\n")
    with pytest.raises(ConfigError, match=r"reference must be 4 finite numbers"):
        load_family(path)
