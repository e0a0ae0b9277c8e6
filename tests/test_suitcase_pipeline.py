import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from sdn_drake.cli import main
from sdn_drake.config import ConfigError, config_from_yaml
from sdn_drake.demonstrations import Demonstrations
from sdn_drake.diagrams.suitcase import (DEFAULT_SUITCASE, LID_ANGLE, build_suitcase_diagram,
                                         run_closed_loop)
from sdn_drake.models.initialisation import applicable_strategy
from sdn_drake.models.selection import ModeSelectionConfig
from sdn_drake.policy import Policy
from sdn_drake.systems import LawPolicyController, SdnController, controller_for
from sdn_drake.tasks.execution import ExecutionConfig
from sdn_drake.tasks import reports, suitcase
from sdn_drake.tasks import run as run_module
from sdn_drake.viz import figures
from sdn_drake.tasks.suitcase import (CLOSED_LOOP_SEED_OFFSET, CORRECTION_SEED_OFFSET,
                                      CorrectionConfig, SuitcasePipelineConfig, chosen_restart,
                                      kept_demonstrations, match_modes, record_stage,
                                      restart_spread_deg, run_suitcase_pipeline)

TINY_SEARCH = ModeSelectionConfig(max_modes=2, restarts=1, epochs=1, patience=1,
                                  criterion="closed_loop")


@pytest.fixture(scope="module")
def quick_suitcase_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("suitcase") / "run"
    result = run_suitcase_pipeline(
        out, SuitcasePipelineConfig.quick(execution=ExecutionConfig(workers=1)), progress=False)
    return out, result


@pytest.mark.slow
def test_quick_suitcase_pipeline_writes_its_report(quick_suitcase_run):
    out, result = quick_suitcase_run
    for name in ("metrics.json", "report.md", "sdn.npz", "goals_in_image.png",
                 "lid_and_mode.png", "switching_sequence.png", "suitcase_demonstrations.npz",
                 "checkpoints/cnn.npz", "checkpoints/mdn.npz"):
        assert (out / name).is_file(), name
    on_disk = json.loads((out / "metrics.json").read_text())
    assert set(on_disk["closed_loop"]) == {"sdn", "cnn", "mdn", "oracle"}
    for trials in on_disk["closed_loop"].values():
        assert trials["trials"] == 2 and len(trials["final_lid_deg"]) == 2
        assert 0 <= trials["successes"] <= 2 and trials["render_seconds"] > 0
    assert np.array(on_disk["goals_deg"]["sdn"]).shape == (2, 8)
    assert on_disk["data"]["render_fps"] > 0 and on_disk["data"]["sim_seconds"] > 0
    assert "## Closed loop from images" in (out / "report.md").read_text()
    assert result.sdn_seeds[0].chosen and on_disk["config"]["restart_choice"] == "closed_loop"
    assert np.isfinite(result.sdn_seeds[0].tracking_error) and "restart_choice_s" in \
        on_disk["timings"]
    assert "its closed-loop error on the demonstrations" in (out / "report.md").read_text()
    assert "within a random 0.08–0.14 rad of the via point" in (out / "report.md").read_text()
    assert result.sdn_seeds[0].trial_successes == on_disk["closed_loop"]["sdn"]["successes"]
    probe = on_disk["lid_probe"]["via_mode_probability"]
    assert len(probe) == 4 and all(0.0 <= p <= 1.0 for p in probe)
    cover = on_disk["phase_coverage"]
    assert cover["opening_frames"] + cover["under_the_lip_frames"] == on_disk["data"]["frames"]
    assert "## What the switch reads" in (out / "report.md").read_text()
    assert on_disk["num_modes"] == 2 and on_disk["selection"] is None     # quick: K set to 2
    assert on_disk["modes_chosen_by"] == "config"
    assert "set in the config" in (out / "report.md").read_text()
    assert not (out / "mode_count.png").exists()


