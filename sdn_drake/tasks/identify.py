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
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sdn_drake.checks import Checked, at_least, check_seed
from sdn_drake.analysis.plant_modes import analyse_plant_modes
from sdn_drake.config import config_to_dict
from sdn_drake.demonstrations import DemonstrationError, Demonstrations
from sdn_drake.diagrams.plant import load_plant
from sdn_drake.evaluation import mode_agreement
from sdn_drake.features import StateEncoderSpec
from sdn_drake.files import atomic_output_dir, write_json, write_text
from sdn_drake.laws import PARAMETER_NAMES, PidLawFamily
from sdn_drake.models.io import save_model
from sdn_drake.models.selection import (MODES_FIELD, ModeSelection, ModeSelectionConfig,
                                        checked_mode_count, drop_unused_modes, select_num_modes)
from sdn_drake.models.training import (SdnConfig, TrainingData, mean_negative_log_likelihood,
                                       train_sdn)
from sdn_drake.policy import Policy
from sdn_drake.tasks import figures
from sdn_drake.tasks.common import provenance
from sdn_drake.tasks.execution import ExecutionConfig, run_jobs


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
    sdn: SdnConfig = field(default_factory=lambda: SdnConfig(epochs=150))
    selection: ModeSelectionConfig = field(default_factory=lambda: ModeSelectionConfig(
        epochs=80))
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)

    def validate(self):
        self.modes = checked_mode_count(self.modes)
        at_least(self, 1, "restarts")
        check_seed(self)
        if self.selection.criterion == "closed_loop":
            raise ValueError("selection.criterion 'closed_loop' needs a closed loop of your plant "
                             "to score each K, which identify does not build; use 'heldout' or "
                             "'bic', or call select_num_modes(..., rollout=...) from Python")

    @classmethod
    def quick(cls, **overrides) -> "IdentifyConfig":
        """Small settings for CI and tests (2 restarts, short fits, K up to 4)."""
        settings = dict(restarts=2, sdn=SdnConfig(epochs=40),
                        selection=ModeSelectionConfig(max_modes=4, restarts=1, epochs=30))
        settings.update(overrides)
        return cls(**settings)


@dataclass
class Law:
    """One identified mode: its law's parameters (per joint) and its share of the data."""

    mode: int
    share: float
    kp: list[float]
    kd: list[float]
    ki: list[float]
    reference: list[float]
    noise: list[float]
    learned: list[str]


@dataclass
class Restart:
    """One final fit: its marginal NLL (the choice), modes kept, and (evaluation only) its
    agreement with the demonstrator's modes."""

    seed: int
    nll: float
    modes_kept: list[int]
    seconds: float
    mode_agreement: float | None
    chosen: bool = False


@dataclass
class IdentifyResult:
    """What ``identify`` found: ``metrics.json`` is ``asdict`` of this (less ``policy``)."""

    out: str
    checkpoint: str
    num_modes: int
    laws: list[Law]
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


# --------------------------------------------------------------------------- worker jobs
def _fit_job(demos: Demonstrations, family: PidLawFamily, encoder, config: SdnConfig,
             seed: int, min_usage: float, path: str) -> dict:
    """One final fit on all demonstrations: trained, unused modes dropped, saved."""
    t0 = time.perf_counter()
    model, history = train_sdn(demos, family, encoder, config, seed)
    data = TrainingData(demos, family, encoder)
    model, kept = drop_unused_modes(model, data, min_usage)
    nll = mean_negative_log_likelihood(model, data)
    save_model(model, path, {"seed": seed, "config": config_to_dict(config),
                             "seconds": history["seconds"], "modes_kept": kept})
    return {"seed": seed, "nll": nll, "kept": kept,
            "seconds": time.perf_counter() - t0}


