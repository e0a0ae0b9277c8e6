import json
import math
import shutil

import pytest

from sdn_drake.demonstrations import Demonstrations
from sdn_drake.tasks import sweep
from sdn_drake.tasks.execution import ExecutionConfig
from sdn_drake.tasks.inspection import InspectionPipelineConfig, run_inspection_pipeline
from sdn_drake.tasks.sweep import SweepError, run_inspection_sweep


@pytest.fixture(scope="module")
def quick_inspection_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("inspection") / "run"
    metrics = run_inspection_pipeline(
        out, InspectionPipelineConfig.quick(execution=ExecutionConfig(workers=1)), progress=False)
    return out, metrics


@pytest.mark.slow
def test_quick_inspection_pipeline_writes_its_report(quick_inspection_run):
    out, _ = quick_inspection_run
    for name in ("metrics.json", "report.md", "sdn.npz", "switching_sequence.png",
                 "goals_in_image.png", "rollouts_in_image.png", "inspection_demonstrations.npz"):
        assert (out / name).is_file(), name
    on_disk = json.loads((out / "metrics.json").read_text())
    assert set(on_disk["rmse_deg"]) == {"sdn", "cnn", "mdn"}
    assert 0 <= on_disk["goals_recovered"] <= 5
    assert {"goals_reached_in_order", "frames"} <= set(on_disk["closed_loop"])
    assert all(g["verdict"] == "asymptotically stable" for g in on_disk["goal_stability"])
    assert on_disk["data"]["render_fps"] > 0


@pytest.mark.slow
def test_sweep_resumes_without_redoing_finished_runs(quick_inspection_run, tmp_path):
    out, _ = quick_inspection_run
    data = out / "inspection_demonstrations.npz"
    summary = run_inspection_sweep(tmp_path, repeats=1, execution=ExecutionConfig(workers=1),
                                   epochs=1, data_path=data, batch_sizes=(16,), progress=False)
    assert len(summary["settings"]) == 8          # 2 inits x anneal x regulariser
    assert {row["init"] for row in summary["settings"]} == {"goals", "random"}
    assert {(e["init"], e["axis"]) for e in summary["effects"]} == {
        (init, axis) for init in ("goals", "random") for axis in ("anneal", "regulariser")}
    assert "Do annealing and the regulariser matter?" in (tmp_path / "sweep.md").read_text()
    runs = sorted((tmp_path / "runs").glob("*.json"))
    assert len(runs) == 8
    stamps = {p.name: p.stat().st_mtime_ns for p in runs}
    runs[0].unlink()                      # as if the sweep had been killed before this run
    run_inspection_sweep(tmp_path, repeats=1, execution=ExecutionConfig(workers=1), epochs=1,
                         data_path=data, batch_sizes=(16,), progress=False)
    for p in sorted((tmp_path / "runs").glob("*.json")):
        if p.name != runs[0].name:
            assert p.stat().st_mtime_ns == stamps[p.name]
    assert runs[0].is_file()
    assert (tmp_path / "rmse_kde.png").is_file() and (tmp_path / "sweep.md").is_file()


@pytest.mark.slow
def test_sweep_resume_redoes_corrupt_runs_and_refuses_other_settings(quick_inspection_run,
                                                                   tmp_path, capsys):
    out, _ = quick_inspection_run
    data = out / "inspection_demonstrations.npz"
    options = dict(repeats=1, execution=ExecutionConfig(workers=1), data_path=data,
                   batch_sizes=(32,), progress=False, inits=("random",))
    run_inspection_sweep(tmp_path, epochs=1, **options)
    runs = sorted((tmp_path / "runs").glob("*.json"))
    runs[1].write_text('{"setting": ')                       # a run file cut short
    finished = json.loads(runs[0].read_text())
    runs[0].write_text(json.dumps(finished | {"rmse_deg": float("nan")}))   # NaN (JSON5)
    run_inspection_sweep(tmp_path, epochs=1, **options)
    printed = capsys.readouterr().out
    assert str(runs[1]) in printed and str(runs[0]) in printed
    assert json.loads(runs[1].read_text())["epochs"] == 1
    assert math.isfinite(json.loads(runs[0].read_text())["rmse_deg"])
    bare = Demonstrations.load(data)                          # a dataset without its goals
    bare.metadata.pop("goals")
    bare.save(tmp_path / "bare.npz")
    with pytest.raises(SweepError, match="bare.npz: not an inspection dataset .*lacks goals"):
        run_inspection_sweep(tmp_path / "other", epochs=1,
                             **(options | {"data_path": tmp_path / "bare.npz"}))
    assert not (tmp_path / "other").exists()
    with pytest.raises(SweepError, match="other settings"):
        run_inspection_sweep(tmp_path, epochs=2, **options)
    with pytest.raises(SweepError, match="inits must be some of"):
        run_inspection_sweep(tmp_path, epochs=1, **(options | {"inits": ("kmeans",)}))


@pytest.mark.slow
def test_a_sweep_folder_moves_and_resumes_and_its_seed_is_a_setting(quick_inspection_run,
                                                                    tmp_path, monkeypatch):
    out, _ = quick_inspection_run
    quick_data = Demonstrations.load(out / "inspection_demonstrations.npz")
    # the sweep records its default dataset into its folder; the quick run's tours stand in
    monkeypatch.setattr(sweep, "record_tour", lambda spec, tours, info: (quick_data,))
    first = tmp_path / "first"
    options = dict(repeats=1, execution=ExecutionConfig(workers=1), batch_sizes=(32,),
                   progress=False, inits=("random",), epochs=1)
    run_inspection_sweep(first, seed=3, **options)
    assert json.loads((first / "sweep_settings.json").read_text())["dataset"] == \
        "inspection_demonstrations.npz"
    assert {json.loads(p.read_text())["seed"] for p in (first / "runs").glob("*.json")} == {3}
    moved = tmp_path / "moved"
    shutil.copytree(first, moved)
    stamps = {p.name: p.stat().st_mtime_ns for p in (moved / "runs").glob("*.json")}
    run_inspection_sweep(moved, seed=3, **options)
    assert {p.name: p.stat().st_mtime_ns for p in (moved / "runs").glob("*.json")} == stamps
    with pytest.raises(SweepError, match="other settings"):
        run_inspection_sweep(moved, seed=4, **options)
    (moved / "sweep_settings.json").write_text("{not json")
    with pytest.raises(SweepError, match="not a readable sweep settings file"):
        run_inspection_sweep(moved, seed=3, **options)