@pytest.mark.slow
def test_the_report_and_figure_give_each_k_its_standard_error(tmp_path):
    curve = [dict(num_modes=k, train_nll=1.0, heldout_nll=2.0, bic_per_sample=3.0,
                  used_modes=k, seconds=1.0, closed_loop_error=error,
                  closed_loop_standard_error=spread, restart_closed_loop_error=[error])
             for k, error, spread in ((1, 0.34, 0.032), (2, 0.1, 0.022), (3, 0.071, 0.012))]
    metrics = dict(num_modes=3, config=dict(selection=dict(max_modes=4)),
                   selection=dict(chosen=3, criterion="closed_loop", tolerance=1.0,
                                  curve=curve, heldout_episodes=[4, 7, 8, 10],
                                  heldout_samples=400, train_samples=1100, splits=1))
    text = "\n".join(reports._mode_count_lines(metrics))
    assert "| 3 (chosen) | 0.071 ± 0.012 |" in text and "| 2 | 0.100 ± 0.022 |" in text
    assert "within 1 standard error(s) of the best K's (the arm" in text
    assert "less 4 whole held-out episode(s) (400 frames held out, 1100 fitted)" in text
    metrics["selection"].update(heldout_episodes=[0, 4, 7, 8, 10, 12], heldout_samples=600,
                                splits=2)
    text = "\n".join(reports._mode_count_lines(metrics))
    assert ("Scored on 2 disjoint held-out sets of 3 whole episode(s) each (6 episodes and "
            "600 frames held out in all") in text
    assert "pooled over the splits' held-out episodes" in text and "(split by split)" in text
    figures.mode_count_figure(tmp_path / "curve.png", curve, 3, "closed_loop")
    assert (tmp_path / "curve.png").stat().st_size > 0


@pytest.fixture(scope="module")
def searched_sampled_corrected_run(tmp_path_factory):
    """One run that exercises what the quick run does not: K chosen in closed loop, modes
    drawn from the switch, a round of kinesthetic corrections on the recorded commands, two
    restarts. Its jobs run in this process, so that a spy sees every controller the pipeline
    builds from a checkpoint: ``built`` holds (checkpoint name, switch rule, seed)."""
    built = []

    def spy(checkpoint, period=None, switch="argmax", seed=0):
        if not isinstance(checkpoint, Policy):    # (the lid probe renders; it drives nothing)
            built.append((Path(checkpoint).name, switch, seed))
        return controller_for(checkpoint, period, switch, seed)

    config = SuitcasePipelineConfig.quick(
        seed=2, num_seeds=2, modes="auto", selection=TINY_SEARCH, trials=1, duration=0.5,
        switch="sample", corrections=CorrectionConfig(rounds=1, postures=2),
        action_source="command", execution=ExecutionConfig(workers=1))
    out = tmp_path_factory.mktemp("suitcase_search") / "run"
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(suitcase, "controller_for", spy)
        # Every job in this process, so that the spy sees the controllers the jobs build
        # (the K search's jobs run through the task, the others through its Run).
        in_process = lambda function, jobs, *_, **__: (function(*job) for job in jobs)  # noqa: E731
        patch.setattr(suitcase, "run_jobs", in_process)
        patch.setattr(run_module, "run_jobs", in_process)
        result = run_suitcase_pipeline(out, config, progress=False)
    return out, result, config, built


@pytest.mark.slow
def test_auto_modes_choose_k_before_training_and_report_the_curve(
        searched_sampled_corrected_run):
    out, result, config, _ = searched_sampled_corrected_run
    metrics = json.loads((out / "metrics.json").read_text())
    selection = metrics["selection"]
    assert [c["num_modes"] for c in selection["curve"]] == [1, 2]
    assert selection["criterion"] == "closed_loop" and len(selection["heldout_episodes"]) == 1
    assert all(np.isfinite(c["heldout_nll"]) for c in selection["curve"])
    assert all(np.isfinite(c["closed_loop_error"]) and len(c["restart_closed_loop_error"]) == 1
               for c in selection["curve"])
    assert all(c["closed_loop_standard_error"] == 0.0 for c in selection["curve"])  # 1 episode
    k = selection["chosen"]
    assert metrics["num_modes"] == k == result.num_modes
    assert metrics["modes_chosen_by"] == "closed_loop" and "selection_s" in metrics["timings"]
    assert Policy(out / "sdn.npz").num_modes == k                 # the SDN trained at that K
    assert Policy(out / "checkpoints" / "mdn.npz").num_modes == k   # and the MDN
    assert metrics["config"]["modes"] == "auto"
    report = (out / "report.md").read_text()
    assert "chosen by the `closed_loop` criterion" in report and "mode_count.png" in report
    assert "within 1 standard error(s) of the best K's (one held-out episode: no standard " \
        "error, so the least error)" in report
    assert (out / "mode_count.png").is_file()
    assert set(metrics["closed_loop"]) == {"sdn", "cnn", "mdn", "oracle"}
    # a K other than the demonstrator's two phases is said so in the report
    other = dataclasses.replace(result, num_modes=3,
                                selection=dict(result.selection, chosen=3))
    assert "chose K = 3" in reports.suitcase_report(other, config)