# --------------------------------------------------------------------------- stages
def _jobs_mapper(execution: ExecutionConfig, label: str | None):
    """``map_jobs(function, jobs)``: as ``execution`` says, or in this process for one local
    worker (no start-up cost: small problems and tests)."""
    def map_jobs(function, jobs):
        if execution.executor == "local" and execution.workers == 1:
            return (function(*job) for job in tqdm(list(jobs), desc=label,
                                                   disable=label is None, unit="fit"))
        return run_jobs(function, jobs, execution, label, unit="fit")
    return map_jobs


def select_stage(demos, family, encoder, config: IdentifyConfig, progress: bool
                 ) -> ModeSelection:
    """K chosen from the data (the curve for the report)."""
    def report(count):
        if progress:
            print(f"K = {count.num_modes}: held-out NLL {count.heldout_nll:.4f}, training "
                  f"{count.train_nll:.4f} nats/sample, {count.used_modes} modes used",
                  flush=True)
    mapper = _jobs_mapper(config.execution, None)
    return select_num_modes(demos, family, encoder, config.sdn, config.selection, config.seed,
                            mapper, report)


def fit_stage(demos, family, encoder, config: IdentifyConfig, num_modes: int,
              checkpoints: Path, progress: bool) -> list[Restart]:
    """``config.restarts`` fits with K modes on every demonstration; the chosen one (lowest
    marginal NLL) is marked."""
    checkpoints.mkdir()
    settings = copy.deepcopy(config.sdn)
    settings.num_modes = num_modes
    settings.init_candidates = max(settings.init_candidates, num_modes)
    settings.mode_prior = None
    jobs = [(demos, family, encoder, settings, config.seed + r, config.selection.min_usage,
             str(checkpoints / f"sdn_seed{config.seed + r}.npz"))
            for r in range(config.restarts)]
    rows = []
    for fit in _jobs_mapper(config.execution, "fits" if progress else None)(_fit_job, jobs):
        agreement = None
        if demos.teacher_mode is not None:
            policy = Policy(checkpoints / f"sdn_seed{fit['seed']}.npz")
            agreement = _agreement(policy, demos)
        rows.append(Restart(fit["seed"], fit["nll"], fit["kept"], fit["seconds"], agreement))
    min(rows, key=lambda r: r.nll).chosen = True
    return rows


def check_sample_period(demos: Demonstrations, family: PidLawFamily):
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


def _observations(policy: Policy, demos: Demonstrations):
    return demos.states if policy.observation == "state" else demos.images


def _agreement(policy: Policy, demos: Demonstrations) -> float:
    """Mode agreement with the demonstrator under the best matching (evaluation only)."""
    predicted = np.asarray(policy.mode(_observations(policy, demos)))
    # the demonstrator's labels may be any integers (-1/+1, say): numbered 0.. in order
    labels, truth = np.unique(demos.teacher_mode, return_inverse=True)
    return mode_agreement(predicted, truth, policy.num_modes, len(labels))


def laws_stage(policy: Policy, demos: Demonstrations) -> list[Law]:
    """The identified laws and each mode's share of the demonstrations."""
    modes = np.asarray(policy.mode(_observations(policy, demos)))
    rows = []
    for k in range(policy.num_modes):
        p = policy.parameters(k)
        rows.append(Law(k, float(np.mean(modes == k)),
                        *[np.asarray(p[name], float).tolist() for name in ("kp", "kd", "ki",
                                                                         "reference")],
                        np.exp(np.asarray(p["log_noise"], float)).tolist(),
                        list(policy.family.learned)))
    return rows


def units(family: PidLawFamily) -> dict:
    """Units of the law table (revolute joints; prismatic joints read m for rad)."""
    if family.actuation == "acceleration":
        return {"u": "rad/s^2", "kp": "1/s^2", "kd": "1/s", "ki": "1/s^3", "reference": "rad",
                "noise": "rad/s^2"}
    return {"u": "N·m", "kp": "N·m/rad", "kd": "N·m·s/rad", "ki": "N·m/(rad·s)",
            "reference": "rad", "noise": "N·m"}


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


