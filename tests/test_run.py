"""The run skeleton every command shares (sdn_drake.tasks.run) and the pipeline registry."""

import json
import pickle
from dataclasses import dataclass, field

import pytest

from sdn_drake.cli import build_parser
from sdn_drake.tasks.registry import PIPELINES
from sdn_drake.tasks.run import Run, TrainingJob, first_half


@dataclass
class _Result:
    value: float
    timings: dict = field(default_factory=dict)


def test_a_run_times_its_stages_and_finishes_with_metrics_and_report(tmp_path):
    out = tmp_path / "run"
    with Run(out, progress=False) as run:
        for _ in range(2):
            with run.stage("training"):
                pass
        with run.stage("media"):
            pass
        result = _Result(1.5, run.timings)
        run.finish(result, lambda: f"# report\n\n{sorted(run.timings)}\n")
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["value"] == 1.5
    assert list(metrics["timings"]) == ["training_s", "media_s", "total_s"]
    assert metrics["timings"]["total_s"] >= metrics["timings"]["training_s"] >= 0
    # the report is rendered once the total is recorded, so that its times include it
    assert (out / "report.md").read_text() == "# report\n\n['media_s', 'total_s', 'training_s']\n"
    assert not (out / "report.html").exists()          # no figure, animation or replay given


def test_a_failed_run_leaves_the_previous_output(tmp_path):
    out = tmp_path / "run"
    with Run(out, progress=False) as run:
        run.finish({"value": 1}, lambda: "first\n")
    with pytest.raises(RuntimeError, match="simulated"):
        with Run(out, progress=False) as run:
            (run.work / "metrics.json").write_text("half written")
            raise RuntimeError("simulated")
    assert (out / "report.md").read_text() == "first\n"
    assert json.loads((out / "metrics.json").read_text()) == {"value": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["run"]     # no partial folder left


def test_the_training_job_travels_to_worker_processes():
    job = TrainingJob(frames=first_half, models=(("cnn", "regressor"),))
    assert pickle.loads(pickle.dumps(job)) == job


def test_every_registered_pipeline_is_a_command_with_a_config_and_a_summary():
    parser = build_parser()
    for name, task in PIPELINES.items():
        config_class, run, summary_line = task.load()
        config_class().check()
        assert callable(run) and callable(summary_line)
        args = parser.parse_args([name, "--quick", "--print-config"])
        assert args.command == name and args.print_config