@pytest.mark.slow
def test_the_switch_rule_reaches_every_closed_loop(searched_sampled_corrected_run):
    """The switch rule reaches every SDN controller the pipeline builds from a checkpoint:
    choosing K, choosing the restart, the corrections and the trials; the MDN keeps its most
    probable component."""
    out, result, _, built = searched_sampled_corrected_run
    chosen = [r.seed for r in result.sdn_seeds if r.chosen][0]
    other = [r.seed for r in result.sdn_seeds if not r.chosen][0]
    sdn = {(name, seed) for name, rule, seed in built if name not in ("cnn.npz", "mdn.npz")}
    assert {rule for name, rule, _ in built if name not in ("cnn.npz", "mdn.npz")} == {"sample"}
    trials, corrections = 2 + CLOSED_LOOP_SEED_OFFSET, 2 + CORRECTION_SEED_OFFSET + 1
    assert ("model.npz", 2) in sdn                  # the held-out rollouts of the K search
    assert {(f"sdn_seed{s}.npz", 2) for s in (chosen, other)} <= sdn   # the restart choice
    assert ("sdn.npz", trials) in sdn and (f"sdn_seed{other}.npz", trials) in sdn   # trials
    assert any(name.startswith("sdn_seed") and seed == corrections for name, seed in sdn)
    assert {seed for _, seed in sdn} == {2, trials, corrections}, sdn
    assert {rule for name, rule, _ in built if name == "mdn.npz"} == {"argmax"}
    assert "`switch: sample`" in (out / "report.md").read_text()


@pytest.mark.slow
def test_each_closed_loop_episode_draws_on_its_own_stream(quick_suitcase_run):
    out, _ = quick_suitcase_run

    class Recording(SdnController):
        streams: list = []

        def gumbel(self, context):
            self.streams.append(int(context.get_numeric_parameter(self._draw_stream)[0]))
            return super().gumbel(context)

    starts = np.tile(DEFAULT_SUITCASE.nominal_posture, (3, 1))
    run_closed_loop(Recording(out / "sdn.npz", switch="sample"), starts, 0.2, render=True)
    assert sorted(set(Recording.streams)) == [0, 1, 2]


@pytest.mark.slow
def test_corrections_add_the_openings_the_hand_demonstrates_where_the_sdn_fails(
        searched_sampled_corrected_run):
    out, result, _, _ = searched_sampled_corrected_run
    metrics = json.loads((out / "metrics.json").read_text())
    [round_one] = metrics["corrections"]
    assert round_one["postures"] == 2 and round_one["round"] == 1
    # 0.5 s are too short to open the lid, so the hand corrects every posture
    assert round_one["sdn_successes"] == 0 and round_one["corrections"] == 2
    kept = round_one["kept"]
    assert 0 <= kept <= 2 and metrics["data"]["correction_episodes"] == kept
    assert round_one["episodes"] == 3 + kept == metrics["data"]["episodes"]
    saved = Demonstrations.load(out / "suitcase_demonstrations.npz")
    assert saved.num_episodes == 3 + kept                 # what the models were trained on
    assert (round_one["chosen_seed"] is None) == (kept == 0)
    assert result.corrections[0].kept == kept and "corrections_s" in metrics["timings"]
    report = (out / "report.md").read_text()
    assert "## Kinesthetic corrections" in report and "| 1 | 0/2 | 2 |" in report
    for name in ("sdn.npz", "checkpoints/cnn.npz", "checkpoints/mdn.npz"):
        assert (out / name).is_file(), name


