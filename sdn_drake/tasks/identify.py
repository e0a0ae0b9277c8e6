"""The identify pipeline: a user's demonstrations and law family in, a hybrid controller out.

``run_identify(demos, family, out, config)`` is what ``sdn-drake identify`` and
:func:`sdn_drake.identify` run, as stages returning typed results: choose K (``modes: auto``:
:mod:`sdn_drake.models.selection`, whole episodes held out); fit restarts with that K on every
demonstration and keep the one of lowest marginal NLL (no labels); drop modes no demonstration
uses; read the laws; with a plant model file, analyse every mode on that plant; draw where each
mode is active; write ``sdn.npz``, ``metrics.json``, ``report.md`` (and ``stability.json``)
into ``out``, atomically. The demonstrator's modes, when the data have them, are used only to
score the result.
"""

import copy
import dataclasses
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from sdn_drake.checks import Checked, at_least, check_seed
from sdn_drake.analysis.plant_modes import analyse_plant_modes
from sdn_drake.config import config_to_dict
from sdn_drake.demonstrations import DemonstrationError, Demonstrations
from sdn_drake.diagrams.plant import load_plant
from sdn_drake.evaluation import best_mode_matching, mode_agreement
from sdn_drake.features import StateEncoderSpec
from sdn_drake.files import write_json
from sdn_drake.laws import PARAMETER_NAMES
from sdn_drake.linear_laws import LinearLawFamily, term_units
from sdn_drake.models.initialisation import STRATEGY_TEXT, applicable_strategy
from sdn_drake.models.selection import (MODES_FIELD, ModeSelection, ModeSelectionConfig,
                                        FitProblem, checked_mode_count, select_num_modes)
from sdn_drake.model_files import PlantModelError
from sdn_drake.models.training import SdnConfig
from sdn_drake.plant_terms import joint_units
from sdn_drake.policy import Policy
from sdn_drake.tasks import reports
from sdn_drake.viz import figures
from sdn_drake.tasks.common import provenance
from sdn_drake.tasks.execution import ExecutionConfig, run_in_process, run_jobs
from sdn_drake.tasks.run import Run


def identify_sdn_config(**overrides) -> SdnConfig:
    """identify's training settings: 360 epochs of at most 10 Adam steps of batch 1024 at
    learning rate 0.03 (one pass over 10,000 samples an epoch; on longer logs each epoch is a
    random part of them), so one fit is 3,600 steps whatever the log's length (what shorter
    fits leave wrong: docs/identify.md)."""
    settings = dict(epochs=360, batch_size=1024, learning_rate=0.03, steps_per_epoch=10)
    settings.update(overrides)
    return SdnConfig(**settings)


@dataclass
class IdentifyConfig(Checked):
    """Everything ``sdn-drake identify`` does; the same config and seed give the same numbers.

    ``modes`` is "auto" (choose K, see ``selection``) or a whole number of modes.
    ``restarts`` is the number of final fits (seeds ``seed``...), the one of lowest marginal
    NLL kept.
    """

    seed: int = 0
    modes: str | int = field(default="auto", metadata=MODES_FIELD)
    restarts: int = 5
    encoder: StateEncoderSpec = field(default_factory=StateEncoderSpec)
    sdn: SdnConfig = field(default_factory=lambda: identify_sdn_config())
    selection: ModeSelectionConfig = field(default_factory=lambda: ModeSelectionConfig(
        restarts=2, epochs=50))
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)

    def validate(self):
        self.modes = checked_mode_count(self.modes)
        at_least(self, 1, "restarts")
        check_seed(self)
        if self.selection.criterion == "closed_loop":
            raise ValueError("selection.criterion 'closed_loop' needs a closed loop of your plant "
                             "to score each K, which identify does not build; use 'heldout' or "
                             "'bic', or give select_num_modes a FitProblem with a rollout from Python")

    @classmethod
    def quick(cls, **overrides) -> "IdentifyConfig":
        """Small settings for CI and tests (2 restarts, short fits, K up to 4)."""
        settings = dict(restarts=2, sdn=identify_sdn_config(epochs=40),
                        selection=ModeSelectionConfig(max_modes=4, restarts=1, epochs=30))
        settings.update(overrides)
        return cls(**settings)


