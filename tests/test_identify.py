"""Identify your own controller: K selection, dropping unused modes, the pipeline and its CLI."""

import json
import math

import numpy as np
import pytest
import torch

import sdn_drake
from sdn_drake import Demonstrations
from sdn_drake.testing import systems as testing_systems
from sdn_drake.analysis.plant_modes import analyse_plant_modes
from sdn_drake.cli import main
from sdn_drake.config import ConfigError, dump_config, load_config
from sdn_drake.diagrams.plant import PlantModelError, load_plant
from sdn_drake.files import mark_output_folder
from sdn_drake.features import StateEncoderSpec
from sdn_drake.laws import PidLawFamily
from sdn_drake.models.io import save_model
from sdn_drake.models.selection import (FitProblem, ModeCount, ModeSelectionConfig,
                                        choose_num_modes, drop_unused_modes, episode_errors,
                                        mean_and_standard_error, pooled_count,
                                        select_num_modes, split_episodes)
from sdn_drake.demonstrations import DemonstrationError
from sdn_drake.models.training import SdnConfig, TrainingData, train_sdn
from sdn_drake.systems import SdnController
from sdn_drake.tasks.execution import ExecutionConfig
from sdn_drake.tasks.identify import IdentifyConfig, _agreement


def _count(k, heldout, bic=0.0):
    return ModeCount(k, heldout, heldout, bic, k)


def test_criteria_pick_the_smallest_k_that_is_within_tolerance_or_least_bic():
    curve = [_count(1, 5.0, 9.0), _count(2, 1.0, 3.0), _count(3, 0.995, 2.0),
             _count(4, 0.99, 2.5)]
    assert choose_num_modes(curve, "heldout", 0.02) == 2
    assert choose_num_modes(curve, "heldout", 0.0) == 4
    assert choose_num_modes(curve, "bic", 0.02) == 3


def test_closed_loop_criterion_takes_the_smallest_k_within_standard_errors_of_the_best():
    curve = [_count(1, 5.0), _count(2, 1.0), _count(3, 0.9), _count(4, 0.8)]
    for count, error in zip(curve, [1.0, 0.5, 0.48, 0.6]):
        count.closed_loop_error, count.closed_loop_standard_error = error, 0.03
    assert choose_num_modes(curve, "closed_loop", 1.0) == 2     # 0.5 <= 0.48 + 0.03
    assert choose_num_modes(curve, "closed_loop", 0.5) == 3     # 0.5 > 0.48 + 0.015
    assert choose_num_modes(curve, "closed_loop", 0.0) == 3
    curve[2].closed_loop_standard_error = 0.01                  # only the best K's counts
    assert choose_num_modes(curve, "closed_loop", 1.0) == 3
    with pytest.raises(ValueError, match="closed_loop_standard_errors"):
        ModeSelectionConfig(closed_loop_standard_errors=-0.1)


def test_closed_loop_scores_are_the_mean_and_standard_error_over_episodes():
    mean, error = mean_and_standard_error([0.1, 0.2, 0.3, 0.4])
    assert mean == pytest.approx(0.25)
    assert error == pytest.approx(np.std([0.1, 0.2, 0.3, 0.4], ddof=1) / 2)
    assert mean_and_standard_error([0.7]) == (0.7, 0.0)     # one episode: no scatter
    assert episode_errors(np.array([0.1, 0.2]), 2) == [0.1, 0.2]
    for bad, episodes in ((0.7, 1), ([], 1), ([0.1, float("nan")], 2), ([[0.1, 0.2]], 2),
                          ([0.1, 0.2, 0.3], 2)):            # a scalar, per-frame errors, ...
        with pytest.raises(ValueError, match=f"one finite error per held-out episode "
                                             f"\\({episodes}\\)"):
            episode_errors(bad, episodes)
    with pytest.raises(ValueError, match="closed_loop_standard_errors must be finite"):
        ModeSelectionConfig(closed_loop_standard_errors=math.inf)
    curve = [_count(1, 1.0), _count(2, 0.9)]
    curve[0].closed_loop_error = curve[1].closed_loop_error = 0.5
    with pytest.raises(ValueError, match="its standard error"):
        choose_num_modes(curve, "closed_loop", 1.0)


def test_identify_refuses_the_closed_loop_criterion_it_cannot_run():
    with pytest.raises(ValueError, match="closed_loop' needs a closed loop of your plant"):
        IdentifyConfig(selection=ModeSelectionConfig(criterion="closed_loop"))