@pytest.mark.slow
def test_baselines_drive_the_same_pd_law_from_images(quick_suitcase_run):
    out, _ = quick_suitcase_run
    sdn = controller_for(out / "sdn.npz")
    cnn = controller_for(out / "checkpoints" / "cnn.npz")
    assert isinstance(sdn, SdnController) and type(cnn) is LawPolicyController
    handles = build_suitcase_diagram(cnn)
    simulator = Simulator(handles.diagram)
    simulator.Initialize()                        # the initialisation event computes the action
    context = simulator.get_context()
    cnn_context = cnn.GetMyContextFromRoot(context)
    image = handles.camera.color_image_output_port().Eval(
        handles.camera.GetMyContextFromRoot(context))
    state = cnn.GetInputPort("state").Eval(cnn_context)
    expected = Policy(out / "checkpoints" / "cnn.npz").action(state, np.asarray(image.data))
    np.testing.assert_allclose(cnn.GetOutputPort("action").Eval(cnn_context), expected,
                               atol=1e-9)


def test_mode_matching_and_restart_spread():
    goals = np.array([[0.0, 0.0], [1.0, 1.0]])
    np.testing.assert_array_equal(match_modes(goals[::-1], goals), [1, 0])
    three = np.array([[5.0, 5.0], [1.0, 1.1], [0.1, 0.0]])      # K = 3: two of them matched
    np.testing.assert_array_equal(match_modes(three, goals), [2, 1])
    one = np.array([[0.9, 0.9]])                                   # K = 1: both goals to it
    np.testing.assert_array_equal(match_modes(one, goals), [0, 0])
    shifted = goals + np.radians(1.0)
    assert restart_spread_deg([goals, shifted[::-1]]) == pytest.approx(0.5)
    assert applicable_strategy(DEFAULT_SUITCASE.law_family(), "auto") == "implied_goals"


def test_suitcase_config_rejects_bad_values():
    with pytest.raises(ValueError, match="action_source"):
        SuitcasePipelineConfig(action_source="torque")
    with pytest.raises(ValueError, match="restart_choice"):
        SuitcasePipelineConfig(restart_choice="best")
    with pytest.raises(ValueError, match="switch must be one of"):
        SuitcasePipelineConfig(switch="mean")
    with pytest.raises(ConfigError, match="switch"):
        config_from_yaml(SuitcasePipelineConfig, "switch: soft\n", "test")
    with pytest.raises(ValueError, match="trials must be >= 1"):
        SuitcasePipelineConfig(trials=0)
    with pytest.raises(ValueError, match="under_lip_demonstrations must be >= 0"):
        SuitcasePipelineConfig(under_lip_demonstrations=-1)
    with pytest.raises(ValueError, match=r"switch_distance must be \[low, high\]"):
        SuitcasePipelineConfig(switch_distance=[0.1])
    with pytest.raises(ValueError, match=r"switch_distance must be a list \(a number each\)"):
        SuitcasePipelineConfig(switch_distance=0.1)
    with pytest.raises(ValueError, match="DemonstrationNoise.switch_distance"):
        SuitcasePipelineConfig(switch_distance=[0.3, 0.15])
    with pytest.raises(ConfigError, match="switch_distance"):
        config_from_yaml(SuitcasePipelineConfig, "switch_distance: [0.2, 0.1]\n", "test")
    for bad in (0, -1, "0", "two", "2.5", 2.5, True, None):
        with pytest.raises(ValueError, match="modes must be 'auto' or a whole number"):
            SuitcasePipelineConfig(modes=bad)
    with pytest.raises(ValueError, match=r"ModeSelectionConfig\.max_modes"):
        SuitcasePipelineConfig(selection=ModeSelectionConfig(max_modes=0))
    with pytest.raises(ValueError, match="selection must be a ModeSelectionConfig"):
        SuitcasePipelineConfig(selection={"max_modes": 3})
    with pytest.raises(ValueError, match="keep_demonstrations must be one of"):
        SuitcasePipelineConfig(keep_demonstrations="best")
    with pytest.raises(ValueError, match="CorrectionConfig.rounds must be >= 0"):
        SuitcasePipelineConfig(corrections=CorrectionConfig(rounds=-1))
    with pytest.raises(ValueError, match="CorrectionConfig.postures must be >= 1"):
        CorrectionConfig(postures=0)
    with pytest.raises(ValueError, match="corrections must be a CorrectionConfig"):
        SuitcasePipelineConfig(corrections={"rounds": 2})
    with pytest.raises(ConfigError, match="rounds"):
        config_from_yaml(SuitcasePipelineConfig, "corrections: {rounds: -2}\n", "test")
    assert config_from_yaml(SuitcasePipelineConfig, "corrections: {rounds: 3}\n",
                            "test").corrections == CorrectionConfig(rounds=3)