@dataclass
class Law:
    """One identified mode of a PID family: its law's parameters (per joint) and its share of
    the data."""

    mode: int
    share: float
    kp: list[float]
    kd: list[float]
    ki: list[float]
    reference: list[float]
    noise: list[float]
    learned: list[str]


@dataclass
class WeightLaw:
    """One identified mode of a linear family: every term's weights (per actuator; see
    :mod:`sdn_drake.linear_laws`), the noise (with the family's floor) and its share."""

    mode: int
    share: float
    weights: dict[str, list[float]]
    noise: list[float]
    learned: list[str]


@dataclass
class Restart:
    """One final fit: its marginal NLL (the choice), modes kept, the start of its laws, and
    (evaluation only) its agreement with the demonstrator's modes."""

    seed: int
    nll: float
    modes_kept: list[int]
    seconds: float
    mode_agreement: float | None
    chosen: bool = False
    start: str = ""


@dataclass
class Doubt:
    """Something that makes an identification doubtful: ``kind`` (noise, undetermined,
    restarts, cap, few_samples) and what was found, in words."""

    kind: str
    message: str


@dataclass
class IdentifyResult:
    """What ``identify`` found: ``metrics.json`` is ``asdict`` of this (less ``policy``)."""

    out: str
    checkpoint: str
    num_modes: int
    laws: list[Law] | list[WeightLaw]
    start: dict
    doubts: list[Doubt]
    notes: list[str]
    restarts: list[Restart]
    selection: dict | None
    mode_agreement: float | None
    units: dict
    stability: dict | None
    demonstrations: dict
    config: dict
    timings: dict
    provenance: dict
    policy: Policy | None = None

    def to_dict(self) -> dict:
        data = asdict(self)
        data.pop("policy")
        return data


# --------------------------------------------------------------------------- stages
def _jobs_mapper(execution: ExecutionConfig, label: str | None):
    """``map_jobs(function, jobs)``: as ``execution`` says, or in this process for one local
    worker (no start-up cost: small problems and tests)."""
    def map_jobs(function, jobs):
        if execution.executor == "local" and execution.workers == 1:
            return run_in_process(function, jobs, label, unit="fit")
        return run_jobs(function, jobs, execution, label, unit="fit")
    return map_jobs


def select_stage(run: Run, problem: FitProblem, config: IdentifyConfig,
                 verbose: bool) -> ModeSelection:
    """K chosen from the data (the curve for the report); one line per K on stderr with
    ``verbose``, and a progress bar of the fits where the run shows progress."""
    def report(count):
        if verbose:
            print(f"K = {count.num_modes}: held-out NLL {count.heldout_nll:.4f}, training "
                  f"{count.train_nll:.4f} nats/sample, {count.used_modes} modes used",
                  file=sys.stderr, flush=True)
    mapper = _jobs_mapper(config.execution, run.label("K search fits"))
    return select_num_modes(problem, config.sdn, config.selection, config.seed, mapper, report)


def fit_stage(problem: FitProblem, config: IdentifyConfig, num_modes: int, checkpoints: Path,
              label: str | None = None) -> list[Restart]:
    """``config.restarts`` fits with K modes on every demonstration, saved into the new folder
    ``checkpoints`` (a progress bar labelled ``label``, or none); the chosen one (lowest
    marginal NLL) is marked."""
    demos = problem.demos
    checkpoints.mkdir()
    settings = copy.deepcopy(config.sdn)
    settings.num_modes = num_modes
    settings.init_candidates = max(settings.init_candidates, num_modes)
    settings.mode_prior = None
    jobs = [(settings, config.seed + r, config.selection.min_usage,
             str(checkpoints / f"sdn_seed{config.seed + r}.npz"))
            for r in range(config.restarts)]
    rows = []
    for fit in _jobs_mapper(config.execution, label)(problem.final_fit, jobs):
        agreement = None
        if demos.teacher_mode is not None:
            policy = Policy(checkpoints / f"sdn_seed{fit['seed']}.npz")
            agreement = _agreement(policy, demos)
        rows.append(Restart(fit["seed"], fit["nll"], fit["kept"], fit["seconds"], agreement,
                            start=fit["start"]))
    min(rows, key=lambda r: r.nll).chosen = True
    return rows


