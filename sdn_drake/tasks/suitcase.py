"""The suitcase pipeline (paper section 4.2, last paragraph): two PD laws that open a suitcase,
identified from kinesthetic demonstrations and camera images, then run from images alone.

``run_suitcase_pipeline(out, config)`` is what ``sdn-drake suitcase`` runs, as stages that
return typed results: record kinesthetic openings in Drake (hydroelastic contact, head camera);
choose the number of modes K on the training frames (``modes="auto"``, the default) by how
well each K drives the arm in closed loop on held-out demonstrations
(:mod:`sdn_drake.models.selection`, ``criterion="closed_loop"``), or take it from ``modes``;
train image SDN restarts at that K (the PD family with known gains and learned goals), a CNN
and an MDN (K components) on the same frames in worker processes; choose the restart that
imitates the demonstrations best in closed loop (no labels); where ``corrections`` asks,
let the guiding hand correct that restart where it fails from new postures and retrain
(:class:`CorrectionConfig`); score the goals against the
hand-picked ones and across restarts (evaluation only); drive the arm from the rendered image
alone with every model, from start postures not in the demonstrations; write
``metrics.json``, ``report.md`` and figures into ``out`` (atomically).
"""

import dataclasses
import functools
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from sdn_drake.checks import Checked, at_least, check_seed, one_of, positive, require
from sdn_drake.config import config_to_dict
from sdn_drake.demonstrations import Demonstrations
from sdn_drake.diagrams.suitcase import (ACTION_SOURCES, DEFAULT_SUITCASE, LID_ANGLE,
                                         SuitcaseRunner, SuitcaseSpec, build_suitcase_diagram,
                                         lid_angles_per_episode, record_demonstrations,
                                         run_closed_loop, sample_start_postures,
                                         sample_under_lip_postures,
                                         suitcase_goals)
from sdn_drake.evaluation import mode_agreement
from sdn_drake.features import ImageEncoderSpec
from sdn_drake.laws import PidLawFamily
from sdn_drake.models.io import package_version, save_model
from sdn_drake.models.selection import (MODES_FIELD, ModeSelection, ModeSelectionConfig,
                                        FitProblem, checked_mode_count, select_num_modes)
from sdn_drake.models.switching import TemperatureSchedule
from sdn_drake.models.training import BaselineConfig, SdnConfig
from sdn_drake.policy import Policy
from sdn_drake.systems.kinesthetic import DemonstrationNoise
from sdn_drake.systems.learned import SWITCH_RULES, controller_for
from sdn_drake.systems.suitcase_oracle import OracleSwitchController
from sdn_drake.tasks import reports
from sdn_drake.viz import figures
from sdn_drake.tasks.common import provenance
from sdn_drake.tasks.execution import ExecutionConfig, run_jobs
from sdn_drake.tasks.run import Run, TrainingJob

NUM_MODES = 2
"""The paper's two controllers (under the lip, above the case): the number of hand-picked goals
(and of the demonstrator's phases). The models' K is ``SuitcasePipelineConfig.modes``: chosen
from the data by default."""
MODELS = ("sdn", "cnn", "mdn")
TRAINING_FRAMES = ("holding", "all")
KEEP_DEMONSTRATIONS = ("all", "opened")
RESTART_CHOICES = ("closed_loop", "likelihood")
LID_PROBE_DEG = (0.0, 3.0, 6.0, 12.0)
"""Lid angles (deg) at which :func:`lid_probe` renders the arm."""
CLOSED_LOOP_SEED_OFFSET = 1000
"""Closed-loop start postures are drawn with seed ``config.seed + 1000``, the demonstrations'
with ``config.seed``: different postures."""
CORRECTION_SEED_OFFSET = 2000
"""Round r of the corrections draws its start postures and the hand's plans with seed
``config.seed + 2000 + r``: postures neither in the demonstrations nor in the trials."""
UNDER_LIP_SEED_OFFSET = 3000
"""The postures of the demonstrations that start under the lip are drawn with seed
``config.seed + 3000``."""


def suitcase_sdn_config(**overrides) -> SdnConfig:
    """The image SDN's training settings (the inspection task's, batches of 32 over 12 epochs:
    every frame of the demonstrations is trained on). ``num_modes`` here is a placeholder: the
    pipeline trains with its ``modes`` (:meth:`SuitcasePipelineConfig.at_modes`)."""
    settings = dict(num_modes=NUM_MODES, epochs=12, batch_size=32, learning_rate=1e-3,
                    temperature=TemperatureSchedule(1.0, 0.1), regulariser_weight=1.0)
    settings.update(overrides)
    return SdnConfig(**settings)


def suitcase_selection_config(**overrides) -> ModeSelectionConfig:
    """The search over K (``modes="auto"``): K = 1..4 at the SDN's epochs, scored on three
    disjoint held-out sets of a quarter of the episodes each (two restarts per set), each K
    scored in closed loop by each set's best restart (:func:`heldout_tracking_errors`: the
    arm driven from the held-out episodes' first postures, from images), pooled over the sets'
    episodes; the smallest K within one standard error (over those episodes) of the best K's
    error, stopping one K past the best (K = 1, 2, 3 when 2 wins). A single held-out set of
    four episodes made the choice depend on which four (see the README). The held-out NLL is
    reported beside it; it keeps falling as K grows, wherever the search went on."""
    settings = dict(max_modes=4, restarts=2, splits=3, patience=1, criterion="closed_loop")
    settings.update(overrides)
    return ModeSelectionConfig(**settings)