def _rollout_error_least_at_two_modes(model, heldout):
    """A stand-in for a closed loop (picklable): per-episode errors whose mean is least at
    K = 2, with a standard error of 0.1."""
    episodes = len(np.unique(heldout.episode))
    assert episodes == 2
    return 1.0 + abs(model.num_modes - 2) + np.array([-0.1, 0.1])


def test_closed_loop_selection_scores_every_k_by_its_rollout_and_needs_one():
    system = testing_systems.rotor_tour()
    demos = testing_systems.demonstrations(system, 300, seed=3)
    selection = ModeSelectionConfig(criterion="closed_loop", max_modes=4, restarts=2,
                                    patience=1)
    config = SdnConfig(num_modes=1, epochs=1)
    with pytest.raises(ValueError, match="needs a rollout"):
        select_num_modes(FitProblem(demos, system.family, StateEncoderSpec()), config,
                         selection)
    result = select_num_modes(FitProblem(demos, system.family, StateEncoderSpec(),
                                         _rollout_error_least_at_two_modes), config, selection)
    assert result.chosen == 2 and result.criterion == "closed_loop"
    assert [c.num_modes for c in result.curve] == [1, 2, 3]      # stops one K past the best
    assert [c.closed_loop_error for c in result.curve] == pytest.approx([2.0, 1.0, 2.0])
    assert [c.closed_loop_standard_error for c in result.curve] == pytest.approx([0.1] * 3)
    assert all(c.restart_closed_loop_error == [c.closed_loop_error] * 2 for c in result.curve)


def _rollout_error_by_episode(model, heldout):
    """A stand-in for a closed loop whose error grows with the held-out episode's label, so a
    pooled score shows which episodes it pooled; least at K = 2."""
    return 1.0 + abs(model.num_modes - 2) + 0.1 * np.unique(heldout.episode)


def test_closed_loop_selection_pools_the_splits_best_restarts():
    system = testing_systems.rotor_tour()
    demos = testing_systems.demonstrations(system, 300, seed=3)
    selection = ModeSelectionConfig(criterion="closed_loop", max_modes=4, restarts=2,
                                    splits=2, patience=1)
    result = select_num_modes(FitProblem(demos, system.family, StateEncoderSpec(),
                                         _rollout_error_by_episode),
                              SdnConfig(num_modes=1, epochs=1), selection)
    held = np.array(result.heldout_episodes)
    assert result.splits == 2 and len(held) == len(set(held)) == 4     # disjoint splits
    assert result.heldout_samples == int(np.isin(demos.episode, held).sum())
    assert result.chosen == 2 and [c.num_modes for c in result.curve] == [1, 2, 3]
    for c in result.curve:      # every episode of both splits, one error each
        assert c.closed_loop_error == pytest.approx(1 + abs(c.num_modes - 2) + 0.1 * held.mean())
        assert c.closed_loop_standard_error == pytest.approx(0.1 * np.std(held, ddof=1) / 2)
        assert len(c.restart_closed_loop_error) == len(c.restart_train_nll) == 4


def test_a_count_pools_each_splits_best_restart():
    def fit(train, heldout, samples, errors):
        return {"train_nll": train, "heldout_nll": heldout, "heldout_samples": samples,
                "bic_per_sample": 2 * train, "used_modes": len(errors), "seconds": 1.0,
                "closed_loop_errors": errors, "closed_loop_error": float(np.mean(errors))}
    fits = [[fit(1.0, 2.0, 100, [0.5, 0.7]), fit(0.9, 2.5, 100, [0.2, 0.4])],    # best: 2nd
            [fit(1.2, 3.0, 300, [0.3, 0.3, 0.6]), fit(1.1, 9.0, 300, [0.9, 0.9, 0.9])]]
    count = pooled_count(3, fits, "closed_loop_error")
    pooled = [0.2, 0.4, 0.3, 0.3, 0.6]
    assert count.closed_loop_error == pytest.approx(np.mean(pooled))
    assert count.closed_loop_standard_error == pytest.approx(np.std(pooled, ddof=1) / 5 ** 0.5)
    assert count.heldout_nll == pytest.approx((2.5 * 100 + 3.0 * 300) / 400)   # per sample
    assert count.train_nll == pytest.approx(1.05) and count.bic_per_sample == pytest.approx(2.1)
    assert count.used_modes == 3 and count.seconds == 4.0
    assert count.restart_closed_loop_error == pytest.approx([0.6, 0.3, 0.4, 0.9])
    by_likelihood = pooled_count(3, fits, "train_nll")      # 2nd restart of both splits
    assert by_likelihood.closed_loop_error == pytest.approx(np.mean([0.2, 0.4, 0.9, 0.9, 0.9]))