def check_sample_period(demos: Demonstrations, family):
    """DemonstrationError unless the demonstrations' sample period (the median step within
    episodes, s) is the law family's ``dt`` to 1 %: the controllers run the law every ``dt``."""
    same = demos.episode[1:] == demos.episode[:-1]
    if not same.any():
        return
    step = float(np.median(np.diff(demos.time)[same]))
    if abs(step - family.dt) > 0.01 * family.dt:
        raise DemonstrationError(f"the demonstrations are sampled every {step:.6g} s (median "
                                 f"step within episodes) but the law family's dt is "
                                 f"{family.dt} s; set dt in the family to the control period")


def with_plant(family, plant):
    """A linear family with ``plant`` as its model where the family names none
    (PlantModelError where it names another); a PID family unchanged."""
    if not isinstance(family, LinearLawFamily) or plant is None:
        return family
    if family.plant and family.plant != str(plant):
        raise PlantModelError(f"the law family's plant is {family.plant} but --plant is "
                              f"{plant}; give one of them")
    return family if family.plant else dataclasses.replace(family, plant=str(plant))


def action_columns(demos: Demonstrations, family) -> tuple[Demonstrations, list[str]]:
    """The demonstrations with one action column per actuator of the family, and notes on
    what was done. Columns of joints the family does not actuate (all of the plant's joints
    were logged) are left out when they are all zero, and refused otherwise. Every action
    column must vary: a constant one (an unactuated joint logged as 0, say) would let its
    law's noise shrink without bound, and the likelihood that chooses K and the restart would
    measure only that."""
    notes = []
    m, n = family.num_actions, family.num_joints
    if demos.num_actions != m:
        actuated = list(getattr(family, "actuated_joints", range(n)))
        if demos.num_actions != n:
            raise DemonstrationError(f"the demonstrations have {demos.num_actions} action "
                                     f"columns; the law family has {m} actuators (or give "
                                     f"all {n} joints' columns)")
        others = [j for j in range(n) if j not in actuated]
        moving = [f"u{j}" for j in others if np.any(demos.actions[:, j] != 0)]
        if moving:
            raise DemonstrationError(f"action column(s) {', '.join(moving)} are of joints the "
                                     f"law family does not actuate (actuated_joints "
                                     f"{actuated}) but are not zero")
        notes.append(f"action column(s) {', '.join(f'u{j}' for j in others)} of the "
                     f"unactuated joint(s) {others} are all zero: left out (the family "
                     f"actuates joints {actuated})")
        demos = dataclasses.replace(demos, actions=demos.actions[:, actuated])
    for j in range(demos.num_actions):
        column = demos.actions[:, j]
        if np.all(column == column[0]):
            raise DemonstrationError(
                f"action column {j} is {column[0]:g} in every sample: its law's noise would "
                f"shrink without bound, and the likelihood that chooses K would measure only "
                f"that; record the actuator's real command, or leave the joint out (a linear "
                f"family with actuated_joints)")
    return demos, notes


def prepare_stage(demos: Demonstrations, family, plant):
    """(demonstrations, family, notes) checked and fitted to each other before any fitting:
    the joints, the plant model (loaded, its actuation checked against the family; a linear
    family's plant terms read it), the sample period, the action columns."""
    if demos.num_joints != family.num_joints:
        raise DemonstrationError(f"demonstrations have {demos.num_joints} joints, the law "
                                 f"family {family.num_joints}")
    family = with_plant(family, plant)
    if plant is not None:
        load_plant(plant, family)       # a wrong model file is refused before any fitting
    check_sample_period(demos, family)
    demos, notes = action_columns(demos, family)
    return demos, family, notes


def _observations(policy: Policy, demos: Demonstrations):
    return demos.states if policy.observation == "state" else demos.images


def _agreement(policy: Policy, demos: Demonstrations) -> float:
    """Mode agreement with the demonstrator under the best matching (evaluation only)."""
    predicted = np.asarray(policy.mode(_observations(policy, demos)))
    # the demonstrator's labels may be any integers (-1/+1, say): numbered 0.. in order
    labels, truth = np.unique(demos.teacher_mode, return_inverse=True)
    return mode_agreement(predicted, truth, policy.num_modes, len(labels))