def suitcase_baseline_config(**overrides) -> BaselineConfig:
    """The CNN and MDN baselines: the SDN's encoder, loss and schedule, predicting goals."""
    settings = dict(epochs=12, batch_size=32, learning_rate=1e-3, learning_rate_decay=True,
                    num_components=NUM_MODES, target="law")
    settings.update(overrides)
    return BaselineConfig(**settings)


@dataclass
class CorrectionConfig(Checked):
    """Kinesthetic corrections of the learned controller, DAgger-style (Ross et al., 2011):
    ``rounds`` at most (0: none), each from ``postures`` new start postures.

    A round drives the arm with the chosen SDN restart from the round's postures; where the lid
    does not open past the spec's ``opened_angle``, the guiding hand (the pipeline's own
    demonstrator, its plan drawn afresh) demonstrates the opening from where the arm came to
    rest. The corrections that open the lid join the demonstrations, every SDN restart is
    retrained and rescored on them and the restart chosen again; the rounds stop early when
    the SDN opens the lid from every posture of a round. What they fix and what they cost:
    ``docs/suitcase.md``."""

    rounds: int = 0
    postures: int = 15

    def validate(self):
        at_least(self, 0, "rounds")
        at_least(self, 1, "postures")


@dataclass
class SuitcasePipelineConfig(Checked):
    """Everything the suitcase pipeline does; the same config and seed give the same numbers.
    What each setting changes, measured: ``docs/suitcase.md``.

    ``demonstrations``: kinesthetic openings from start postures in front of the case;
    ``under_lip_demonstrations``: further openings that start at rest with the tool under the
    lip (:func:`~sdn_drake.diagrams.suitcase.sample_under_lip_postures`; default 0);
    ``keep_demonstrations``: which of them every later stage learns from, ``"all"`` (default)
    or ``"opened"`` (those whose lid ended above the spec's ``opened_angle``,
    :func:`kept_demonstrations`); ``action_source``: a demonstration's action
    (:func:`~sdn_drake.diagrams.suitcase.record_demonstrations`), ``"command"`` (default) the
    guiding hand's applied acceleration or ``"motion"`` the arm's measured one;
    ``switch_distance``: (low, high) rad, the range of the guiding hand's random distance from
    the via point at which it starts lifting
    (:class:`~sdn_drake.systems.kinesthetic.DemonstrationNoise`);
    ``training_frames``: ``"all"`` (default) or ``"holding"``: only the frames where every
    joint is slower than ``holding_speed`` rad/s and some joint more than ``moved_distance``
    rad from the episode's start (:func:`holding_frames`);
    ``modes``: ``"auto"`` (default: K chosen on the training frames by ``selection``, in
    closed loop on held-out episodes, :func:`~sdn_drake.models.selection.select_num_modes`)
    or a whole number; the SDN restarts are trained with that K (replacing ``sdn.num_modes``)
    and the MDN with K components (``baseline.num_components``); the CNN regresses one goal
    per frame, whatever K;
    ``restart_choice``: how the SDN restart is chosen without labels, ``"closed_loop"``
    (default: the restart that imitates the demonstrations best in closed loop,
    :func:`tracking_error`, from every demonstration's own first posture) or
    ``"likelihood"`` (the lowest training NLL);
    ``switch``: how the SDN's switch picks the mode wherever an SDN drives the arm (choosing K
    and the restart, the corrections, the trials): ``"sample"`` (default) a mode drawn from the
    switch's probabilities every control period
    (:class:`~sdn_drake.systems.learned.LawPolicyController`, seeded by the stage's seed, each
    episode on its own stream) or ``"argmax"`` the most probable mode; the MDN baseline applies
    its most probable component either way;
    ``corrections``: rounds of kinesthetic corrections after the first training
    (:class:`CorrectionConfig`; the CNN and MDN are trained once, on the demonstrations with
    every kept correction); ``trials``: closed-loop runs per model from new start postures,
    ``duration`` s each.
    """

    seed: int = 0
    num_seeds: int = 5
    demonstrations: int = 15
    under_lip_demonstrations: int = 0
    keep_demonstrations: str = "all"
    action_source: str = "command"
    switch_distance: list[float] = field(
        default_factory=lambda: list(DemonstrationNoise().switch_distance))
    training_frames: str = "all"
    modes: str | int = field(default="auto", metadata=MODES_FIELD)
    restart_choice: str = "closed_loop"
    switch: str = "sample"
    selection: ModeSelectionConfig = field(default_factory=suitcase_selection_config)
    holding_speed: float = 0.05
    moved_distance: float = 0.05
    encoder: ImageEncoderSpec = field(default_factory=ImageEncoderSpec)
    sdn: SdnConfig = field(default_factory=suitcase_sdn_config)
    baseline: BaselineConfig = field(default_factory=suitcase_baseline_config)
    corrections: CorrectionConfig = field(default_factory=CorrectionConfig)
    trials: int = 10
    duration: float = 7.0
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)

    def validate(self):
        check_seed(self)
        at_least(self, 0, "under_lip_demonstrations")
        at_least(self, 1, "num_seeds", "demonstrations", "trials")
        require(self, len(self.switch_distance) == 2, "switch_distance", "[low, high] rad")
        self.demonstration_noise()   # checks the range
        one_of(self, "action_source", ACTION_SOURCES)
        one_of(self, "restart_choice", RESTART_CHOICES)
        one_of(self, "switch", SWITCH_RULES)
        one_of(self, "keep_demonstrations", KEEP_DEMONSTRATIONS)
        one_of(self, "training_frames", TRAINING_FRAMES)
        positive(self, "holding_speed", unit="rad/s")
        positive(self, "moved_distance", unit="rad")
        positive(self, "duration", unit="s")
        self.modes = checked_mode_count(self.modes)

    def demonstration_noise(self) -> DemonstrationNoise:
        """The guiding hand's per-episode variation, with this config's switch distance."""
        return DemonstrationNoise(switch_distance=tuple(self.switch_distance))

    def at_modes(self, num_modes: int) -> "SuitcasePipelineConfig":
        """This config with the SDN's K and the MDN's components set to ``num_modes`` (what
        the training workers get)."""
        return dataclasses.replace(
            self, modes=num_modes,
            sdn=dataclasses.replace(self.sdn, num_modes=num_modes),
            baseline=dataclasses.replace(self.baseline, num_components=num_modes))

    @classmethod
    def quick(cls, **overrides) -> "SuitcasePipelineConfig":
        """Small settings for CI and tests: 3 demonstrations, K fixed at 2 (no search), one
        restart, 4 epochs, 2 short trials (a smoke test, not an identification)."""
        settings = dict(num_seeds=1, demonstrations=3, trials=2, duration=2.0, modes=2,
                        sdn=suitcase_sdn_config(epochs=4),
                        baseline=suitcase_baseline_config(epochs=4))
        settings.update(overrides)
        return cls(**settings)