def demonstration_summary(demos: Demonstrations) -> dict:
    return {"samples": len(demos), "episodes": demos.num_episodes, "joints": demos.num_joints,
            "has_demonstrator_modes": demos.teacher_mode is not None,
            "has_images": demos.images is not None}


# --------------------------------------------------------------------------- pipeline
def run_identify(demos: Demonstrations, family: PidLawFamily, out,
                 config: IdentifyConfig | None = None, plant=None, encoder=None,
                 progress: bool = True, force: bool = False, inputs=()) -> IdentifyResult:
    """Runs every stage and writes ``out`` atomically (see :func:`sdn_drake.files.
    atomic_output_dir`); returns the result with the chosen controller loaded as ``policy``.

    Args:
        demos: the demonstrations (with images for an image encoder).
        family: the law family of every mode.
        out: the output folder.
        config: an IdentifyConfig (default: IdentifyConfig()).
        plant: a model file (SDF/URDF path or package:// URL) of the fully actuated plant;
            when given every mode is analysed on it (``stability.json``).
        encoder: what the switch reads (default: ``config.encoder``, a state MLP; pass an
            ``ImageEncoderSpec`` for camera images).
        inputs: files the command read (the output folder may not hold them).
    """
    config = IdentifyConfig() if config is None else config
    encoder = config.encoder if encoder is None else encoder
    if demos.num_joints != family.num_joints:
        raise DemonstrationError(f"demonstrations have {demos.num_joints} joints, the law "
                                 f"family {family.num_joints}")
    check_sample_period(demos, family)
    if plant is not None:
        load_plant(plant, family)       # a wrong model file is refused before any fitting
    started = time.perf_counter()
    timings = {}
    with atomic_output_dir(out, inputs=inputs, force=force) as work:
        selection = None
        if config.modes == "auto":
            t0 = time.perf_counter()
            selection = select_stage(demos, family, encoder, config, progress)
            timings["selection_s"] = time.perf_counter() - t0
            num_modes = selection.chosen
        else:
            num_modes = int(config.modes)
        t0 = time.perf_counter()
        restarts = fit_stage(demos, family, encoder, config, num_modes, work / "checkpoints",
                             progress)
        timings["fits_s"] = time.perf_counter() - t0
        chosen = next(r for r in restarts if r.chosen)
        checkpoint = work / "sdn.npz"
        checkpoint.write_bytes((work / "checkpoints" / f"sdn_seed{chosen.seed}.npz")
                               .read_bytes())
        policy = Policy(checkpoint)
        stability = None
        if plant is not None:
            t0 = time.perf_counter()
            stability = analyse_plant_modes(plant, policy)
            stability["checkpoint"] = "sdn.npz"
            write_json(work / "stability.json", stability)
            timings["stability_s"] = time.perf_counter() - t0
        figure_names = figures_stage(work, policy, demos, selection)
        timings["total_s"] = time.perf_counter() - started
        result = IdentifyResult(
            out=str(out), checkpoint="sdn.npz", num_modes=policy.num_modes,
            laws=laws_stage(policy, demos), restarts=restarts,
            selection=None if selection is None else selection.to_dict(),
            mode_agreement=chosen.mode_agreement, units=units(family), stability=stability,
            demonstrations=demonstration_summary(demos), config=config_to_dict(config),
            timings=timings, provenance=provenance())
        write_json(work / "metrics.json", result.to_dict())
        write_text(work / "report.md", identify_report(result, family, figure_names))
    result.policy = Policy(Path(out) / "sdn.npz")
    return result


def _numbers(values, digits: int = 4) -> str:
    return ", ".join(f"{v:.{digits}g}" for v in values)