def laws_stage(policy: Policy, demos: Demonstrations) -> list:
    """The identified laws and each mode's share of the demonstrations."""
    modes = np.asarray(policy.mode(_observations(policy, demos)))
    family = policy.family
    rows = []
    for k in range(policy.num_modes):
        p = policy.parameters(k)
        share = float(np.mean(modes == k))
        noise = family.noise(p["log_noise"]).tolist()
        if isinstance(family, LinearLawFamily):
            rows.append(WeightLaw(k, share, {t: np.asarray(p[t], float).tolist()
                                             for t in family.terms[:-1]}, noise,
                                  list(family.learned)))
        else:
            rows.append(Law(k, share, *[np.asarray(p[name], float).tolist()
                                        for name in ("kp", "kd", "ki", "reference")],
                            noise, list(family.learned)))
    return rows


def units(family, plant=None) -> dict:
    """Units of the law table (revolute joints; prismatic joints read m for rad, unless the
    plant model says which joints are prismatic)."""
    if isinstance(family, LinearLawFamily):
        joint = (joint_units(family.plant or plant) if (family.plant or plant)
                 else ["rad"] * family.num_joints)
        action = "/".join(sorted({"N" if joint[j] == "m" else "N·m"
                                  for j in family.actuated_joints}))
        return {"u": action, "noise": action, "terms": term_units(family, joint, action)}
    if family.actuation == "acceleration":
        return {"u": "rad/s^2", "kp": "1/s^2", "kd": "1/s", "ki": "1/s^3", "reference": "rad",
                "noise": "rad/s^2"}
    return {"u": "N·m", "kp": "N·m/rad", "kd": "N·m·s/rad", "ki": "N·m/(rad·s)",
            "reference": "rad", "noise": "N·m"}


NOISE_RATIO = 5.0
"""A mode whose noise is this many times the median of the other modes' is doubtful."""
RESTART_NLL_SPREAD = 0.1
"""Restarts whose NLL spans more than this (nats per sample) disagree."""
RESTART_LAW_DIFFERENCE = 0.05
"""The relative difference of the two best restarts' laws above which they disagree."""
SAMPLES_PER_PARAMETER = 10


def _mode_parameters(policy: Policy, k: int) -> np.ndarray:
    family = policy.family
    p = policy.parameters(k)
    names = family.terms[:-1] if isinstance(family, LinearLawFamily) else \
        [n for n in PARAMETER_NAMES if n != "log_noise"]
    return np.concatenate([np.asarray(p[name], float).ravel() for name in names])


def _undetermined(policy: Policy, demos: Demonstrations, modes: np.ndarray) -> list[str]:
    """The learned parameters whose feature never varies on their mode's samples."""
    family = policy.family
    found = []
    if isinstance(family, LinearLawFamily):
        direct, pfl, _, _ = family.law_inputs(demos.states)
        columns = {t: direct[:, i] for i, t in enumerate(family.features)}
        columns.update({f"pfl:{t}": pfl[:, i] for i, t in enumerate(family.pfl_features)})
        checks = [(t, columns[t]) for t in family.learned
                  if t in columns and family._parsed.get(t.removeprefix("pfl:")) != [("one",)]]
    else:
        n = family.num_joints
        checks = []
        for j in range(n):
            for name, column in (("kp", demos.states[:, j]), ("kd", demos.states[:, n + j])):
                if name in family.learned:
                    checks.append((f"{name}[{j}]", column))
    for k in range(policy.num_modes):
        rows = modes == k
        if rows.sum() < 2:
            continue
        for name, column in checks:
            values = column[rows]
            if np.ptp(values) <= 1e-9 * (1.0 + np.abs(values).max()):
                found.append(f"mode {k}: {name} (its feature is {values[0]:g} in every sample "
                             f"of the mode)")
    return found