@dataclass
class GoalRestart:
    """One image SDN restart: its goals against the hand-picked ones (evaluation only)."""

    seed: int
    goal_error_deg: list[float]        # per mode (matched), max over the 8 joints
    phase_agreement: float             # argmax mode vs the demonstrator's phase
    training_nll: float
    training_seconds: float
    tracking_error: float | None = None   # rad, closed loop vs the demonstrations (if scored)
    chosen: bool = False
    trial_successes: int | None = None    # lid opened from the trials' new start postures


@dataclass
class ClosedLoopTrials:
    """One controller driven from images from every new start posture."""

    final_lid_deg: list[float]
    max_lid_deg: list[float]
    successes: int
    trials: int
    sim_seconds: float
    render_seconds: float
    frames: int


@dataclass
class CorrectionRound:
    """One round of kinesthetic corrections (:class:`CorrectionConfig`)."""

    round: int
    postures: int
    sdn_successes: int        # the SDN chosen before this round, from the round's postures
    corrections: int          # recorded: one per posture where the lid stayed shut
    kept: int                 # of them, those that opened the lid (added to the data)
    episodes: int             # demonstrations learned from after this round
    chosen_seed: int | None = None   # the restart chosen after retraining (None: no retrain)


@dataclass
class SuitcaseResult:
    """What the pipeline measured: ``metrics.json`` is ``asdict`` of this."""

    checkpoint: str
    num_modes: int                                  # K the models were trained with
    modes_chosen_by: str                            # the selection criterion, or "config"
    selection: dict | None                          # the K curve (asdict of ModeSelection)
    goals_deg: dict[str, list[list[float]]]        # "sdn" (chosen, matched), "hand_picked"
    goal_error_deg: list[float]                     # chosen SDN vs hand-picked, per goal
    sdn_modes: list[dict]                           # the chosen SDN's every mode (see modes_table)
    restart_spread_deg: float                       # max over restarts, modes and joints
    lid_probe: dict                                 # what the chosen SDN's switch reads
    phase_coverage: dict                            # what the demonstrations show
    sdn_seeds: list[GoalRestart]
    closed_loop: dict[str, ClosedLoopTrials]
    corrections: list[CorrectionRound]              # empty without corrections
    opened_angle_deg: float
    data: dict
    config: dict
    timings: dict
    provenance: dict


# ----------------------------------------------------------------------------- metrics
def match_modes(learned, reference) -> np.ndarray:
    """The learned mode matched to each reference goal (Hungarian on max-joint distance; with
    fewer learned modes than reference goals, each goal's nearest mode, modes repeating)."""
    cost = np.abs(np.asarray(reference)[:, None] - np.asarray(learned)[None]).max(-1)
    if cost.shape[1] < cost.shape[0]:
        return cost.argmin(1)
    rows, cols = linear_sum_assignment(cost)
    return cols[np.argsort(rows)]