def test_split_holds_out_whole_episodes():
    demos = testing_systems.demonstrations(testing_systems.rotor_tour(), 500, seed=1)
    [(train, held, episodes)] = split_episodes(demos, 0.25, seed=0)
    assert len(train) + len(held) == len(demos) and len(episodes) == 2
    assert not set(np.unique(train.episode)) & set(np.unique(held.episode))
    splits = split_episodes(demos, 0.25, seed=0, splits=3)
    np.testing.assert_array_equal(splits[0][2], episodes)       # the first split is the same
    labels = np.concatenate([s[2] for s in splits])
    assert len(labels) == len(set(labels)) == 6
    for train, held, labels in splits:
        assert len(train) + len(held) == len(demos)
        np.testing.assert_array_equal(np.unique(held.episode), labels)
    with pytest.raises(DemonstrationError, match=r"4 disjoint held-out sets of 5 episode\(s\) "
                                                 r"need at least 20 episodes .* got 10"):
        split_episodes(demos, 0.5, seed=0, splits=4)
    one = Demonstrations.from_arrays(demos.states[:200], demos.actions[:200], 0.05)
    [(train, held, pieces)] = split_episodes(one, 0.2, seed=0)
    assert len(pieces) == 2 and len(held) == 40


def test_dropping_an_unused_mode_keeps_every_decision():
    system = testing_systems.rotor_tour()
    demos = testing_systems.demonstrations(system, 400, seed=2)
    model, _ = train_sdn(demos, system.family, None, SdnConfig(num_modes=3, epochs=2), 0)
    data = TrainingData(demos, system.family, model.encoder.spec)
    with torch.no_grad():       # make mode 1 lose everywhere
        model.encoder.net[-1].bias[1] -= 1e6
    pruned, kept = drop_unused_modes(model, data, 0.005)
    assert 1 not in kept and pruned.num_modes == len(kept) < 3
    states = torch.as_tensor(demos.states)
    before = model.logits(states).argmax(-1)
    after = torch.as_tensor(kept)[pruned.logits(states).argmax(-1)]
    assert torch.equal(before, after)
    torch.testing.assert_close(pruned.mode_table(), model.mode_table()[kept])


def _search(max_modes=5):
    return ModeSelectionConfig(max_modes=max_modes, restarts=1, epochs=40, patience=1)


@pytest.mark.slow
def test_auto_finds_five_goals_of_a_tour_that_hands_over_before_arriving(tmp_path):
    """rotor_tour: every goal lies in the next sector. K = 5 is chosen from K = 1..6,
    the goals come out within 1 degree, and the learned controller reproduces the
    demonstrator's trajectories on the plant."""
    system = testing_systems.rotor_tour()
    demos = testing_systems.demonstrations(system, 2500, seed=0)
    config = IdentifyConfig(restarts=1, execution=ExecutionConfig(workers=1),
                            sdn=SdnConfig(epochs=60), selection=_search(6))
    result = sdn_drake.identify(demos, system.family, modes="auto", out=tmp_path / "out",
                                plant=system.model, config=config)
    assert result.num_modes == 5
    assert [c["num_modes"] for c in result.selection["curve"]] == [1, 2, 3, 4, 5, 6]
    assert result.mode_agreement >= 0.95
    errors = testing_systems.law_errors(system, result.policy, result.policy.mode(demos.states),
                                        demos.teacher_mode)
    assert errors["reference_error_deg"] < 1.0
    closed = testing_systems.closed_loop_error(system, SdnController(result.policy),
                                               system.initial_states(3, seed=99), 40)
    assert closed["rms_deg_max"] < 2.0
    stability = json.loads((tmp_path / "out" / "stability.json").read_text())
    assert len(stability["modes"]) == 5
    for mode in stability["modes"]:       # inverse dynamics: settles on the goal, stable,
        assert mode["verdict"] == "asymptotically stable"     # in the next sector
        assert np.abs(mode["offset_from_reference"]).max() < 1e-6
        assert mode["mode_active_at_equilibrium"] is False
    report = (tmp_path / "out" / "report.md").read_text()
    assert "## Choosing K: K = 5" in report and "mode_regions.png" in report