def identify_report(result: IdentifyResult, family: PidLawFamily, figure_names) -> str:
    """report.md: the law table (units), mode usage, the K curve, restarts, stability."""
    u = result.units
    lines = ["# Identified hybrid PID controller", "",
             f"Made by `sdn-drake identify` from {result.demonstrations['samples']} samples in "
             f"{result.demonstrations['episodes']} episodes ({family.num_joints} joints, "
             f"{family.actuation} law, control period {family.dt} s). Learned per mode: "
             f"{', '.join(family.learned)}; fixed: "
             f"{', '.join(n for n in PARAMETER_NAMES if n not in family.learned)}.", "",
             f"## Laws ({result.num_modes} modes)", "",
             f"Per joint; u = kp (q - reference) + kd v (+ ki integral), u in {u['u']}.", "",
             f"| mode | share | kp ({u['kp']}) | kd ({u['kd']}) | reference ({u['reference']}) "
             f"| noise ({u['noise']}) |", "|---|---|---|---|---|---|"]
    for law in result.laws:
        lines.append(f"| {law.mode} | {law.share:.3f} | {_numbers(law.kp)} | {_numbers(law.kd)} "
                     f"| {_numbers(law.reference)} | {_numbers(law.noise)} |")
    if result.selection is not None:
        s = result.selection
        dropped = ([f"The final fits at K = {s['chosen']} left "
                    f"{s['chosen'] - result.num_modes} mode(s) unused (under "
                    f"min_usage of the samples); the laws above are the {result.num_modes} "
                    "used.", ""] if result.num_modes != s["chosen"] else [])
        lines += ["", f"## Choosing K: K = {s['chosen']} (criterion: {s['criterion']}, "
                  f"tolerance {s['tolerance']} nats/sample)", "", *dropped,
                  f"{s['heldout_samples']} samples ({len(s['heldout_episodes'])} whole "
                  f"episodes, or pieces of one, in {s['splits']} disjoint held-out set(s)) "
                  "held out; each K scored by the best restart of each set by training NLL, "
                  "pooled over the sets.", "",
                  "| K | held-out NLL | training NLL | BIC / N | modes used |",
                  "|---|---|---|---|---|"]
        for c in s["curve"]:
            lines.append(f"| {c['num_modes']} | {c['heldout_nll']:.4f} | {c['train_nll']:.4f} "
                         f"| {c['bic_per_sample']:.4f} | {c['used_modes']} |")
    lines += ["", "## Restarts (chosen by marginal NLL, no labels)", "",
              "| seed | NLL (nats/sample) | modes kept | agreement with demonstrator | chosen |",
              "|---|---|---|---|---|"]
    for r in result.restarts:
        agreement = "–" if r.mode_agreement is None else f"{r.mode_agreement:.4f}"
        lines.append(f"| {r.seed} | {r.nll:.4f} | {r.modes_kept} | {agreement} | "
                     f"{'yes' if r.chosen else ''} |")
    if result.stability is not None:
        lines += ["", "## Each mode held fixed on the plant (`stability.json`)", "",
                  "| mode | equilibrium q | offset from reference | max Re(eig) (1/s) | verdict "
                  "| mode active there |", "|---|---|---|---|---|---|"]
        for m in result.stability["modes"]:
            eq = m["equilibrium"]
            lines.append(
                f"| {m['mode']} | {'–' if eq is None else _numbers(eq[:family.num_joints])} | "
                f"{'–' if eq is None else _numbers(m['offset_from_reference'], 3)} | "
                f"{'–' if eq is None else format(m['max_real_eigenvalue'], '.3g')} | "
                f"{m['verdict']} | {m.get('mode_active_at_equilibrium', '–')} |")
    lines += ["", "## Figures", ""] + [f"![{n}]({n})" for n in figure_names]
    p = result.provenance
    lines += ["", "---", "", f"Made by sdn-drake {p['sdn_drake']} (commit {p['commit']}) with "
              f"drake {p['drake']}, torch {p['torch']}; the config is in `metrics.json`.", ""]
    return "\n".join(lines)