def restart_spread_deg(goal_sets: list[np.ndarray]) -> float:
    """Largest deviation (deg, any joint, any mode) of a restart's goals from the restarts'
    mean, modes matched to the first restart's (each a set of goals matched to the hand-picked
    ones)."""
    aligned = np.array([g[match_modes(g, goal_sets[0])] for g in goal_sets])
    return float(np.degrees(np.abs(aligned - aligned.mean(0)).max()))


def lid_probe(policy: Policy, goals: np.ndarray, spec: SuitcaseSpec,
              lid_deg=LID_PROBE_DEG) -> dict:
    """What the image switch reads (evaluation only): the arm at rest at the learned goal of
    the mode matched to the via point, where a controller that keeps that mode comes to rest,
    rendered with the lid lifted by each angle in ``lid_deg``; the switch's probability of
    that mode at each. A switch that reads the arm gives it the opening mode there whatever
    the lid; one that reads the lid keeps the via mode while the lid is shut."""
    learned = np.stack([policy.parameters(k)["reference"] for k in range(policy.num_modes)])
    via_mode = int(match_modes(learned, goals)[0])
    runner = SuitcaseRunner(build_suitcase_diagram(controller_for(policy), spec, True), "mode")
    probabilities = []
    for angle in lid_deg:
        runner.reset(learned[via_mode], np.radians(angle))
        image = runner.run(1).images[0]          # rendered at the reset state
        probabilities.append(float(policy.switch_probabilities(image)[via_mode]))
    return {"via_mode": via_mode, "lid_deg": list(lid_deg),
            "via_mode_probability": probabilities}


def phase_coverage(demos: Demonstrations, goals: np.ndarray) -> dict:
    """How the demonstrations cover what the switch must tell apart (evaluation only: uses
    the demonstrator's phase): the opening frames, those of them with the lid still shut
    (below 1 deg), and the frames with every joint within 0.04 rad of the hand-picked via
    point."""
    opening = demos.teacher_mode == 1
    shut = np.degrees(demos.extras[LID_ANGLE]) < 1.0
    near = np.abs(demos.states[:, :demos.num_joints] - goals[0]).max(-1) < 0.04
    return {"opening_frames": int(opening.sum()),
            "opening_frames_lid_shut": int((opening & shut).sum()),
            "under_the_lip_frames_lid_shut": int((~opening & shut).sum()),
            "under_the_lip_frames": int((~opening).sum()),
            "frames_within_0.04_rad_of_via": int(near.sum())}


def holding_frames(demos: Demonstrations, speed: float, moved: float) -> np.ndarray:
    """(N,) bool: the frames where the arm holds still after a motion, from the states alone
    (no phase labels): every joint slower than ``speed`` (rad/s, m/s), and some joint has been
    more than ``moved`` (rad, m) from its episode's first position."""
    n = demos.num_joints
    q, v = demos.states[:, :n], demos.states[:, n:]
    keep = np.zeros(len(demos), dtype=bool)
    for e in np.unique(demos.episode):
        rows = demos.episode == e
        distance = np.abs(q[rows] - q[rows][0]).max(-1)
        keep[rows] = np.maximum.accumulate(distance) > moved
    return keep & (np.abs(v).max(-1) < speed)


def kept_demonstrations(demos: Demonstrations, keep: str, spec: SuitcaseSpec) -> Demonstrations:
    """The recorded episodes the pipeline learns from: ``keep="all"``, or ``"opened"``: those
    whose final lid angle is above ``spec.opened_angle`` (the lid angle is logged, never fed to
    a controller), renumbered 0, 1, ... ValueError when fewer than two are left."""
    if keep not in KEEP_DEMONSTRATIONS:
        raise ValueError(f"keep must be one of {KEEP_DEMONSTRATIONS}, got {keep!r}")
    if keep == "all":
        return demos
    opened = np.unique(demos.episode)[lid_angles_per_episode(demos, "final") > spec.opened_angle]
    if len(opened) < 2:
        raise ValueError(f"only {len(opened)} of the demonstrations opened the lid past "
                         f"{np.degrees(spec.opened_angle):.0f} deg: record more")
    return Demonstrations.concatenate([demos.select(np.isin(demos.episode, opened))])


def training_demonstrations(demos: Demonstrations, config) -> Demonstrations:
    """The frames the models are trained on (``config.training_frames``)."""
    if config.training_frames == "all":
        return demos
    keep = holding_frames(demos, config.holding_speed, config.moved_distance)
    if keep.sum() < 2:
        raise ValueError(f"only {int(keep.sum())} holding frames (speed < "
                         f"{config.holding_speed} rad/s): record more or longer demonstrations")
    return demos.select(keep)


def tracking_errors(controller, demos: Demonstrations,
                    spec: SuitcaseSpec = DEFAULT_SUITCASE) -> np.ndarray:
    """How closely ``controller`` (an image-driven arm controller) imitates each episode of
    ``demos`` in closed loop: the arm is driven from each episode's first posture (at rest, the
    lid closed) from the rendered images alone, for as many frames as the episode, and the
    episode's error is the mean over its frames of the largest joint distance (rad; the torso
    lift in m) between the driven arm and the demonstrated one. One error per episode, in the
    order of their labels; no phase labels or lid angles are used."""
    n = demos.num_joints
    tracks = [demos.states[demos.episode == e, :n] for e in np.unique(demos.episode)]
    frames = max(len(track) for track in tracks)
    driven = run_closed_loop(controller, np.array([track[0] for track in tracks]),
                             frames * spec.control_period, spec, render=True)
    return np.array([
        np.abs(driven.states[driven.episode == i, :n][:len(track)] - track).max(-1).mean()
        for i, track in enumerate(tracks)])


