"""The inspection pipeline (paper section 4.2): identify the goals of a reaching tour from images.

``run_inspection_pipeline(out, config)`` is what ``sdn-drake inspection`` runs, as stages that
return typed results: record the tour in Drake with the head camera; train image SDN restarts,
a CNN and an MDN on the first half (in time); measure goal RMSE on the second half; drive the
arm from images with ``SdnController``; analyse each goal's closed loop; write ``metrics.json``,
``report.md``, ``report.html``, figures, Meshcat replays and the camera GIF into ``out``
(atomically).
"""

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from sdn_drake.checks import Checked, at_least, check_seed, positive
from sdn_drake.analysis.arm import goal_certificates, goal_stability
from sdn_drake.config import config_to_dict
from sdn_drake.demonstrations import Demonstrations
from sdn_drake.diagrams.inspection import (DEFAULT_INSPECTION, InspectionSpec, ToolKinematics,
                                           build_inspection_diagram, inspection_goals,
                                           project_to_image, run_inspection)
from sdn_drake.features import ImageEncoderSpec
from sdn_drake.models.io import package_version
from sdn_drake.models.training import BaselineConfig, SdnConfig
from sdn_drake.models.switching import TemperatureSchedule
from sdn_drake.policy import Policy
from sdn_drake.systems.inspection_teacher import InspectionTeacher
from sdn_drake.systems.learned import SdnController
from sdn_drake.tasks import reports
from sdn_drake.viz import figures
from sdn_drake.tasks.common import provenance
from sdn_drake.tasks.execution import ExecutionConfig
from sdn_drake.tasks.run import Run, TrainingJob, first_half
from sdn_drake.viz import write_arm_replay, write_camera_gif


def inspection_sdn_config(**overrides) -> SdnConfig:
    """The image SDN's training settings (the ablation's axes: ``batch_size``,
    ``temperature.anneal``, ``regulariser_weight`` > 0). The cosine learning-rate decay sharpens
    the switching boundaries (restarts at 0.08-0.6 deg without it reached 0.00-0.08 deg)."""
    settings = dict(num_modes=DEFAULT_INSPECTION.num_goals, epochs=60, batch_size=8,
                    learning_rate=1e-3, temperature=TemperatureSchedule(1.0, 0.1),
                    regulariser_weight=1.0)
    settings.update(overrides)
    return SdnConfig(**settings)


def inspection_baseline_config(**overrides) -> BaselineConfig:
    """The CNN and MDN baselines: the SDN's encoder, loss and schedule, predicting goals."""
    settings = dict(epochs=60, batch_size=8, learning_rate=1e-3, learning_rate_decay=True,
                    num_components=DEFAULT_INSPECTION.num_goals, target="law")
    settings.update(overrides)
    return BaselineConfig(**settings)


@dataclass
class InspectionPipelineConfig(Checked):
    """Everything the inspection pipeline does; the same config and seed give the same
    numbers.

    ``num_seeds``: SDN restarts, the one of lowest training NLL kept. Four restarts and the
    two baselines are three rounds of two workers; at seed 0 the 10 restarts of earlier
    versions recovered every goal (RMSE 0.000-0.290 deg) and the likelihood chose restart 2,
    which four restarts keep."""

    seed: int = 0
    num_seeds: int = 4
    tours: int = 10
    encoder: ImageEncoderSpec = field(default_factory=ImageEncoderSpec)
    sdn: SdnConfig = field(default_factory=inspection_sdn_config)
    baseline: BaselineConfig = field(default_factory=inspection_baseline_config)
    closed_loop_tours: float = 1.5
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)

    def validate(self):
        check_seed(self)
        at_least(self, 1, "num_seeds", "tours")
        positive(self, "closed_loop_tours")

    @classmethod
    def quick(cls, **overrides) -> "InspectionPipelineConfig":
        """Small settings for CI and tests: two tours, one restart, 12 epochs."""
        settings = dict(num_seeds=1, tours=2, closed_loop_tours=1.2,
                        sdn=inspection_sdn_config(epochs=12),
                        baseline=inspection_baseline_config(epochs=12))
        settings.update(overrides)
        return cls(**settings)


@dataclass
class GoalRestart:
    """One image SDN restart, scored against the true goals (evaluation only)."""

    seed: int
    rmse_deg: float
    goals_recovered: int
    training_nll: float
    training_seconds: float
    chosen: bool = False


@dataclass
class InspectionResult:
    """What the pipeline measured: ``metrics.json`` is ``asdict`` of this."""

    checkpoint: str
    rmse_deg: dict[str, float]
    goal_stability: list[dict]
    goal_certificates: list[dict]
    goals_recovered: int
    num_goals: int
    sdn_seeds: list[GoalRestart]
    seeds_recovering_all_goals: int
    closed_loop: dict
    data: dict
    config: dict
    timings: dict
    provenance: dict