def test_the_switch_distance_reaches_the_guiding_hand():
    # The hand starts opening once every joint is within the switch distance of the via
    # point: beyond the farthest start posture it opens from the first frame, at the default
    # it first moves under the lip.
    far = SuitcasePipelineConfig.quick(demonstrations=1, switch_distance=[5.0, 6.0])
    assert far.demonstration_noise().switch_distance == (5.0, 6.0)
    assert record_stage(DEFAULT_SUITCASE, far, False).teacher_mode[0] == 1
    default = SuitcasePipelineConfig.quick(demonstrations=1)
    assert record_stage(DEFAULT_SUITCASE, default, False).teacher_mode[0] == 0


def test_the_restart_kept_is_the_best_in_closed_loop_else_by_likelihood():
    histories = {("sdn", 4): {"final_nll": 1.0}, ("sdn", 5): {"final_nll": 0.5},
                 ("cnn", 4): {"final_nll": -9.0}}
    assert chosen_restart(histories, None) == 5
    assert chosen_restart(histories, {4: 0.1, 5: 0.3}) == 4


def _episodes_with_final_lids(final_lids_deg):
    """Three-frame episodes of an 8-joint arm whose lid ends at the given angles."""
    frames = 3
    count = len(final_lids_deg)
    lid = np.repeat(np.radians(final_lids_deg), frames) * np.tile([0.0, 0.5, 1.0], count)
    return Demonstrations(np.zeros((frames * count, 16)), np.zeros((frames * count, 8)),
                          np.tile(np.arange(frames) * 0.05, count),
                          np.repeat(np.arange(count), frames), extras={LID_ANGLE: lid})


def test_kept_demonstrations_drop_the_openings_that_failed():
    demos = _episodes_with_final_lids([70.0, 40.0, 65.0, 59.0])
    assert kept_demonstrations(demos, "all", DEFAULT_SUITCASE) is demos
    kept = kept_demonstrations(demos, "opened", DEFAULT_SUITCASE)
    np.testing.assert_array_equal(kept.episode, np.repeat([0, 1], 3))     # renumbered
    np.testing.assert_allclose(np.degrees(kept.extras[LID_ANGLE][2::3]), [70.0, 65.0])
    with pytest.raises(ValueError, match="only 1 of the demonstrations opened the lid"):
        kept_demonstrations(_episodes_with_final_lids([70.0, 10.0]), "opened", DEFAULT_SUITCASE)


def test_suitcase_modes_are_chosen_in_closed_loop_by_default_and_set_k_for_the_models():
    default = SuitcasePipelineConfig()
    assert default.modes == "auto" and default.selection.max_modes >= 2
    assert default.selection.criterion == "closed_loop" and default.restart_choice == "closed_loop"
    assert SuitcasePipelineConfig.quick().modes == 2              # quick: no search
    assert SuitcasePipelineConfig(modes=3).modes == 3 == SuitcasePipelineConfig(modes=" 3").modes
    assert SuitcasePipelineConfig(modes=" auto ").modes == "auto"
    for text, expected in (("modes: 3\n", 3), ("modes: auto\n", "auto")):
        assert config_from_yaml(SuitcasePipelineConfig, text, "test").modes == expected
    with pytest.raises(ConfigError, match="modes"):
        config_from_yaml(SuitcasePipelineConfig, "modes: zero\n", "test")
    trained = default.at_modes(3)
    assert trained.sdn.num_modes == 3 and trained.baseline.num_components == 3
    assert default.sdn.num_modes == 2                              # the original is unchanged


def test_cli_prints_the_suitcase_config(capsys):
    assert main(["suitcase", "--quick", "--print-config"]) == 0
    text = capsys.readouterr().out
    assert "demonstrations: 3" in text and "action_source: command" in text
    assert config_from_yaml(SuitcasePipelineConfig, text, "printed").modes == 2