def _mode_doubts(policy: Policy, modes: np.ndarray) -> list[Doubt]:
    """Per mode: noise far above the other modes', or too few samples for its parameters."""
    family = policy.family
    noise = np.array([family.noise(policy.parameters(k)["log_noise"])
                      for k in range(policy.num_modes)])          # (K, m)
    doubts = []
    for k in range(policy.num_modes):
        others = np.delete(noise, k, axis=0)
        if len(others) and np.any(noise[k] > NOISE_RATIO * np.median(others, axis=0)):
            doubts.append(Doubt("noise", f"mode {k}'s noise {reports.numbers(noise[k])} is more than "
                                f"{NOISE_RATIO:g} times the other modes' (median "
                                f"{reports.numbers(np.median(others, axis=0))}): its law may be a "
                                f"poor fit, or several laws merged"))
        count = int(np.sum(modes == k))
        if count < SAMPLES_PER_PARAMETER * family.num_learned:
            doubts.append(Doubt("few_samples", f"mode {k} is active on {count} samples, fewer "
                                f"than {SAMPLES_PER_PARAMETER} per learned parameter "
                                f"({family.num_learned}): its law rests on few "
                                f"demonstrations"))
    return doubts


def _restart_doubts(policy: Policy, demos: Demonstrations, modes: np.ndarray,
                    restarts: list[Restart], checkpoints: Path) -> list[Doubt]:
    """The restarts disagree: their NLL spreads, or the two best differ in a law or in the
    modes they keep."""
    doubts = []
    nll = np.array([r.nll for r in restarts])
    if np.ptp(nll) > RESTART_NLL_SPREAD:
        doubts.append(Doubt("restarts", f"the restarts' NLL spans {nll.min():.4f} to "
                            f"{nll.max():.4f} nats/sample: the fit depends on its start "
                            f"(more restarts, or longer fits, may find better)"))
    order = sorted(restarts, key=lambda r: r.nll)
    other = Policy(checkpoints / f"sdn_seed{order[1].seed}.npz")
    if other.num_modes != policy.num_modes:
        return doubts + [Doubt("restarts", f"the two best restarts keep {policy.num_modes} "
                               f"and {other.num_modes} modes")]
    matching = best_mode_matching(modes, np.asarray(other.mode(_observations(other, demos))),
                                  policy.num_modes, other.num_modes)
    worst = max(np.linalg.norm(_mode_parameters(policy, a) - _mode_parameters(other, b))
                / max(np.linalg.norm(_mode_parameters(other, b)), 1e-12)
                for a, b in matching.items())
    if worst > RESTART_LAW_DIFFERENCE:
        doubts.append(Doubt("restarts", f"the two best restarts (seeds {order[0].seed}, "
                            f"{order[1].seed}) differ in a law by {100 * worst:.1f} % "
                            f"(relative norm of its parameters)"))
    return doubts


def doubts_stage(policy: Policy, demos: Demonstrations, restarts: list[Restart],
                 checkpoints: Path, capped_at: int | None = None) -> list[Doubt]:
    """What makes this identification doubtful (see :class:`Doubt`); empty when nothing
    does. ``capped_at``: the K chosen where it is the largest the search tried."""
    modes = np.asarray(policy.mode(_observations(policy, demos)))
    doubts = _mode_doubts(policy, modes)
    doubts += [Doubt("undetermined", f"{item}: the data cannot determine it")
               for item in _undetermined(policy, demos, modes)]
    if len(restarts) > 1:
        doubts += _restart_doubts(policy, demos, modes, restarts, checkpoints)
    if capped_at is not None:
        doubts.append(Doubt("cap", f"K = {capped_at} is the largest the search tried "
                            f"(selection.max_modes): raise it to see whether more modes "
                            f"help"))
    return doubts


def figures_stage(work: Path, policy: Policy, demos: Demonstrations,
                  selection: ModeSelection | None):
    names = []
    if selection is not None:
        figures.mode_count_figure(work / "mode_count.png",
                                  [asdict(c) for c in selection.curve], selection.chosen,
                                  selection.criterion)
        names.append("mode_count.png")
    modes = np.asarray(policy.mode(_observations(policy, demos)))
    shares = np.bincount(modes, minlength=policy.num_modes) / len(demos)
    figures.mode_usage_bar_figure(work / "mode_usage.png", shares)
    names.append("mode_usage.png")
    if policy.observation == "state" and policy.num_joints == 1:
        figures.phase_plane_modes_figure(work / "mode_regions.png", policy, demos.states,
                                         bool(policy.family.wrap_mask[0]))
        names.append("mode_regions.png")
    else:
        figures.mode_sequence_figure(work / "mode_sequence.png", modes, policy.num_modes, demos)
        names.append("mode_sequence.png")
        if policy.observation == "state":
            figures.mode_projections_figure(work / "mode_projections.png", policy,
                                            demos.states)
            names.append("mode_projections.png")
    return names


