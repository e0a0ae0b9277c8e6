"""The ablation of the paper's Figure 3: initialisation x batch size x temperature annealing x
regulariser.

The initialisation axis is ours: the label-free implied-goal start (``"goals"``, what the
pipelines use) already keeps every mode in use, which is what annealing and the regulariser
are for, so the paper's question is asked again from a random start (``"random"``: goals at
random demonstrated positions).

``run_inspection_sweep(out, repeats, execution)`` trains an image SDN for every setting and
repeat, each run a job of :func:`~sdn_drake.tasks.execution.run_jobs` (local processes, or Ray
tasks). Each finished run writes one JSON file under ``out/runs/`` (atomically), so a killed
sweep continues where it stopped and finished runs are never redone; a run file that does not
parse is named and redone, and a resume with other settings (epochs, dataset) is refused. The
executor is not a setting: a sweep started locally may be resumed on Ray, and the other way
round. The summary (``sweep.json``, ``sweep.md``, ``rmse_kde.png``) is rebuilt from whatever
runs exist.
"""

import itertools
import json
from pathlib import Path

import numpy as np
from scipy.stats import mannwhitneyu

from sdn_drake.checks import SEED_LIMIT
from sdn_drake.config import config_from_dict
from sdn_drake.demonstrations import Demonstrations
from sdn_drake.diagrams.inspection import DEFAULT_INSPECTION
from sdn_drake.features import ImageEncoderSpec
from sdn_drake.files import check_output_folder, mark_output_folder, write_json, write_text
from sdn_drake.laws import PidLawFamily
from sdn_drake.models.switching import TemperatureSchedule
from sdn_drake.models.training import TrainingData, predict_modes, train_sdn
from sdn_drake.tasks import reports
from sdn_drake.viz import figures
from sdn_drake.tasks.execution import ExecutionConfig, run_jobs
from sdn_drake.tasks.inspection import (goals_recovered, inspection_sdn_config,
                                        per_frame_rmse_deg, record_tour)

BATCH_SIZES = (4, 8, 16, 32)
INITS = {"goals": "implied_goals", "random": "random"}
"""The initialisation axis: its name in the sweep -> SdnConfig.init."""
RUN_FIELDS = ("setting", "seed", "epochs", "rmse_deg_per_frame", "rmse_deg", "goals_recovered",
              "num_goals", "seconds")


class SweepError(ValueError):
    """A sweep folder that cannot be resumed as asked, with the reason."""


def settings(batch_sizes=BATCH_SIZES, inits=tuple(INITS)):
    """Every (initialisation, batch size, anneal, regulariser) combination, with a file-safe
    name."""
    for init, batch, anneal, regulariser in itertools.product(inits, batch_sizes, (True, False),
                                                              (True, False)):
        name = (f"{init}_b{batch}_{'anneal' if anneal else 'fixed'}_"
                f"{'ce' if regulariser else 'noce'}")
        yield name, {"init": init, "batch_size": batch, "anneal": anneal,
                     "regulariser": regulariser}


def _run_job(data_path: str, out_path: str, setting: dict, seed: int, epochs: int):
    demos = Demonstrations.load(data_path)
    half = len(demos) // 2
    family = config_from_dict(PidLawFamily, demos.metadata.get("family"),
                              f"{data_path}: metadata.family")
    goals = np.array(demos.metadata["goals"])
    config = inspection_sdn_config(
        num_modes=len(goals), epochs=epochs, batch_size=setting["batch_size"],
        temperature=TemperatureSchedule(1.0, 0.1, anneal=setting["anneal"]),
        regulariser_weight=1.0 if setting["regulariser"] else 0.0, init=INITS[setting["init"]])
    encoder = ImageEncoderSpec()
    model, history = train_sdn(demos.select(slice(0, half)), family, encoder, config, seed)
    test = demos.select(slice(half, None))
    predicted = model.mode_table()[predict_modes(model, TrainingData(test, family, encoder))]
    rmse = per_frame_rmse_deg(predicted.numpy(), goals[test.teacher_mode])
    write_json(out_path, {"setting": setting, "seed": seed, "epochs": epochs,
                          "rmse_deg_per_frame": rmse.tolist(), "rmse_deg": float(rmse.mean()),
                          "goals_recovered": goals_recovered(model.mode_table().numpy(), goals),
                          "num_goals": len(goals), "seconds": history["seconds"]})
    return out_path