@pytest.mark.slow
def test_cli_identifies_from_csv_with_a_family_file(tmp_path):
    """sdn-drake identify on a CSV of the two-joint arm with a per-joint limit, K given.
    (Two restarts chosen by likelihood: at this size single restarts with seeds 0 and 2 leave
    one joint of the far mode unfitted, with an inflated noise, and a higher NLL.)"""
    system = testing_systems.arm_gains()
    demos = testing_systems.demonstrations(system, 4000, seed=0)
    names = ["q0", "q1", "v0", "v1", "u0", "u1", "episode", "time", "mode"]
    table = np.c_[demos.states, demos.actions, demos.episode, demos.time, demos.teacher_mode]
    csv = tmp_path / "log.csv"
    np.savetxt(csv, table, delimiter=",", header=",".join(names), comments="", fmt="%.10g")
    family = tmp_path / "family.yaml"
    family.write_text(dump_config(system.family))
    assert "action_limits: [6.0, null]" in family.read_text()
    settings = tmp_path / "settings.yaml"
    settings.write_text(dump_config(IdentifyConfig(sdn=SdnConfig(epochs=100))))
    out = tmp_path / "out"
    code = main(["identify", str(csv), "--family", str(family), "--modes", "2", "--plant",
                 system.model, "--out", str(out), "--config", str(settings), "--restarts",
                 "2", "--workers", "1", "--no-progress"])
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["num_modes"] == 2 and metrics["selection"] is None
    assert metrics["mode_agreement"] >= 0.95
    assert {"sdn.npz", "report.md", "stability.json", "mode_sequence.png",
            "mode_projections.png"} <= {p.name for p in out.iterdir()}
    policy = sdn_drake.load(out / "sdn.npz")
    errors = testing_systems.law_errors(system, policy, policy.mode(demos.states),
                                        demos.teacher_mode)
    assert errors["gain_rel_error"] < 0.05


