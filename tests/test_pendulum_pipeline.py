import json
import os
import shutil
from dataclasses import asdict
from importlib.metadata import version
from pathlib import Path

import pytest

import sdn_drake
from sdn_drake.tasks import pendulum
from sdn_drake.tasks.execution import ExecutionConfig
from sdn_drake.tasks.pendulum import PendulumPipelineConfig, run_pendulum_pipeline

FIRST_STABILITY = "SDN_DRAKE_TEST_FIRST_STABILITY"


def _first_runs_stability(checkpoint: str, out_dir: str, config):
    """Stands in for the pipeline's stability job in a second run (the job runs in a worker,
    which imports this module by name): the first run's analysis, copied from the folder named
    by the environment variable FIRST_STABILITY. The analysis is a function of the chosen
    checkpoint alone (tests/test_analysis.py and test_saturated_certificate.py check it);
    what a second run has to show is what the seed decides."""
    source = Path(os.environ[FIRST_STABILITY])
    shutil.copytree(source, out_dir, dirs_exist_ok=True)
    return "stability", json.loads((source / "stability.json").read_text())


def test_quick_pipeline_writes_its_report(quick_pendulum_run):
    out, result = quick_pendulum_run
    for name in ("metrics.json", "report.md", "controller_response.png", "training_curves.png",
                 "mode_usage.png", "demonstrations.npz"):
        assert (out / name).is_file(), name
    on_disk = json.loads((out / "metrics.json").read_text())
    assert set(on_disk["controllers"]) == {"teacher", "sdn", "fc", "mdn", "moe"}
    for row in on_disk["sdn_seeds"]:
        assert {"seed", "mean_reward", "mode_agreement", "gain_rel_error"} <= set(row)
    chosen = min(on_disk["sdn_seeds"], key=lambda r: r["training_nll"])
    assert chosen["chosen"] and chosen["seed"] == on_disk["chosen_seed"]
    moe = on_disk["moe_seeds"]
    assert [r["seed"] for r in moe] == [r["seed"] for r in on_disk["sdn_seeds"]]
    moe_chosen = min(moe, key=lambda r: r["training_nll"])
    assert moe_chosen["chosen"] and sum(r["chosen"] for r in moe) == 1
    assert on_disk["sdn_vs_moe"]["moe"]["mode_agreement"] == moe_chosen["mode_agreement"]
    assert sdn_drake.load(out / "checkpoints" / "moe.npz").description.encoder.quadratic
    policy = sdn_drake.load(out / on_disk["checkpoint"])
    assert policy.model == "sdn" and policy.num_modes == 3
    report = (out / "report.md").read_text()
    assert "Table 1" in report and "Quick settings" in report and "drake 1." in report
    assert "mixture of linear experts fitted by EM" in report
    assert on_disk["provenance"]["drake"] == version("drake")


@pytest.mark.slow
def test_same_seed_gives_identical_metrics(quick_pendulum_run, tmp_path, monkeypatch):
    """The same seed gives the same recording, restarts, choice and closed-loop rewards, with
    two workers as with one (the stability analysis of the chosen checkpoint is the first
    run's: it is not among what the seed decides, and it is most of a quick run's time)."""
    out, first = quick_pendulum_run
    monkeypatch.setattr(pendulum, "_stability_job", _first_runs_stability)
    monkeypatch.setenv(FIRST_STABILITY, str(out / "stability"))
    second = run_pendulum_pipeline(
        tmp_path / "again", PendulumPipelineConfig.quick(execution=ExecutionConfig(workers=2)),
        progress=False)
    # Equal to 1e-9 relative. Two processes training the same restart were measured to differ
    # by up to ~1e-12 in the weights (torch CPU kernels; not MKL's reproducibility mode, not
    # Python's hash seed), and short closed loops carry that through; no reported digit shows it.
    first, second = asdict(first), asdict(second)
    for key in ("controllers", "learned_modes", "demonstrations", "sdn_seeds", "moe_seeds",
                "chosen_seed"):
        _assert_same(first[key], second[key], key)


def _assert_same(a, b, where):
    if isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            if k != "training_seconds":
                _assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, float):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-12), where
    else:
        assert a == b, where


def test_failed_run_leaves_previous_output_untouched(quick_pendulum_run, tmp_path, monkeypatch):
    out, _ = quick_pendulum_run
    before = (out / "metrics.json").read_text()
    import sdn_drake.tasks.pendulum as task

    def explode(*args, **kwargs):
        raise RuntimeError("simulated failure")

    # (Fails once the recording is in the new folder: the partial output is removed and the
    # previous one stays, however late the failure; failing later only takes longer.)
    monkeypatch.setattr(task, "train_stage", explode)
    with pytest.raises(RuntimeError, match="simulated"):
        run_pendulum_pipeline(out, PendulumPipelineConfig.quick(
            execution=ExecutionConfig(workers=1), num_seeds=1), progress=False)
    assert (out / "metrics.json").read_text() == before
    assert not [p for p in out.parent.iterdir() if ".partial-" in p.name]


@pytest.mark.parametrize("bad", [dict(num_seeds=0), dict(eval_episodes=0),
                                 dict(action_noise=-1.0)])
def test_config_out_of_range_is_rejected(bad):
    with pytest.raises(ValueError):
        PendulumPipelineConfig(**bad)


def test_only_settings_below_the_defaults_are_reported_as_a_smoke_test():
    """The report's "Quick settings" warning: for --quick and smaller settings, never for the
    defaults that `make demo` runs (it once compared against an older epoch count)."""
    assert not PendulumPipelineConfig().is_smoke_test()
    assert PendulumPipelineConfig.quick().is_smoke_test()
    assert PendulumPipelineConfig(num_samples=5000).is_smoke_test()