def _run_result(path: Path) -> dict | None:
    """The run in ``path``, or None where it is unreadable, incomplete, or holds an error
    that is not a finite number (a corrupt run)."""
    try:
        result = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(result, dict) or not all(k in result for k in RUN_FIELDS):
        return None
    try:
        errors = np.asarray([result["rmse_deg"], *result["rmse_deg_per_frame"]], dtype=float)
    except (TypeError, ValueError):
        return None
    return result if np.all(np.isfinite(errors)) else None


def _finished(path: Path, epochs: int) -> bool:
    """Whether ``path`` holds a complete run; a corrupt one is named (and will be redone)."""
    if not path.is_file():
        return False
    result = _run_result(path)
    if result is None:
        print(f"sweep: {path} is corrupt or incomplete; redoing that run")
        return False
    if result["epochs"] != epochs:
        raise SweepError(f"{path} was trained for {result['epochs']} epochs, this sweep asks "
                         f"for {epochs}; resume with --epochs {result['epochs']} or use a new "
                         "--out")
    return True


def run_inspection_sweep(out, repeats: int = 10, execution: ExecutionConfig | None = None,
                         epochs: int = 60, data_path=None, batch_sizes=BATCH_SIZES,
                         progress: bool = True, inits=tuple(INITS), seed: int = 0) -> dict:
    """Runs (or resumes) the sweep and writes its summary. ``execution``: where the runs run
    (default: local processes); ``data_path``: an inspection dataset (default:
    ``out/inspection_demonstrations.npz``, recorded once if missing); ``inits``: the
    initialisations swept (names of :data:`INITS`); run r of every setting trains with seed
    ``seed + r``. ``sweep_settings.json`` names a dataset inside ``out`` relative to it, so a
    sweep folder can be moved or copied and resumed."""
    unknown = [init for init in inits if init not in INITS]
    if unknown or not inits:
        raise SweepError(f"inits must be some of {list(INITS)}, got {list(inits)}")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < SEED_LIMIT:
        raise SweepError(f"seed must be a whole number in [0, 2^31), got {seed!r}")
    if data_path is not None:
        _check_dataset(Path(data_path))               # before the folder is touched
    out = Path(out)
    manifest = out / "sweep_settings.json"
    found = _sweep_settings(manifest) if manifest.is_file() else None   # a sweep to resume
    if found is None:             # (older ones lack the marker): else never a user's folder
        check_output_folder(out, force=None)
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    mark_output_folder(out)
    if data_path is None:
        data_path = out / "inspection_demonstrations.npz"
        if not data_path.is_file():
            spec = DEFAULT_INSPECTION
            record_tour(spec, spec.tours, {})[0].save(data_path)
    dataset = Path(data_path).resolve()
    inside = out.resolve() in dataset.parents
    wanted = {"epochs": epochs, "seed": seed,
              "dataset": str(dataset.relative_to(out.resolve()) if inside else dataset),
              "axes": ["init", "batch_size", "anneal", "regulariser"]}
    if found is not None and _comparable(found, out) != _comparable(wanted, out):
        raise SweepError(f"{out} holds a sweep with other settings ({found}); this one asks "
                         f"for {wanted}. Resume with those settings or use a new --out")
    write_json(manifest, wanted)
    todo = [(str(runs / f"{name}_r{r}.json"), setting, seed + r)
            for name, setting in settings(batch_sizes, inits) for r in range(repeats)
            if not _finished(runs / f"{name}_r{r}.json", epochs)]
    for _ in run_jobs(_run_job, [(str(data_path), path, setting, run_seed, epochs)
                                 for path, setting, run_seed in todo],
                      execution or ExecutionConfig(),
                      f"sweep ({len(todo)} runs left)" if progress else None, unit="run"):
        pass
    return summarise_sweep(out)


def _check_dataset(path: Path):
    """SweepError unless ``path`` is an inspection dataset: camera images, the demonstrator's
    goals in its metadata, and the law family (what every run reads)."""
    demos = Demonstrations.load(path)
    missing = [name for name in ("goals", "family") if name not in demos.metadata]
    if demos.images is None or missing or demos.teacher_mode is None:
        what = missing + (["images"] if demos.images is None else []) + \
            (["teacher_mode"] if demos.teacher_mode is None else [])
        raise SweepError(f"{path}: not an inspection dataset (it lacks {', '.join(what)}); "
                         "record one with `sdn-drake sweep` (no dataset given) or "
                         "`record_tour`")