# ----------------------------------------------------------------------------- metrics
def per_frame_rmse_deg(predicted, true) -> np.ndarray:
    """RMSE over the 8 joint coordinates per frame, in degrees (the torso lift's metres count
    as radians: 1 mm = 0.057 degrees)."""
    return np.degrees(np.sqrt(np.mean((np.asarray(predicted) - np.asarray(true)) ** 2, -1)))


def goals_recovered(learned, true, tolerance_deg: float = reports.GOAL_RECOVERED_DEG) -> int:
    """Learned goals within ``tolerance_deg`` (per-goal RMSE) of distinct true goals."""
    cost = per_frame_rmse_deg(np.asarray(learned)[:, None], np.asarray(true)[None])
    rows, cols = linear_sum_assignment(cost)
    return int(np.sum(cost[rows, cols] <= tolerance_deg))


def goals_reached_in_order(states, goals, tolerance: float) -> tuple[int, list[int]]:
    """The goals a trajectory came within ``tolerance`` of (max over joints), in time order, and
    the longest run of them that follows the tour's order (k, k + 1, ... mod K), wherever the
    run starts (a closed loop started at the last goal begins its tour there)."""
    n = goals.shape[1]
    distance = np.max(np.abs(states[:, None, :n] - goals[None]), -1)       # (T, K)
    sequence = []
    for row in distance:
        near = np.flatnonzero(row < tolerance)
        if len(near) and (not sequence or sequence[-1] != int(near[0])):
            sequence.append(int(near[0]))
    best = run = 0
    for i, g in enumerate(sequence):
        run = run + 1 if i and g == (sequence[i - 1] + 1) % len(goals) else 1
        best = max(best, run)
    return best, sequence


# ----------------------------------------------------------------------------- workers
TRAINING_JOB = TrainingJob(frames=first_half, models=(("cnn", "regressor"),))


# ----------------------------------------------------------------------------- stages
def record_tour(spec: InspectionSpec, tours: int, metadata: dict,
                progress: str | None = None) -> tuple[Demonstrations, float]:
    """The teacher's tour rendered by Drake's VTK camera; returns (demonstrations, render
    frames per second)."""
    goals = inspection_goals(spec)
    teacher = build_inspection_diagram(InspectionTeacher(spec, goals), spec)
    demos = run_inspection(teacher, 100_000, progress=progress,
                           stop_after_switches=tours * spec.num_goals)
    render_fps = len(demos) / max(demos.metadata["render_seconds"], 1e-9)
    demos.metadata.update({"spec": asdict(spec), "family": config_to_dict(spec.law_family()),
                           "goals": goals.tolist(), "tours": tours,
                           "package_version": package_version(), **metadata})
    return demos, render_fps


def score_restarts(checkpoints: Path, histories: dict, test: Demonstrations,
                   goals: np.ndarray) -> list[GoalRestart]:
    """Goal RMSE on the test half of every SDN restart; the chosen one has the lowest marginal
    NLL on the training half (no labels)."""
    true_goals = goals[test.teacher_mode]
    rows = []
    for (kind, seed), history in histories.items():
        if kind != "sdn":
            continue
        policy = Policy(checkpoints / f"sdn_seed{seed}.npz")
        rmse = per_frame_rmse_deg(policy.law_parameters(test.images), true_goals)
        rows.append(GoalRestart(seed, float(rmse.mean()), goals_recovered(policy.mode_table,
                                                                          goals),
                                history["final_nll"], history["seconds"]))
    min(rows, key=lambda r: r.training_nll).chosen = True
    return rows


def baselines_rmse(checkpoints: Path, test: Demonstrations, goals: np.ndarray) -> dict:
    """The CNN's and the MDN's goal RMSE (deg) on the test half, by name."""
    true_goals = goals[test.teacher_mode]
    return {kind: float(per_frame_rmse_deg(Policy(checkpoints / f"{kind}.npz").law_parameters(
        test.images), true_goals).mean()) for kind in ("cnn", "mdn")}


def closed_loop_stage(checkpoint: Path, spec: InspectionSpec, frames: int,
                      goals: np.ndarray, progress: bool) -> tuple[dict, Demonstrations]:
    """The arm driven only by SdnController from the camera image, for ``frames`` periods;
    returns (its summary, the recording, whose teacher_mode is the SDN's mode)."""
    loop = build_inspection_diagram(SdnController(checkpoint), spec)
    closed = run_inspection(loop, frames, progress="closed loop" if progress else None,
                            record_images=False)
    reached, sequence = goals_reached_in_order(closed.states, goals, spec.reached_tolerance)
    return {"frames": len(closed.states), "goals_reached_in_order": reached,
            "tour_length": spec.num_goals, "reached_sequence": sequence,
            "tolerance": spec.reached_tolerance}, closed


