"""The inspection pipeline (paper section 4.2): identify the goals of a reaching tour from images.

``run_inspection_pipeline(out, config)`` is what ``sdn-drake inspection`` runs: record the tour in
Drake with the head camera, train image SDN restarts, a CNN and an MDN on the first half (in
time), measure goal RMSE on the second half, drive the arm from images with ``SdnController``,
and write ``metrics.json``, ``report.md`` and figures into ``out`` (atomically).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment
from tqdm import tqdm

from sdn_drake.diagrams.inspection import DEFAULT_INSPECTION, InspectionSpec
from sdn_drake.models.image_training import ImageTrainingConfig
from sdn_drake.tasks.common import atomic_output_dir, default_workers, worker_pool, write_json

PAPER_TABLE_2 = {"sdn": 0.8, "cnn": 1.47, "mdn": 3.95}
GOAL_RECOVERED_DEG = 2.0


class InspectionDataError(ValueError):
    """An inspection dataset that cannot be used, with the reason."""


@dataclass
class InspectionPipelineConfig:
    seed: int = 0
    num_seeds: int = 10
    tours: int = 10
    training: ImageTrainingConfig = field(default_factory=ImageTrainingConfig)
    closed_loop_tours: float = 1.5
    workers: int = field(default_factory=default_workers)

    def __post_init__(self):
        for name in ("num_seeds", "tours", "workers"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not self.closed_loop_tours > 0:
            raise ValueError("closed_loop_tours must be > 0")

    @classmethod
    def quick(cls, **overrides) -> "InspectionPipelineConfig":
        settings = dict(num_seeds=1, tours=2, closed_loop_tours=1.2,
                        training=ImageTrainingConfig(epochs=12))
        settings.update(overrides)
        return cls(**settings)

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        d["training"] = self.training.to_json()
        return json.loads(json.dumps(d))


# ----------------------------------------------------------------------------- data files
def save_inspection_data(path: Path, recording, metadata: dict):
    import os
    import tempfile

    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp.npz")
    os.close(fd)
    try:
        np.savez_compressed(tmp, format=np.array("sdn-drake-inspection-v1"),
                            images=recording.images, states=recording.states,
                            actions=recording.actions, modes=recording.modes,
                            times=recording.times, metadata=np.array(json.dumps(metadata)))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def load_inspection_data(path) -> dict:
    """Arrays of an inspection dataset; InspectionDataError naming the file and the problem."""
    path = Path(path)
    if not path.is_file():
        raise InspectionDataError(f"{path}: no such inspection dataset")
    try:
        with np.load(path, allow_pickle=False) as f:
            if str(f["format"]) != "sdn-drake-inspection-v1":
                raise InspectionDataError(f"{path}: not an sdn-drake inspection dataset")
            data = {k: f[k] for k in ("images", "states", "actions", "modes", "times")}
            data["metadata"] = json.loads(str(f["metadata"]))
    except InspectionDataError:
        raise
    except Exception as err:
        raise InspectionDataError(f"{path}: corrupt inspection dataset ({err})") from err
    n = len(data["images"])
    if data["images"].ndim != 4 or data["images"].dtype != np.uint8:
        raise InspectionDataError(f"{path}: images must be uint8 (N, H, W, 3)")
    for k in ("states", "actions", "modes", "times"):
        if len(data[k]) != n:
            raise InspectionDataError(f"{path}: {k} has {len(data[k])} rows, images {n}")
    for k in ("states", "actions"):
        if not np.all(np.isfinite(data[k])):
            raise InspectionDataError(f"{path}: {k} hold NaN or inf")
    return data


# ----------------------------------------------------------------------------- metrics
def per_frame_rmse_deg(predicted, true) -> np.ndarray:
    """RMSE over the 8 joint coordinates per frame, in degrees (the torso lift's metres count
    as radians: 1 mm = 0.057 degrees)."""
    return np.degrees(np.sqrt(np.mean((np.asarray(predicted) - np.asarray(true)) ** 2, -1)))


def goals_recovered(learned, true, tolerance_deg: float = GOAL_RECOVERED_DEG) -> int:
    """Learned goals within ``tolerance_deg`` (per-goal RMSE) of distinct true goals."""
    cost = per_frame_rmse_deg(np.asarray(learned)[:, None], np.asarray(true)[None])
    rows, cols = linear_sum_assignment(cost)
    return int(np.sum(cost[rows, cols] <= tolerance_deg))


def goals_reached_in_order(states, goals, tolerance: float) -> tuple[int, list[int]]:
    """The goals a trajectory came within ``tolerance`` of (max over joints), in time order, and
    how many of the tour 0, 1, 2, ... it reached in order."""
    n = goals.shape[1]
    distance = np.max(np.abs(states[:, None, :n] - goals[None]), -1)       # (T, K)
    sequence = []
    for row in distance:
        near = np.flatnonzero(row < tolerance)
        if len(near) and (not sequence or sequence[-1] != int(near[0])):
            sequence.append(int(near[0]))
    expected, count = 0, 0
    for g in sequence:
        if g == expected % len(goals):
            count += 1
            expected += 1
    return count, sequence


# ----------------------------------------------------------------------------- workers
def _train_job(kind, data_path, seed, config_json, out_path):
    """Trains one image model on the first half of the dataset and saves its checkpoint."""
    from sdn_drake.laws import PidLawFamily
    from sdn_drake.models.image_training import image_training_nll, train_image_model
    from sdn_drake.models.io import save_model

    data = load_inspection_data(data_path)
    half = len(data["images"]) // 2
    family = PidLawFamily.from_json(data["metadata"]["family"])
    config = ImageTrainingConfig(**config_json)
    model, history = train_image_model(kind, data["images"][:half], data["states"][:half],
                                       data["actions"][:half], family, config, seed)
    if kind == "sdn":
        history["final_nll"] = image_training_nll(model, data["images"][:half],
                                                  data["states"][:half], data["actions"][:half])
    save_model(model, out_path, family, {"seed": seed, "config": config_json,
                                         "seconds": history["seconds"]})
    return kind, seed, history


# ----------------------------------------------------------------------------- pipeline
def run_inspection_pipeline(out, config: InspectionPipelineConfig = InspectionPipelineConfig(),
                            spec: InspectionSpec = DEFAULT_INSPECTION,
                            progress: bool = True) -> dict:
    from sdn_drake.diagrams.inspection import (build_inspection_diagram, inspection_goals,
                                               run_inspection)
    from sdn_drake.policy import Policy
    from sdn_drake.systems.inspection_teacher import InspectionTeacher
    from sdn_drake.systems.learned import SdnController

    out = Path(out)
    started = time.perf_counter()
    timings = {}
    goals = inspection_goals(spec)
    k = spec.num_goals
    with atomic_output_dir(out) as work:
        # 1. The demonstrated tour, rendered by Drake's VTK camera.
        t0 = time.perf_counter()
        teacher = build_inspection_diagram(InspectionTeacher(spec, goals), spec)
        recording = run_inspection(teacher, 100_000, progress="recording" if progress else None,
                                   stop_after_switches=config.tours * k)
        timings["recording_s"] = time.perf_counter() - t0
        render_fps = len(recording.images) / max(recording.render_seconds, 1e-9)
        data_path = work / "inspection_demonstrations.npz"
        save_inspection_data(data_path, recording, {
            "spec": dataclasses.asdict(spec), "family": spec.law_family().to_json(),
            "goals": goals.tolist(), "seed": config.seed,
            "tours": config.tours})
        frames = len(recording.images)
        half = frames // 2

        # 2. Training on the first half: SDN restarts, CNN and MDN, in parallel processes.
        t0 = time.perf_counter()
        ckpt = work / "checkpoints"
        ckpt.mkdir()
        seeds = [config.seed + i for i in range(config.num_seeds)]
        jobs = [("sdn", s, ckpt / f"sdn_seed{s}.npz") for s in seeds]
        jobs += [("cnn", config.seed, ckpt / "cnn.npz"), ("mdn", config.seed, ckpt / "mdn.npz")]
        histories = {}
        with worker_pool(config.workers) as pool:
            futures = [pool.submit(_train_job, kind, str(data_path), seed,
                                   config.training.to_json(), str(path))
                       for kind, seed, path in jobs]
            for fut in tqdm(futures, desc="training", disable=not progress):
                kind, seed, history = fut.result()
                histories[(kind, seed)] = history
        timings["training_s"] = time.perf_counter() - t0

        # 3. Goal RMSE on the second half (numpy evaluation of the checkpoints).
        test_images = recording.images[half:]
        true_goals = goals[recording.modes[half:]]
        seed_rows = []
        for s in seeds:
            policy = Policy(ckpt / f"sdn_seed{s}.npz")
            rmse = per_frame_rmse_deg(policy.goal(test_images), true_goals)
            seed_rows.append({"seed": s, "rmse_deg": float(rmse.mean()),
                              "goals_recovered": goals_recovered(policy.mode_table, goals),
                              "training_nll": histories[("sdn", s)]["final_nll"],
                              "training_seconds": histories[("sdn", s)]["seconds"]})
        chosen = min(seed_rows, key=lambda r: r["training_nll"])
        chosen["chosen"] = True
        shutil.copy(ckpt / f"sdn_seed{chosen['seed']}.npz", work / "sdn.npz")
        rmse = {"sdn": chosen["rmse_deg"]}
        for kind in ("cnn", "mdn"):
            rmse[kind] = float(per_frame_rmse_deg(Policy(ckpt / f"{kind}.npz").goal(test_images),
                                                  true_goals).mean())

        # 4. Closed loop: the arm driven only by SdnController from the camera image.
        t0 = time.perf_counter()
        frames_per_tour = frames / config.tours
        loop = build_inspection_diagram(SdnController(work / "sdn.npz"), spec)
        closed = run_inspection(loop, int(config.closed_loop_tours * frames_per_tour),
                                progress="closed loop" if progress else None,
                                record_images=False)
        reached, sequence = goals_reached_in_order(closed.states, goals,
                                                   spec.reached_tolerance)
        timings["closed_loop_s"] = time.perf_counter() - t0

        from sdn_drake.analysis.arm import goal_stability

        stability = goal_stability(spec.law_family(), Policy(work / "sdn.npz").mode_table)
        metrics = {
            "checkpoint": "sdn.npz", "rmse_deg": rmse,
            "goal_stability": stability,
            "goals_recovered": chosen["goals_recovered"], "num_goals": k,
            "sdn_seeds": seed_rows,
            "seeds_recovering_all_goals": int(sum(r["goals_recovered"] == k for r in seed_rows)),
            "closed_loop": {"frames": len(closed.states), "goals_reached_in_order": reached,
                            "tour_length": k, "tours_simulated": config.closed_loop_tours,
                            "reached_sequence": sequence,
                            "tolerance": spec.reached_tolerance},
            "data": {"frames": frames, "train_frames": half, "test_frames": frames - half,
                     "render_fps": render_fps, "image_size": spec.image_size},
            "config": config.to_json(), "timings": timings}
        _figures(work, recording, goals, half, spec)
        timings["total_s"] = time.perf_counter() - started
        write_json(work / "metrics.json", metrics)
        (work / "report.md").write_text(_report(metrics, config))
    return metrics


def _figures(work: Path, recording, goals, half, spec):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sdn_drake.diagrams.inspection import ToolKinematics, project_to_image
    from sdn_drake.policy import Policy

    sdn = Policy(work / "sdn.npz")
    mdn = Policy(work / "checkpoints" / "mdn.npz")
    test_images = recording.images[half:]
    # Fig. 5: switch probabilities (SDN) and mixture weights (MDN) along the test sequence.
    fig, axes = plt.subplots(3, 1, figsize=(10, 6), sharex=True, constrained_layout=True)
    for ax, policy, title in ((axes[0], sdn, "SDN switch probabilities"),
                              (axes[1], mdn, "MDN mixture weights")):
        p = policy.switch_probabilities(test_images)
        ax.stackplot(np.arange(len(p)), p.T)
        ax.set_ylabel("weight")
        ax.set_title(title)
    axes[2].step(np.arange(len(test_images)), recording.modes[half:], where="post", color="k")
    axes[2].set_ylabel("teacher goal")
    axes[2].set_xlabel("test frame")
    fig.savefig(work / "switching_sequence.png", dpi=110)
    plt.close(fig)
    # Fig. 4: learned goals (tool point) projected into the camera image.
    fk = ToolKinematics()
    fig, ax = plt.subplots(figsize=(5, 5), constrained_layout=True)
    ax.imshow(test_images[0])
    true_px = project_to_image(fk(goals), spec)
    learned_px = project_to_image(fk(sdn.mode_table), spec)
    ax.scatter(true_px[:, 0], true_px[:, 1], s=120, facecolors="none", edgecolors="w",
               linewidths=2, label="true goals")
    ax.scatter(learned_px[:, 0], learned_px[:, 1], s=25, c="k", label="SDN goals")
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title("identified goals (tool point) in the head camera")
    ax.axis("off")
    fig.savefig(work / "goals_in_image.png", dpi=110)
    plt.close(fig)
    # Fig. 6: rollouts of the PD law towards the predicted goal, projected into the image.
    fig, ax = plt.subplots(figsize=(5, 5), constrained_layout=True)
    ax.imshow(test_images[0])
    n = goals.shape[1]
    step = max(1, len(test_images) // 24)
    for i in range(0, len(test_images), step):
        q, v = recording.states[half + i, :n].copy(), recording.states[half + i, n:].copy()
        law = sdn.family.unpack(sdn.goal(test_images[i]))
        path = []
        for _ in range(30):          # 1.5 s of the computed-torque PD loop (q'' = u)
            u = sdn.family.action(law, q, v)
            v = v + spec.control_period * u
            q = q + spec.control_period * v
            path.append(q.copy())
        px = project_to_image(fk(np.array(path)), spec)
        ax.plot(px[:, 0], px[:, 1], "-", lw=1)
    ax.set_title("rollouts from predicted goals (tool point)")
    ax.axis("off")
    fig.savefig(work / "rollouts_in_image.png", dpi=110)
    plt.close(fig)


def _report(m: dict, config: InspectionPipelineConfig) -> str:
    r = m["rmse_deg"]
    lines = ["# Inspection: identifying reaching goals from images", "",
             f"Made by `sdn-drake inspection` (seed {config.seed}, {config.num_seeds} SDN "
             f"restarts, {m['data']['frames']} frames of {m['data']['image_size']}×"
             f"{m['data']['image_size']} RGB rendered by Drake's VTK engine at "
             f"{m['data']['render_fps']:.0f} frames/s; first half for training, second for "
             "testing, split in time).", "",
             "## Table 2: per-frame goal RMSE on the test half (degrees)", "",
             "| model | this run | paper |", "|---|---|---|"]
    for key in ("sdn", "cnn", "mdn"):
        lines.append(f"| {key.upper()} | {r[key]:.3f} | {PAPER_TABLE_2[key]} |")
    cl = m["closed_loop"]
    lines += ["", f"Goals recovered by the chosen SDN (within {GOAL_RECOVERED_DEG}° of a distinct "
              f"true goal): {m['goals_recovered']} of {m['num_goals']}; restarts recovering all: "
              f"{m['seeds_recovering_all_goals']} of {len(m['sdn_seeds'])}.", "",
              "| seed | RMSE (deg) | goals recovered | training NLL | seconds |",
              "|---|---|---|---|---|"]
    for s in m["sdn_seeds"]:
        lines.append(f"| {s['seed']} | {s['rmse_deg']:.3f} | {s['goals_recovered']} | "
                     f"{s['training_nll']:.2f} | {s['training_seconds']:.0f} |")
    lines += ["", "## Closed loop from images", "",
              f"The arm driven only by `SdnController` (camera image + joint state) for "
              f"{cl['frames']} frames ({cl['tours_simulated']} tours' worth) reached "
              f"{cl['goals_reached_in_order']} goals of the tour in order (tolerance "
              f"{cl['tolerance']} rad on every joint); goals reached in sequence: "
              f"{cl['reached_sequence']}.", "",
              "## Per-goal stability (Drake)", "",
              "Each learned goal's closed loop (arm with gravity, Drake's InverseDynamics, the PD "
              "law) linearised with `Linearize` at (goal, 0): "
              + "; ".join(f"mode {g['mode']}: {g['verdict']} (largest real part "
                          f"{g['max_real_eigenvalue']:.3f} 1/s)" for g in m["goal_stability"])
              + ".", "",
              "## Figures", "",
              "- `switching_sequence.png`: SDN switch probabilities and MDN mixture weights along "
              "the test sequence, with the teacher's goal (the paper's Figure 5).",
              "- `goals_in_image.png`: identified goals projected into the camera (Figure 4).",
              "- `rollouts_in_image.png`: PD rollouts towards predicted goals (Figure 6).", "",
              "## Time", "", ", ".join(f"{k.replace('_s', '')} {v:.0f} s"
                                       for k, v in m["timings"].items()), ""]
    return "\n".join(lines)