def tracking_error(controller, demos: Demonstrations,
                   spec: SuitcaseSpec = DEFAULT_SUITCASE) -> float:
    """The mean over the episodes of :func:`tracking_errors` (rad)."""
    return float(np.mean(tracking_errors(controller, demos, spec)))


def heldout_tracking_errors(model, heldout: Demonstrations,
                            spec: SuitcaseSpec = DEFAULT_SUITCASE, switch: str = "argmax",
                            seed: int = 0) -> np.ndarray:
    """:func:`tracking_errors` (one per held-out episode) of a trained torch model: the
    ``rollout`` of ``criterion="closed_loop"`` in
    :func:`~sdn_drake.models.selection.select_num_modes` (``switch``, ``seed``:
    :func:`~sdn_drake.systems.learned.controller_for`'s)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "model.npz"
        save_model(model, path)
        controller = controller_for(path, switch=switch, seed=seed)
    return tracking_errors(controller, heldout, spec)


# ----------------------------------------------------------------------------- workers
def _tracking_job(checkpoint: str, data_path: str, spec: SuitcaseSpec, switch: str,
                  seed: int) -> float:
    """:func:`tracking_error` of a checkpoint on the saved demonstrations."""
    return tracking_error(controller_for(checkpoint, switch=switch, seed=seed),
                          Demonstrations.load(data_path), spec)


def _trials_job(checkpoint: str, starts: np.ndarray, duration: float,
                spec: SuitcaseSpec, switch: str, seed: int) -> list[float]:
    """Final lid angles (deg) of a checkpoint driving the arm from images for ``duration`` s
    from every start posture (evaluation only)."""
    recording = run_closed_loop(controller_for(checkpoint, switch=switch, seed=seed), starts,
                                duration, spec, render=True)
    return np.degrees(lid_angles_per_episode(recording, "final")).tolist()


TRAINING_JOB = TrainingJob(frames=training_demonstrations, models=(("cnn", "regressor"),))
DATA_FILE = "suitcase_demonstrations.npz"       # in the output folder


# ----------------------------------------------------------------------------- stages
def record_stage(spec: SuitcaseSpec, config: SuitcasePipelineConfig,
                 progress: bool) -> Demonstrations:
    """The kinesthetic openings, rendered by the head camera, with the law family in the
    metadata."""
    starts = sample_start_postures(config.demonstrations, config.seed, spec)
    if config.under_lip_demonstrations:
        starts = np.vstack([starts, sample_under_lip_postures(
            config.under_lip_demonstrations, config.seed + UNDER_LIP_SEED_OFFSET, spec)])
    demos = record_demonstrations(len(starts), config.seed, spec, starts=starts,
                                  noise=config.demonstration_noise(),
                                  action_source=config.action_source,
                                  progress="recording" if progress else None)
    demos.metadata.update({"spec": asdict(spec), "family": config_to_dict(spec.law_family()),
                           "package_version": package_version()})
    return demos


def selection_stage(demos: Demonstrations, family: PidLawFamily,
                    config: SuitcasePipelineConfig, spec: SuitcaseSpec,
                    progress: bool) -> ModeSelection:
    """K chosen on the training frames by ``config.selection``'s criterion on held-out
    episodes (the curve for the report); the fits, and for ``closed_loop`` their rollouts
    (:func:`heldout_tracking_errors`), run as ``config.execution`` says."""
    def map_jobs(function, jobs):
        return run_jobs(function, jobs, config.execution,
                        "choosing K" if progress else None, unit="fit")

    def report(count):
        if progress:
            closed = ("" if count.closed_loop_error is None else
                      f", closed-loop error {count.closed_loop_error:.4f} ± "
                      f"{count.closed_loop_standard_error:.4f} rad")
            print(f"K = {count.num_modes}: held-out NLL {count.heldout_nll:.4f}, training "
                  f"{count.train_nll:.4f} nats/sample, {count.used_modes} modes used{closed}",
                  flush=True)
    rollout = (functools.partial(heldout_tracking_errors, spec=spec, switch=config.switch,
                                 seed=config.seed)
               if config.selection.criterion == "closed_loop" else None)
    return select_num_modes(FitProblem(demos, family, config.encoder, rollout), config.sdn,
                            config.selection, config.seed, map_jobs, report)


def score_restarts(checkpoints: Path, histories: dict, demos: Demonstrations,
                   goals: np.ndarray, tracking: dict[int, float] | None = None
                   ) -> tuple[list[GoalRestart], list[np.ndarray]]:
    """Every SDN restart's goals (the modes matched to the hand-picked goals) and agreement
    with the demonstrator's phase (evaluation only). The chosen one has the least closed-loop
    ``tracking`` error (by seed) where that is given, else the lowest marginal NLL; neither
    uses labels."""
    rows, goal_sets = [], []
    chosen = chosen_restart(histories, tracking)
    for (kind, seed), history in histories.items():
        if kind != "sdn":
            continue
        policy = Policy(checkpoints / f"sdn_seed{seed}.npz")
        learned = np.stack([policy.parameters(k)["reference"]
                            for k in range(policy.num_modes)])
        order = match_modes(learned, goals)
        goal_sets.append(learned[order])
        error = np.degrees(np.abs(learned[order] - goals).max(-1))
        agreement = mode_agreement(policy.mode(demos.images), demos.teacher_mode,
                                   policy.num_modes, NUM_MODES)
        rows.append(GoalRestart(seed, error.tolist(), float(agreement), history["final_nll"],
                                history["seconds"],
                                None if tracking is None else tracking[seed],
                                chosen=seed == chosen))
    return rows, goal_sets


def chosen_restart(histories: dict, tracking: dict[int, float] | None) -> int:
    """The seed of the SDN restart kept: the least closed-loop ``tracking`` error where that
    is given, else the lowest training NLL (the first on ties)."""
    seeds = [seed for kind, seed in histories if kind == "sdn"]
    return min(seeds, key=lambda seed: histories[("sdn", seed)]["final_nll"]
               if tracking is None else tracking[seed])


def restarts_stage(run: Run, config: SuitcasePipelineConfig, spec: SuitcaseSpec,
                   baselines=MODELS[1:]) -> tuple[dict, dict[int, float] | None]:
    """The SDN restarts (and ``baselines``) trained on the saved demonstrations into
    ``checkpoints``, replacing the restarts of an earlier round, and each restart's
    closed-loop :func:`tracking_error` on them where ``restart_choice="closed_loop"``;
    (histories, tracking by seed or None)."""
    data_path = run.work / DATA_FILE
    histories = run.train(TRAINING_JOB, config, data_path, baselines=baselines)
    if config.restart_choice != "closed_loop":
        return histories, None
    with run.stage("restart_choice"):
        seeds = [seed for kind, seed in histories if kind == "sdn"]
        jobs = [(str(run.work / "checkpoints" / f"sdn_seed{seed}.npz"), str(data_path), spec,
                 config.switch, config.seed) for seed in seeds]
        errors = list(run.jobs(_tracking_job, jobs, "choosing the restart", unit="restart"))
    return histories, dict(zip(seeds, errors))


def corrections_stage(run: Run, config: SuitcasePipelineConfig, spec: SuitcaseSpec,
                      demos: Demonstrations, restarts: tuple[dict, dict | None]):
    """The rounds of :class:`CorrectionConfig`, from the restarts' (histories, tracking
    errors): (demonstrations with the kept corrections, the last restarts' histories and
    tracking errors, the rounds' records). Saves the grown demonstrations."""
    histories, tracking = restarts
    rounds = []
    for number in range(1, config.corrections.rounds + 1):
        with run.stage("corrections"):
            record, corrections, opened = correction_round(run, config, spec, demos, number,
                                                           chosen_restart(histories, tracking))
        rounds.append(record)
        if corrections is None:
            break
        if not record.kept:
            continue
        demos = Demonstrations.concatenate(
            [demos, corrections.select(np.isin(corrections.episode, opened))])
        record.episodes = demos.num_episodes
        demos.save(run.work / DATA_FILE)
        histories, tracking = restarts_stage(run, config, spec, baselines=())
        record.chosen_seed = chosen_restart(histories, tracking)
    return demos, histories, tracking, rounds


def training_stage(run: Run, config: SuitcasePipelineConfig, spec: SuitcaseSpec,
                   demos: Demonstrations):
    """The SDN restarts, the rounds of corrections where the config asks for them, and the
    baselines (trained once, on the final demonstrations); (demonstrations, histories,
    tracking errors, the correction rounds' records) as :func:`corrections_stage` gives
    them."""
    if config.corrections.rounds == 0:
        return (demos, *restarts_stage(run, config, spec, baselines=MODELS[1:]), [])
    demos, histories, tracking, rounds = corrections_stage(
        run, config, spec, demos, restarts_stage(run, config, spec, baselines=()))
    histories.update(run.train(TRAINING_JOB, config, run.work / DATA_FILE, restarts=(),
                               baselines=MODELS[1:]))
    return demos, histories, tracking, rounds


def correction_round(run: Run, config: SuitcasePipelineConfig, spec: SuitcaseSpec,
                     demos: Demonstrations, number: int, chosen_seed: int):
    """Round ``number``: the chosen restart from new start postures, and the hand's
    corrections from where it failed; (the round's record, the corrections or None where
    nothing failed, the corrections' episodes that opened the lid)."""
    seed = config.seed + CORRECTION_SEED_OFFSET + number
    starts = sample_start_postures(config.corrections.postures, seed, spec)
    checkpoint = run.work / "checkpoints" / f"sdn_seed{chosen_seed}.npz"
    rollout = run_closed_loop(controller_for(checkpoint, switch=config.switch, seed=seed),
                              starts, config.duration, spec, render=True,
                              progress=run.label(f"corrections {number}: SDN"))
    failed = np.flatnonzero(lid_angles_per_episode(rollout, "final") <= spec.opened_angle)
    record = CorrectionRound(number, len(starts), len(starts) - len(failed), len(failed), 0,
                             demos.num_episodes)
    if not len(failed):
        return record, None, None
    last = [np.flatnonzero(rollout.episode == e)[-1] for e in failed]
    corrections = record_demonstrations(
        len(failed), seed, spec, noise=config.demonstration_noise(),
        action_source=config.action_source,
        progress=run.label(f"corrections {number}: hand"),
        starts=rollout.states[last, :rollout.num_joints],
        lid_angles=rollout.extras[LID_ANGLE][last])
    opened = np.unique(corrections.episode)[
        lid_angles_per_episode(corrections, "final") > spec.opened_angle]
    record.kept = len(opened)
    return record, corrections, opened


def modes_table(policy: Policy, demos: Demonstrations, goals: np.ndarray) -> list[dict]:
    """Every mode of an SDN: its goal (deg), its argmax share of the demonstration frames and of
    each demonstrator phase, and the hand-picked goal it is matched to (None: unmatched)."""
    learned = np.stack([policy.parameters(k)["reference"] for k in range(policy.num_modes)])
    matched = {int(m): g for g, m in enumerate(match_modes(learned, goals))}
    modes = np.asarray(policy.mode(demos.images))
    rows = []
    for k in range(policy.num_modes):
        rows.append({"mode": k, "goal_deg": np.degrees(learned[k]).tolist(),
                     "share": float(np.mean(modes == k)),
                     "share_per_phase": [float(np.mean(modes[demos.teacher_mode == p] == k))
                                         for p in range(NUM_MODES)],
                     "matched_goal": matched.get(k),
                     "distance_to_goals_deg": np.degrees(
                         np.abs(learned[k] - goals).max(-1)).tolist()})
    return rows


def closed_loop_stage(controllers: dict, starts: np.ndarray, spec: SuitcaseSpec,
                      duration: float, progress: bool) -> dict[str, tuple]:
    """Every controller from every start posture, the head camera rendering; (trials summary,
    recording) by name."""
    out = {}
    for name, controller in controllers.items():
        rec = run_closed_loop(controller, starts, duration, spec, render=True,
                              progress=f"closed loop {name}" if progress else None)
        final = np.degrees(lid_angles_per_episode(rec, "final"))
        out[name] = (ClosedLoopTrials(
            final.tolist(), np.degrees(lid_angles_per_episode(rec, "max")).tolist(),
            int(np.sum(final > np.degrees(spec.opened_angle))), len(starts),
            rec.metadata["sim_seconds"], rec.metadata["render_seconds"], len(rec)), rec)
    return out


def figures_stage(work: Path, demos: Demonstrations, closed: Demonstrations,
                  goals: np.ndarray, spec: SuitcaseSpec,
                  selection: ModeSelection | None = None) -> list[str]:
    sdn = Policy(work / "sdn.npz")
    mdn = Policy(work / "checkpoints" / "mdn.npz")
    learned = np.stack([sdn.parameters(k)["reference"] for k in range(sdn.num_modes)])
    first = demos.select(demos.episode == demos.episode[0])
    frame = int(np.flatnonzero(first.teacher_mode == 1)[0])       # the tool under the lip
    figures.goals_in_image_figure(work / "goals_in_image.png", first.images[frame], goals,
                                  learned, spec)
    episode = closed.select(closed.episode == closed.episode[0])
    figures.lid_and_mode_figure(work / "lid_and_mode.png", first, episode, sdn,
                                np.degrees(spec.opened_angle))
    figures.switching_sequence_figure(work / "switching_sequence.png", sdn, mdn, first,
                                      spec.control_period,
                                      (["under the lip", "opening"],
                                       [figures.MODE_COLOURS(0), figures.MODE_COLOURS(2)]))
    names = ["goals_in_image.png", "lid_and_mode.png", "switching_sequence.png"]
    if selection is not None:
        figures.mode_count_figure(work / "mode_count.png",
                                  [asdict(c) for c in selection.curve], selection.chosen,
                                  selection.criterion)
        names.insert(0, "mode_count.png")
    return names


def data_summary(recorded: Demonstrations, demos: Demonstrations, rounds: list,
                 config: SuitcasePipelineConfig, spec: SuitcaseSpec) -> dict:
    """The recording and the demonstrations trained on, for metrics.json's ``data``."""
    noise = config.demonstration_noise()
    simulated = len(recorded) * spec.control_period
    return {"frames": len(demos), "episodes": demos.num_episodes,
            "recorded_episodes": recorded.num_episodes,
            "correction_episodes": sum(r.kept for r in rounds),
            "under_lip_episodes": config.under_lip_demonstrations,
            "training_frames": len(training_demonstrations(demos, config)),
            "image_size": spec.image_size, "action_source": config.action_source,
            "demonstrations_opened": int(np.sum(
                lid_angles_per_episode(recorded, "final") > spec.opened_angle)),
            "render_fps": len(recorded) / max(recorded.metadata["render_seconds"], 1e-9),
            "sim_seconds": recorded.metadata["sim_seconds"],
            "sim_seconds_per_simulated_second": recorded.metadata["sim_seconds"] / simulated,
            "time_step_s": spec.time_step, "lid_extra": LID_ANGLE,
            "via_noise_deg": float(np.degrees(noise.via_noise)),
            "goal_noise_deg": float(np.degrees(noise.goal_noise)),
            "switch_distance_rad": list(noise.switch_distance)}


def trials_stage(run: Run, config: SuitcasePipelineConfig, spec: SuitcaseSpec,
                 rows: list[GoalRestart]) -> dict[str, tuple]:
    """The chosen SDN, the baselines and the oracle from the same start postures, then every
    other restart from them (how much the restart choice matters: each row's
    ``trial_successes``); the closed loops by name (:func:`closed_loop_stage`)."""
    goals = suitcase_goals(spec)
    trial_seed = config.seed + CLOSED_LOOP_SEED_OFFSET      # the postures' seed
    starts = sample_start_postures(config.trials, trial_seed, spec)
    with run.stage("closed_loop"):
        controllers = {"sdn": controller_for(run.work / "sdn.npz", switch=config.switch,
                                             seed=trial_seed)}
        controllers.update({kind: controller_for(run.work / "checkpoints" / f"{kind}.npz")
                            for kind in ("cnn", "mdn")})
        controllers["oracle"] = OracleSwitchController(spec, goals)
        loops = closed_loop_stage(controllers, starts, spec, config.duration, run.progress)
    with run.stage("other_restarts"):
        others = [r for r in rows if not r.chosen]
        jobs = [(str(run.work / "checkpoints" / f"sdn_seed{r.seed}.npz"), starts,
                 config.duration, spec, config.switch, trial_seed) for r in others]
        finals = list(run.jobs(_trials_job, jobs, "closed loop, other restarts",
                               unit="restart"))
        for row, final in zip(others, finals):
            row.trial_successes = int(np.sum(np.array(final) > np.degrees(spec.opened_angle)))
        next(r for r in rows if r.chosen).trial_successes = loops["sdn"][0].successes
    return loops


# ----------------------------------------------------------------------------- pipeline
def run_suitcase_pipeline(out, config: SuitcasePipelineConfig | None = None,
                          spec: SuitcaseSpec = DEFAULT_SUITCASE, progress: bool = True,
                          force: bool = False, inputs=()) -> SuitcaseResult:
    """Runs every stage and writes ``out`` atomically (never into a folder that holds one of
    ``inputs``, the files the command read); returns the result."""
    config = SuitcasePipelineConfig() if config is None else config
    goals = suitcase_goals(spec)
    with Run(out, config.execution, progress, force, inputs) as run:
        with run.stage("recording"):
            recorded = record_stage(spec, config, progress)
        demos = kept_demonstrations(recorded, config.keep_demonstrations, spec)
        demos.save(run.work / DATA_FILE)
        selection = None
        if config.modes == "auto":
            with run.stage("selection"):
                selection = selection_stage(training_demonstrations(demos, config),
                                            spec.law_family(), config, spec, progress)
        num_modes = config.modes if selection is None else selection.chosen
        demos, histories, tracking, rounds = training_stage(run, config.at_modes(num_modes),
                                                            spec, demos)
        rows, goal_sets = score_restarts(run.work / "checkpoints", histories, demos, goals,
                                         tracking)
        chosen = next(i for i, r in enumerate(rows) if r.chosen)
        sdn = Policy(run.keep(f"sdn_seed{rows[chosen].seed}.npz"))
        loops = trials_stage(run, config, spec, rows)
        figures_stage(run.work, demos, loops["sdn"][1], goals, spec, selection)
        result = SuitcaseResult(
            checkpoint="sdn.npz", num_modes=num_modes,
            modes_chosen_by=selection.criterion if selection is not None else "config",
            selection=None if selection is None else selection.to_dict(),
            goals_deg={"sdn": np.degrees(goal_sets[chosen]).tolist(),
                       "hand_picked": np.degrees(goals).tolist()},
            goal_error_deg=rows[chosen].goal_error_deg,
            sdn_modes=modes_table(sdn, demos, goals),
            restart_spread_deg=restart_spread_deg(goal_sets), sdn_seeds=rows,
            lid_probe=lid_probe(sdn, goals, spec), phase_coverage=phase_coverage(demos, goals),
            closed_loop={name: loop[0] for name, loop in loops.items()}, corrections=rounds,
            opened_angle_deg=float(np.degrees(spec.opened_angle)),
            data=data_summary(recorded, demos, rounds, config, spec),
            config=config_to_dict(config), timings=run.timings, provenance=provenance())
        run.finish(result, lambda: reports.suitcase_report(result, config))
    return result


def summary_line(result: SuitcaseResult) -> str:
    """What ``sdn-drake suitcase`` prints when it is done."""
    return "lid opened from images: " + ", ".join(
        f"{k} {v.successes}/{v.trials}" for k, v in result.closed_loop.items())