def media_stage(work: Path, demos: Demonstrations, test: Demonstrations, closed: Demonstrations,
                tours: int, spec: InspectionSpec):
    """Meshcat replays of the teacher's first tour and of the closed loop, each with its active
    goal drawn, the camera GIF with the SDN's goal and mode, and report.html."""
    sdn = Policy(work / "sdn.npz")
    goals = inspection_goals(spec)
    first_tour = demos.select(slice(0, len(demos) // tours))
    n = spec.law_family().num_joints
    write_arm_replay(work / "replay_teacher.html", first_tour.time, first_tour.states[:, :n],
                     goals, first_tour.teacher_mode, spec, title="the teacher's first tour")
    write_arm_replay(work / "replay_closed_loop.html", closed.time, closed.states[:, :n],
                     sdn.mode_table, closed.teacher_mode, spec,
                     title="the arm driven by the SDN from the camera")
    frames = test.select(slice(0, min(len(test), 160)))
    modes = sdn.mode(frames.images)
    goal_pixels = project_to_image(ToolKinematics()(sdn.mode_table), spec)[modes]
    write_camera_gif(work / "camera.gif", frames.images, frames.time, modes,
                     [f"SDN mode {k}" for k in range(sdn.num_modes)],
                     [spec.components[k].rgba[:3] for k in range(sdn.num_modes)], goal_pixels,
                     "SDN goal", title="head camera (test frames), 64 x 64")


def figures_stage(work: Path, test: Demonstrations, goals: np.ndarray, spec: InspectionSpec):
    sdn = Policy(work / "sdn.npz")
    mdn = Policy(work / "checkpoints" / "mdn.npz")
    figures.switching_sequence_figure(work / "switching_sequence.png", sdn, mdn, test,
                                      spec.control_period,
                                      ([c.name for c in spec.components],
                                       [c.rgba[:3] for c in spec.components]))
    figures.goals_in_image_figure(work / "goals_in_image.png", test.images[0], goals,
                                  sdn.mode_table, spec)
    figures.rollouts_in_image_figure(work / "rollouts_in_image.png", sdn, test.images,
                                     test.states, spec)


FIGURES = [("switching_sequence.png", "Figure 5: the switch along the test frames"),
           ("goals_in_image.png", "Figure 4: identified goals in the image"),
           ("rollouts_in_image.png", "Figure 6: rollouts from predicted goals")]
ANIMATIONS = [("camera.gif", "Test frames: ring = the SDN's goal, frame colour = its mode")]
REPLAYS = [("replay_teacher.html", "The teacher's first tour"),
           ("replay_closed_loop.html", "The arm driven by the SDN from the camera")]


# ----------------------------------------------------------------------------- pipeline
def run_inspection_pipeline(out, config: InspectionPipelineConfig | None = None,
                            spec: InspectionSpec = DEFAULT_INSPECTION, progress: bool = True,
                            force: bool = False, inputs=()) -> InspectionResult:
    """Runs every stage and writes ``out`` atomically (never into a folder that holds one of
    ``inputs``, the files the command read); returns the result."""
    config = InspectionPipelineConfig() if config is None else config
    goals = inspection_goals(spec)
    with Run(out, config.execution, progress, force, inputs) as run:
        work = run.work
        with run.stage("recording"):
            demos, render_fps = record_tour(spec, config.tours, {"seed": config.seed},
                                            run.label("recording"))
        data_path = work / "inspection_demonstrations.npz"
        demos.save(data_path)
        half = len(demos) // 2
        test = demos.select(slice(half, None))
        histories = run.train(TRAINING_JOB, config, data_path, baselines=("cnn", "mdn"))
        rows = score_restarts(work / "checkpoints", histories, test, goals)
        chosen = next(r for r in rows if r.chosen)
        sdn = Policy(run.keep(f"sdn_seed{chosen.seed}.npz"))
        rmse = {"sdn": chosen.rmse_deg, **baselines_rmse(work / "checkpoints", test, goals)}
        with run.stage("closed_loop"):
            frames = int(config.closed_loop_tours * (len(demos) / config.tours))
            closed_loop, closed = closed_loop_stage(work / "sdn.npz", spec, frames, goals,
                                                    progress)
            closed_loop["tours_simulated"] = config.closed_loop_tours
        figures_stage(work, test, goals, spec)
        with run.stage("media"):
            media_stage(work, demos, test, closed, config.tours, spec)
        result = InspectionResult(
            checkpoint="sdn.npz", rmse_deg=rmse,
            goal_stability=goal_stability(spec.law_family(), sdn.mode_table),
            goal_certificates=goal_certificates(spec.law_family(), sdn.mode_table),
            goals_recovered=chosen.goals_recovered, num_goals=spec.num_goals, sdn_seeds=rows,
            seeds_recovering_all_goals=int(sum(r.goals_recovered == spec.num_goals
                                               for r in rows)),
            closed_loop=closed_loop,
            data={"frames": len(demos), "train_frames": half, "test_frames": len(demos) - half,
                  "render_fps": render_fps, "image_size": spec.image_size},
            config=config_to_dict(config), timings=run.timings, provenance=provenance())
        run.finish(result, lambda: reports.inspection_report(result, config), FIGURES, ANIMATIONS,
                   REPLAYS)
    return result


def summary_line(result: InspectionResult) -> str:
    """What ``sdn-drake inspection`` prints when it is done."""
    return "goal RMSE (deg): " + ", ".join(f"{k} {v:.3f}" for k, v in result.rmse_deg.items())