def stability_stage(work: Path, plant, policy: Policy) -> dict:
    """Every mode held fixed on the plant (:func:`~sdn_drake.analysis.plant_modes.
    analyse_plant_modes`), written to ``stability.json``."""
    stability = analyse_plant_modes(plant, policy)
    stability["checkpoint"] = "sdn.npz"
    write_json(work / "stability.json", stability)
    return stability


def demonstration_summary(demos: Demonstrations) -> dict:
    return {"samples": len(demos), "episodes": demos.num_episodes, "joints": demos.num_joints,
            "has_demonstrator_modes": demos.teacher_mode is not None,
            "has_images": demos.images is not None}


# --------------------------------------------------------------------------- pipeline
def _tell(verbose: bool, lines: list[str]):
    """Each line on stderr, where ``verbose``."""
    for line in lines if verbose else ():
        print(line, file=sys.stderr, flush=True)


def run_identify(demos: Demonstrations, family, out, config: IdentifyConfig | None = None,
                 plant=None, encoder=None, progress: bool = True, force: bool = False,
                 inputs=(), verbose: bool = True) -> IdentifyResult:
    """Runs every stage and writes ``out`` atomically (see :func:`sdn_drake.files.
    atomic_output_dir`); returns the result with the chosen controller loaded as ``policy``.

    Args:
        demos: the demonstrations (with images for an image encoder).
        family: the law family of every mode (PID, or linear: :mod:`sdn_drake.families`).
        out: the output folder.
        config: an IdentifyConfig (default: IdentifyConfig()).
        plant: a model file (SDF/URDF path or package:// URL) of the plant; its actuation is
            checked against the family, a linear family's plant terms read it, and every mode
            is analysed on it (``stability.json``).
        encoder: what the switch reads (default: ``config.encoder``, a state MLP; pass an
            ``ImageEncoderSpec`` for camera images).
        progress: progress bars of the fits.
        inputs: files the command read (the output folder may not hold them).
        verbose: one stderr line per K of the search, per note and per doubt (the command
            line's, whatever its --no-progress; the result holds them all either way).
    """
    config = IdentifyConfig() if config is None else config
    encoder = config.encoder if encoder is None else encoder
    demos, family, notes = prepare_stage(demos, family, plant)
    start = applicable_strategy(family, config.sdn.init)
    _tell(verbose, [f"note: {note}" for note in notes])
    with Run(out, config.execution, progress, force, inputs, pool=True) as run:
        problem = FitProblem(demos, family, encoder)
        selection = None
        if config.modes == "auto":
            with run.stage("selection"):
                selection = select_stage(run, problem, config, verbose)
        num_modes = int(config.modes) if selection is None else selection.chosen
        with run.stage("fits"):
            restarts = fit_stage(problem, config, num_modes, run.work / "checkpoints",
                                 run.label("fits"))
        chosen = next(r for r in restarts if r.chosen)
        policy = Policy(run.keep(f"sdn_seed{chosen.seed}.npz"))
        capped = selection is not None and selection.chosen >= config.selection.max_modes
        doubts = doubts_stage(policy, demos, restarts, run.work / "checkpoints",
                              selection.chosen if capped else None)
        _tell(verbose, [f"warning: doubtful identification ({d.kind}): {d.message}"
                        for d in doubts])
        stability = None
        if plant is not None:
            with run.stage("stability"):
                stability = stability_stage(run.work, plant, policy)
        figure_names = figures_stage(run.work, policy, demos, selection)
        result = IdentifyResult(
            out=str(out), checkpoint="sdn.npz", num_modes=policy.num_modes,
            laws=laws_stage(policy, demos),
            start={"strategy": start, "description": STRATEGY_TEXT[start]},
            doubts=doubts, notes=notes, restarts=restarts,
            selection=None if selection is None else selection.to_dict(),
            mode_agreement=chosen.mode_agreement, units=units(family, plant),
            stability=stability, demonstrations=demonstration_summary(demos),
            config=config_to_dict(config), timings=run.timings, provenance=provenance())
        run.finish(result, lambda: reports.identify_report(result, family, figure_names))
    result.policy = Policy(Path(out) / "sdn.npz")
    return result