def test_cli_errors_are_one_line_with_exit_2(tmp_path, capsys):
    family = tmp_path / "family.yaml"
    family.write_text("num_joints: 1\nlearned: [kp, kd]\naction_limits: [0.0]\n")
    csv = tmp_path / "log.csv"
    csv.write_text("q0,v0,u0,episode\n0,0,1,0\n1,0,1,0\n")
    cases = [(["--family", str(family)], "action_limits[0] must be > 0"),
             (["--family", str(tmp_path / "none.yaml")], "cannot read the config file"),
             (["--family", str(family), "--modes", "many"], "modes must be 'auto'")]
    for extra, message in cases:
        code = main(["identify", str(csv), "--out", str(tmp_path / "o"), *extra])
        err = capsys.readouterr().err
        assert code == 2 and message in err and err.count("\n") == 1, err
    # a family no label-free start can serve (a StartError) is a user error too
    (tmp_path / "moving.csv").write_text("q0,v0,u0,episode\n0,0,1,0\n1,0,2,0\n")
    (tmp_path / "no_start.yaml").write_text("num_joints: 1\nlearned: [reference]\n"
                                            "fixed: {kp: [0.0]}\n")
    code = main(["identify", str(tmp_path / "moving.csv"), "--family",
                 str(tmp_path / "no_start.yaml"), "--period", "0.05", "--out",
                 str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "kp fixed at 0" in err and err.count("\n") == 1, err
    family.write_text("num_joints: 1\nlearned: [kp, kd]\n")
    code = main(["identify", str(csv), "--family", str(family), "--out", str(tmp_path / "o"),
                 "--plant", str(tmp_path / "robot.urdf")])
    assert code == 2
    assert "no 'time' column" in capsys.readouterr().err
    code = main(["identify", str(csv), "--family", str(family), "--out", str(tmp_path / "o"),
                 "--plant", "package://drake/examples/acrobot/Acrobot.urdf", "--period",
                 "0.05", "--modes", "1", "--quick", "--workers", "1", "--no-progress"])
    assert code == 2
    assert "a PID law family needs a fully actuated plant" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_family_yaml_names_what_each_mode_learns(tmp_path):
    path = tmp_path / "family.yaml"
    path.write_text("num_joints: 2\nlearned: [reference]\nfixed: {kp: [-4, -4], kd: [-3, -3]}\n"
                    "wrap_joints: [true, false]\naction_limits: [2.0, null]\ndt: 0.02\n"
                    "actuation: acceleration\n")
    family = load_config(PidLawFamily, path)
    assert family.learned == ["reference"] and family.actuation == "acceleration"
    np.testing.assert_array_equal(family.limit_vector, [2.0, math.inf])
    np.testing.assert_array_equal(family.wrap_mask, [True, False])


def test_torque_mode_settles_where_gravity_balances_its_law(tmp_path):
    """A torque PD law about a raised reference on Drake's pendulum settles below it, where
    kp (q* - reference) + gravity's generalized force = 0; Linearize says it is stable."""
    family = PidLawFamily(num_joints=1, learned=["kp", "kd", "reference"], dt=0.05)
    demos = Demonstrations.from_arrays(np.random.default_rng(0).normal(size=(50, 2)),
                                       np.zeros(50), 0.05)
    model, _ = train_sdn(demos, family, None, SdnConfig(num_modes=2, epochs=1), 0)
    with torch.no_grad():
        model.mode_parameters.weight.copy_(torch.tensor([[-20.0, -40.0], [-4.0, -8.0],
                                                         [1.0, 1.0]]))
    save_model(model, tmp_path / "sdn.npz")
    result = analyse_plant_modes(testing_systems.PENDULUM_URL,
                                 sdn_drake.load(tmp_path / "sdn.npz"))
    plant = load_plant(testing_systems.PENDULUM_URL)
    context = plant.CreateDefaultContext()
    offsets = []
    for mode, kp in zip(result["modes"], (-20.0, -40.0)):
        q = mode["equilibrium"][0]
        plant.SetPositions(context, [q])
        gravity = plant.CalcGravityGeneralizedForces(context)[0]
        assert kp * (q - 1.0) + gravity == pytest.approx(0.0, abs=1e-6)
        assert mode["verdict"] == "asymptotically stable"
        offsets.append(mode["offset_from_reference"][0])
    assert offsets[0] < offsets[1] < -0.01      # the softer law sags more


def test_identify_refuses_a_missing_plant_and_a_family_dt_off_the_data_before_fitting(
        tmp_path):
    """Both are checked before the first fit, so a typo does not cost the whole run."""
    rng = np.random.default_rng(0)
    q, v = rng.uniform(-1, 1, (2, 200, 1))
    demos = Demonstrations.from_arrays(np.hstack([q, v]), -2 * q - v, 0.05,
                                       np.repeat(np.arange(4), 50))
    config = IdentifyConfig.quick(modes=1)
    with pytest.raises(PlantModelError, match="robot.urdf: no such model file"):
        sdn_drake.identify(demos, PidLawFamily(), config=config, out=tmp_path / "a",
                           plant=tmp_path / "robot.urdf")
    with pytest.raises(DemonstrationError, match=r"sampled every 0.05 s .* dt is 0.1 s"):
        sdn_drake.identify(demos, PidLawFamily(dt=0.1), config=config, out=tmp_path / "b")
    assert not any(tmp_path.iterdir())


def test_agreement_takes_any_integer_labels_of_the_demonstrator():
    """Labels -1/+1 (a sign switch) score as 0/1 would: the matching numbers them in order."""
    class Modes:
        observation, num_modes = "state", 2

        def mode(self, states):
            return (states[:, 0] > 0).astype(int)
    q = np.linspace(-1, 1, 100)[:, None]
    for labels in ([-1, 1], [0, 1], [7, 3]):
        demos = Demonstrations.from_arrays(np.hstack([q, q]), q, 0.05, np.zeros(100),
                                           np.where(q[:, 0] > 0, labels[1], labels[0]))
        assert _agreement(Modes(), demos) == 1.0


def test_mode_count_may_be_a_number_or_text_in_a_config_file(tmp_path):
    path = tmp_path / "c.yaml"
    for text, expected in (("modes: 2\n", 2), ("modes: '3'\n", 3), ("modes: auto\n", "auto")):
        path.write_text(text)
        assert load_config(IdentifyConfig, path).modes == expected
    path.write_text("modes: 0\n")
    with pytest.raises(ConfigError, match="modes must be 'auto' or a whole number"):
        load_config(IdentifyConfig, path)


def test_a_diverging_fit_and_a_config_inside_out_are_one_line_errors(tmp_path, capsys):
    system = testing_systems.pendulum_gains()
    demos = testing_systems.demonstrations(system, 400, seed=0)
    data = tmp_path / "demos.npz"
    demos.save(data)
    family = tmp_path / "family.yaml"
    family.write_text(dump_config(system.family))
    settings = tmp_path / "lr.yaml"
    settings.write_text("sdn: {learning_rate: 1.0e+300}\n")
    code = main(["identify", str(data), "--family", str(family), "--modes", "2", "--quick",
                 "--config", str(settings), "--out", str(tmp_path / "o"), "--workers", "1",
                 "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and "training diverged at epoch" in err and ".partial-" not in err, err
    assert not (tmp_path / "o").exists()
    earlier = tmp_path / "earlier"                 # an sdn-drake folder holding the config
    earlier.mkdir()
    mark_output_folder(earlier)
    (earlier / "mine.yaml").write_text(dump_config(IdentifyConfig.quick()))
    code = main(["identify", str(data), "--family", str(family), "--config",
                 str(earlier / "mine.yaml"), "--out", str(earlier), "--no-progress"])
    assert code == 2 and "holds this command's input" in capsys.readouterr().err
    assert (earlier / "mine.yaml").is_file()