def _sweep_settings(manifest: Path) -> dict:
    """The settings a sweep folder was started with (SweepError if the file is unreadable)."""
    try:
        found = json.loads(manifest.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise SweepError(f"{manifest}: not a readable sweep settings file ({err}); remove it "
                         "only if the runs in this folder are yours to redo") from err
    if not isinstance(found, dict):
        raise SweepError(f"{manifest}: not a sweep settings file (expected a JSON object)")
    return found


def _comparable(settings_: dict, out: Path) -> dict:
    """Settings with the dataset as an absolute path (relative ones are inside ``out``) and
    the seed of sweeps started before it was recorded (0)."""
    dataset = Path(settings_.get("dataset", ""))
    return {**settings_, "seed": settings_.get("seed", 0),
            "dataset": str(dataset if dataset.is_absolute() else out.resolve() / dataset)}


KDE_GRID = np.linspace(-3.5, 2.5, 400)
KDE_BANDWIDTH = 0.1     # in log10 units


def log_kde(values) -> np.ndarray:
    """Gaussian kernel density on KDE_GRID with a fixed bandwidth (many per-frame errors are
    exactly 0, which would collapse a data-scaled bandwidth)."""
    z = (KDE_GRID[:, None] - np.asarray(values)[None]) / KDE_BANDWIDTH
    return np.exp(-0.5 * z * z).mean(1) / (KDE_BANDWIDTH * np.sqrt(2 * np.pi))


def summarise_sweep(out) -> dict:
    """sweep.json, sweep.md and rmse_kde.png from the finished runs in ``out/runs``."""
    out = Path(out)
    groups: dict[str, list[dict]] = {}
    for path in sorted((out / "runs").glob("*.json")):
        result = _run_result(path)
        if result is None:
            print(f"sweep: {path} is corrupt or incomplete; left out of the summary")
            continue
        groups.setdefault(path.stem.rsplit("_r", 1)[0], []).append(result)
    axis_order = list(INITS)
    order = sorted(groups, key=lambda name: (axis_order.index(groups[name][0]["setting"]["init"]),
                                             groups[name][0]["setting"]["batch_size"],
                                             not groups[name][0]["setting"]["anneal"],
                                             not groups[name][0]["setting"]["regulariser"]))
    groups = {name: groups[name] for name in order}
    rows = []
    for name, results in groups.items():
        rmse = np.array([r["rmse_deg"] for r in results])
        rows.append({"setting": name, **results[0]["setting"], "runs": len(results),
                     "rmse_deg_median": float(np.median(rmse)), "rmse_deg_mean": float(rmse.mean()),
                     "all_goals_recovered": int(sum(r["goals_recovered"] == r["num_goals"]
                                                   for r in results)),
                     "seconds_mean": float(np.mean([r["seconds"] for r in results]))})
    summary = {"settings": rows, "effects": axis_effects(groups)}
    write_json(out / "sweep.json", summary)
    write_text(out / "sweep.md", reports.sweep_report(rows, summary["effects"]))
    if groups:
        figures.sweep_kde_figure(out / "rmse_kde.png", groups, KDE_GRID, log_kde)
    return summary


def axis_effects(groups: dict[str, list[dict]]) -> list[dict]:
    """For each initialisation, whether annealing and the regulariser change the runs' RMSE:
    the median run RMSE (deg) with and without each, pooled over the other axes, the share of
    runs recovering every goal, and a two-sided Mann-Whitney U test of the difference (p)."""
    effects = []
    results = [r for runs in groups.values() for r in runs]
    for init in INITS:
        runs = [r for r in results if r["setting"]["init"] == init]
        for axis in ("anneal", "regulariser"):
            on = [r for r in runs if r["setting"][axis]]
            off = [r for r in runs if not r["setting"][axis]]
            if not on or not off:
                continue
            rmse_on = [r["rmse_deg"] for r in on]
            rmse_off = [r["rmse_deg"] for r in off]
            p = (float(mannwhitneyu(rmse_on, rmse_off).pvalue)
                 if len(on) > 1 and len(off) > 1 else None)
            effects.append({
                "init": init, "axis": axis, "runs_with": len(on), "runs_without": len(off),
                "median_rmse_deg_with": float(np.median(rmse_on)),
                "median_rmse_deg_without": float(np.median(rmse_off)),
                "all_goals_share_with": float(np.mean([r["goals_recovered"] == r["num_goals"]
                                                       for r in on])),
                "all_goals_share_without": float(np.mean([r["goals_recovered"] == r["num_goals"]
                                                          for r in off])),
                "mann_whitney_p": p})
    return effects
