import json

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from sdn_drake.cli import main
from sdn_drake.diagrams.suitcase import DEFAULT_SUITCASE, build_suitcase_diagram
from sdn_drake.models.initialisation import applicable_strategy
from sdn_drake.policy import Policy
from sdn_drake.systems import LawPolicyController, SdnController, controller_for
from sdn_drake.tasks.execution import ExecutionConfig
from sdn_drake.tasks.suitcase import (SuitcasePipelineConfig, match_modes, restart_spread_deg,
                                      run_suitcase_pipeline)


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
    assert result.sdn_seeds[0].chosen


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
    shifted = goals + np.radians(1.0)
    assert restart_spread_deg([goals, shifted[::-1]]) == pytest.approx(0.5)
    assert applicable_strategy(DEFAULT_SUITCASE.law_family(), "auto") == "implied_goals"


def test_suitcase_config_rejects_bad_values():
    with pytest.raises(ValueError, match="action_source"):
        SuitcasePipelineConfig(action_source="torque")
    with pytest.raises(ValueError, match="trials must be >= 1"):
        SuitcasePipelineConfig(trials=0)


def test_cli_prints_the_suitcase_config(capsys):
    assert main(["suitcase", "--quick", "--print-config"]) == 0
    text = capsys.readouterr().out
    assert "demonstrations: 3" in text and "action_source: motion" in text
