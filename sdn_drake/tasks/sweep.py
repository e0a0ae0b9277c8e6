"""The ablation of the paper's Figure 3: batch size x temperature annealing x regulariser.

``run_inspection_sweep(out, repeats, workers)`` trains an image SDN for every setting and repeat
in parallel processes. Each finished run writes one JSON file under ``out/runs/`` (atomically),
so a killed sweep continues where it stopped and finished runs are never redone. The summary
(``sweep.json``, ``sweep.md``, ``rmse_kde.png``) is rebuilt from whatever runs exist.
"""

from __future__ import annotations

import itertools
import json
import os
import tempfile
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sdn_drake.tasks.common import default_workers, worker_pool

BATCH_SIZES = (4, 8, 16, 32)


def settings(batch_sizes=BATCH_SIZES):
    """Every (batch size, anneal, regulariser) combination, with a file-safe name."""
    for batch, anneal, regulariser in itertools.product(batch_sizes, (True, False),
                                                        (True, False)):
        name = f"b{batch}_{'anneal' if anneal else 'fixed'}_{'ce' if regulariser else 'noce'}"
        yield name, {"batch_size": batch, "anneal": anneal, "regulariser": regulariser}


def _run_job(data_path: str, out_path: str, setting: dict, seed: int, epochs: int):
    from sdn_drake.laws import PidLawFamily
    from sdn_drake.models.image_training import (ImageTrainingConfig, predict_goals,
                                                 train_image_model)
    from sdn_drake.models.switching import TemperatureSchedule
    from sdn_drake.tasks.inspection import goals_recovered, load_inspection_data, per_frame_rmse_deg

    data = load_inspection_data(data_path)
    half = len(data["images"]) // 2
    family = PidLawFamily.from_json(data["metadata"]["family"])
    goals = np.array(data["metadata"]["goals"])
    config = ImageTrainingConfig(
        num_modes=len(goals), epochs=epochs, batch_size=setting["batch_size"],
        temperature=TemperatureSchedule(1.0, 0.1, anneal=setting["anneal"]),
        regulariser_weight=1.0 if setting["regulariser"] else 0.0)
    model, history = train_image_model("sdn", data["images"][:half], data["states"][:half],
                                       data["actions"][:half], family, config, seed)
    rmse = per_frame_rmse_deg(predict_goals(model, data["images"][half:]),
                              goals[data["modes"][half:]])
    result = {"setting": setting, "seed": seed, "epochs": epochs,
              "rmse_deg_per_frame": rmse.tolist(), "rmse_deg": float(rmse.mean()),
              "goals_recovered": goals_recovered(model.mode_table().numpy(), goals),
              "num_goals": len(goals),
              "seconds": history["seconds"]}
    fd, tmp = tempfile.mkstemp(dir=Path(out_path).parent, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(result, f)
    os.replace(tmp, out_path)
    return out_path


def run_inspection_sweep(out, repeats: int = 10, workers: int | None = None, epochs: int = 60,
                         data_path=None, batch_sizes=BATCH_SIZES, progress: bool = True) -> dict:
    """Runs (or resumes) the sweep and writes its summary. ``data_path``: an inspection dataset
    (default: ``out/inspection_demonstrations.npz``, recorded once if missing)."""
    out = Path(out)
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    if data_path is None:
        data_path = out / "inspection_demonstrations.npz"
        if not data_path.is_file():
            _record(data_path)
    todo = []
    for name, setting in settings(batch_sizes):
        for r in range(repeats):
            path = runs / f"{name}_r{r}.json"
            if not path.is_file():
                todo.append((str(path), setting, r))
    if todo:
        with worker_pool(workers or default_workers()) as pool:
            futures = [pool.submit(_run_job, str(data_path), path, setting, seed, epochs)
                       for path, setting, seed in todo]
            for fut in tqdm(futures, desc=f"sweep ({len(todo)} runs left)",
                            disable=not progress):
                fut.result()
    return summarise_sweep(out)


def _record(path: Path):
    from sdn_drake.diagrams.inspection import (DEFAULT_INSPECTION, build_inspection_diagram,
                                               inspection_goals, run_inspection)
    from sdn_drake.systems.inspection_teacher import InspectionTeacher
    from sdn_drake.tasks.inspection import save_inspection_data

    spec = DEFAULT_INSPECTION
    goals = inspection_goals(spec)
    rec = run_inspection(build_inspection_diagram(InspectionTeacher(spec, goals), spec), 100_000,
                         stop_after_switches=spec.tours * spec.num_goals)
    save_inspection_data(path, rec, {"family": spec.law_family().to_json(),
                                     "goals": goals.tolist(), "tours": spec.tours})


KDE_GRID = np.linspace(-3.5, 2.5, 400)
KDE_BANDWIDTH = 0.1     # in log10 units


def log_kde(values) -> np.ndarray:
    """Gaussian kernel density on KDE_GRID with a fixed bandwidth (many per-frame errors are
    exactly 0, which would collapse a data-scaled bandwidth)."""
    z = (KDE_GRID[:, None] - np.asarray(values)[None]) / KDE_BANDWIDTH
    return np.exp(-0.5 * z * z).mean(1) / (KDE_BANDWIDTH * np.sqrt(2 * np.pi))


def summarise_sweep(out) -> dict:
    """sweep.json, sweep.md and rmse_kde.png from the finished runs in ``out/runs``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    groups: dict[str, list[dict]] = {}
    for path in sorted((out / "runs").glob("*.json")):
        result = json.loads(path.read_text())
        name = path.stem.rsplit("_r", 1)[0]
        groups.setdefault(name, []).append(result)
    rows = []
    order = sorted(groups, key=lambda name: (groups[name][0]["setting"]["batch_size"],
                                             not groups[name][0]["setting"]["anneal"],
                                             not groups[name][0]["setting"]["regulariser"]))
    groups = {name: groups[name] for name in order}
    for name, results in groups.items():
        rmse = np.array([r["rmse_deg"] for r in results])
        rows.append({"setting": name, **results[0]["setting"], "runs": len(results),
                     "rmse_deg_median": float(np.median(rmse)), "rmse_deg_mean": float(rmse.mean()),
                     "all_goals_recovered": int(sum(r["goals_recovered"] == r["num_goals"]
                                                   for r in results)),
                     "seconds_mean": float(np.mean([r["seconds"] for r in results]))})
    summary = {"settings": rows}
    (out / "sweep.json").write_text(json.dumps(summary, indent=2) + "\n")
    lines = ["# Ablation: batch size × temperature annealing × cross-entropy regulariser", "",
             "| setting | runs | median RMSE (deg) | mean RMSE (deg) | runs recovering all goals "
             "| s per run |", "|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['setting']} | {r['runs']} | {r['rmse_deg_median']:.3f} | "
                     f"{r['rmse_deg_mean']:.3f} | {r['all_goals_recovered']} | "
                     f"{r['seconds_mean']:.0f} |")
    (out / "sweep.md").write_text("\n".join(lines) + "\n")
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.5), sharey=True, constrained_layout=True)
    batches = sorted({r["batch_size"] for r in rows})
    for ax, batch in zip(axes, batches):
        for name, results in groups.items():
            if results[0]["setting"]["batch_size"] != batch:
                continue
            values = np.log10(np.concatenate([r["rmse_deg_per_frame"] for r in results]) + 1e-3)
            ax.plot(KDE_GRID, log_kde(values), label=name.split("_", 1)[1])
        ax.set_title(f"batch size {batch}")
        ax.set_xlabel("log10(per-frame RMSE in deg + 0.001)")
        ax.set_yscale("log")
        ax.set_ylim(1e-4, 10)
    axes[0].set_ylabel("density (log scale)")
    axes[0].legend(fontsize=7)
    fig.savefig(out / "rmse_kde.png", dpi=110)
    plt.close(fig)
    return summary
