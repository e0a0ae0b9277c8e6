"""The pendulum pipeline: record the teacher, identify it with SDNs, compare in closed loop.

``run_pendulum_pipeline(out, config)`` is what ``sdn-drake pendulum`` and ``make demo`` run. It
is a sequence of stages, each returning typed results: record the demonstrations in Drake;
train SDN restarts and the baselines (in worker processes), among them as many restarts of a
mixture of linear experts fitted by EM; choose the restarts by their likelihood; evaluate every
controller in Drake closed loop; score the identification against the teacher (evaluation
only); analyse the chosen SDN's modes; draw the figures, the Meshcat replay
and the swing-up GIF, and render report.md and report.html.
Everything is written into ``out`` atomically. Training code and Drake code meet only through
files (demonstrations, checkpoints).
"""

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from sdn_drake.analysis import PendulumAnalysisConfig
from sdn_drake.checks import Checked, at_least, check_seed, non_negative
from sdn_drake.config import config_to_dict
from sdn_drake.demonstrations import Demonstrations
from sdn_drake.diagrams.pendulum import (PendulumClosedLoop, evaluate_closed_loop,
                                         record_demonstrations)
from sdn_drake.evaluation import best_mode_matching, gain_relative_errors, mode_agreement
from sdn_drake.features import StateEncoderSpec
from sdn_drake.models.experts import MixtureOfExpertsConfig
from sdn_drake.models.io import package_version
from sdn_drake.models.training import BaselineConfig, SdnConfig
from sdn_drake.pendulum import GYM_PENDULUM, state_grid
from sdn_drake.policy import Policy
from sdn_drake.systems import PendulumEnergyTeacher, SdnController, controller_for
from sdn_drake.systems.teacher import MODE_COLOURS, MODE_NAMES, EnergyTeacherGains, teacher_mode
from sdn_drake.tasks import reports
from sdn_drake.viz import figures
from sdn_drake.tasks.common import provenance
from sdn_drake.tasks.execution import ExecutionConfig, call
from sdn_drake.tasks.run import Run, TrainingJob
from sdn_drake.tasks.stability import analyse_and_write, stability_summary
from sdn_drake.viz import ModeMap, write_pendulum_gif, write_pendulum_replay

BASELINES = {"fc": "regressor", "mdn": "mdn"}     # name in the report: model trained


def pendulum_sdn_config(**overrides) -> SdnConfig:
    """The pendulum SDN's training settings: 120 epochs of batch 1024 at learning rate 0.03.

    On the 10,000 demonstration pairs that is 1,080 Adam steps, about 3 s per restart on one
    core; every restart meets the pendulum targets (mode agreement >= 0.99, gain error < 1 %).
    (300 epochs of batch 256 at 0.01, 11,700 steps and about 21 s, agree 0.3 points better.)
    """
    settings = dict(batch_size=1024, epochs=120, learning_rate=0.03)
    settings.update(overrides)
    return SdnConfig(**settings)


@dataclass
class PendulumPipelineConfig(Checked):
    """Everything the pendulum pipeline does; the same config and seed give the same numbers."""

    seed: int = 0
    num_seeds: int = 10
    num_samples: int = 10_000
    demo_episode_steps: int = 40
    demo_start_speed: float = 6.0       # rad/s
    action_noise: float = 0.05          # N·m, the demonstrator's
    eval_episodes: int = 1000
    restart_eval_episodes: int = 200    # the other restarts: the first this many of them
    stability_episodes: int = 100       # SDN swing-ups checked for sequential composition
    teacher: EnergyTeacherGains = field(default_factory=EnergyTeacherGains)
    encoder: StateEncoderSpec = field(default_factory=StateEncoderSpec)
    sdn: SdnConfig = field(default_factory=pendulum_sdn_config)
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    moe: MixtureOfExpertsConfig = field(default_factory=MixtureOfExpertsConfig)
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)

    def validate(self):
        check_seed(self)
        at_least(self, 1, "num_seeds", "num_samples", "demo_episode_steps", "eval_episodes",
                 "restart_eval_episodes", "stability_episodes")
        non_negative(self, "action_noise", unit="N·m")
        non_negative(self, "demo_start_speed", unit="rad/s")

    def is_smoke_test(self) -> bool:
        """Whether these settings train on fewer pairs or for fewer epochs than the defaults,
        below which the report says its numbers are a smoke test, not an identification."""
        default = PendulumPipelineConfig()
        return (self.num_samples < default.num_samples
                or self.sdn.epochs < default.sdn.epochs)

    @classmethod
    def quick(cls, **overrides) -> "PendulumPipelineConfig":
        """Small settings for CI and tests (a minute or two on 2 cores). They exercise every
        stage but do not identify the laws: read their numbers as a smoke test only."""
        settings = dict(num_seeds=2, num_samples=2000, eval_episodes=20, stability_episodes=5,
                        sdn=SdnConfig(epochs=40), baseline=BaselineConfig(epochs=40),
                        moe=MixtureOfExpertsConfig(iterations=50))
        settings.update(overrides)
        return cls(**settings)


@dataclass
class ControllerScore:
    """Mean and standard deviation over episodes of the mean per-step reward."""

    mean_reward: float
    std_reward: float


@dataclass
class RestartResult:
    """One SDN restart, scored against the teacher (evaluation only)."""

    seed: int
    mean_reward: float
    mode_agreement: float
    gain_rel_error: float
    training_nll: float
    training_seconds: float
    matching: dict[str, str]
    chosen: bool


@dataclass
class MixtureRestartResult:
    """One restart of the mixture of experts (EM), scored against the teacher (evaluation
    only)."""

    seed: int
    mode_agreement: float
    gain_rel_error: float
    training_nll: float
    training_seconds: float
    iterations: int
    converged: bool
    chosen: bool


@dataclass
class LearnedLaw:
    """One learned mode of the chosen SDN beside the teacher mode it matches."""

    mode: int
    teacher_mode: str | None
    kp: float
    kd: float
    noise: float
    teacher_kp: float | None
    teacher_kd: float | None
    teacher_noise: float | None


@dataclass
class PendulumResult:
    """What the pipeline measured: ``metrics.json`` is ``asdict`` of this."""

    checkpoint: str
    chosen_seed: int
    controllers: dict[str, ControllerScore]
    sdn_seeds: list[RestartResult]
    moe_seeds: list[MixtureRestartResult]
    sdn_vs_moe: dict
    learned_modes: list[LearnedLaw]
    targets: dict
    demonstrations: dict
    stability: dict
    config: dict
    timings: dict
    provenance: dict


# --------------------------------------------------------------------------- worker jobs
TRAINING_JOB = TrainingJob(family=GYM_PENDULUM.law_family(), models=tuple(BASELINES.items()))


def _evaluate_job(name: str, controller_source, initial_states: np.ndarray,
                  teacher: EnergyTeacherGains):
    """Mean per-step reward of every episode of one controller in Drake closed loop."""
    controller = (PendulumEnergyTeacher(teacher) if controller_source == "teacher"
                  else controller_for(controller_source))
    return name, evaluate_closed_loop(controller, initial_states)


def _stability_job(checkpoint: str, out_dir: str, config: PendulumPipelineConfig):
    """The chosen SDN's stability analysis, written into ``out_dir``."""
    return "stability", analyse_and_write(
        Policy(checkpoint), Path(out_dir), "sdn.npz",
        teacher_gains=(config.teacher.balance_kp, config.teacher.balance_kd),
        config=PendulumAnalysisConfig(swing_up_episodes=config.stability_episodes,
                                      seed=config.seed), progress=False)


# --------------------------------------------------------------------------- stages
def record_stage(config: PendulumPipelineConfig, path: Path, progress: bool) -> Demonstrations:
    """The teacher's demonstrations, recorded in Drake and saved to ``path``."""
    spec = GYM_PENDULUM
    teacher = PendulumEnergyTeacher(config.teacher, spec, config.action_noise)
    demos = record_demonstrations(
        teacher, config.num_samples, config.seed, spec, config.demo_start_speed,
        config.demo_episode_steps, progress="demonstrations" if progress else None,
        metadata={"plant": asdict(spec), "teacher": asdict(config.teacher),
                  "action_noise": config.action_noise, "seed": config.seed,
                  "episode_steps": config.demo_episode_steps,
                  "start_speed_range": config.demo_start_speed,
                  "package_version": package_version()})
    demos.save(path)
    return demos


def train_stage(run: Run, config: PendulumPipelineConfig,
                demo_path: Path) -> tuple[dict, dict]:
    """SDN restarts (seeds seed, seed + 1, ...), the baselines, and as many restarts of the
    mixture of experts (same seeds), as ``config.execution`` says. Returns (SDN histories by
    seed, mixture-of-experts histories by seed)."""
    histories = run.train(TRAINING_JOB, config, demo_path, restarts=("sdn", "moe"),
                          baselines=tuple(BASELINES))
    return ({seed: h for (kind, seed), h in histories.items() if kind == "sdn"},
            {seed: h for (kind, seed), h in histories.items() if kind == "moe"})


def choose_restart(histories: dict[int, dict]) -> int:
    """The restart (SDN or mixture of experts) with the lowest marginal NLL on the
    demonstrations (no labels)."""
    return min(histories, key=lambda seed: histories[seed]["final_nll"])


def restart_episodes(config: PendulumPipelineConfig) -> int:
    """How many of the evaluation episodes every restart is scored on."""
    return min(config.restart_eval_episodes, config.eval_episodes)


def evaluate_stage(run: Run, config: PendulumPipelineConfig, seeds: list[int],
                   chosen_seed: int) -> tuple[dict[str, np.ndarray], dict]:
    """Per-episode rewards in Drake closed loop, from the same initial states: the teacher,
    the baselines, the chosen mixture of experts (``moe.npz``) and the chosen restart over all
    ``eval_episodes``, the other restarts over the first :func:`restart_episodes`. The chosen
    SDN's stability analysis runs in the same worker pool (written to ``stability/``).
    Returns (rewards, stability analysis)."""
    checkpoints = run.work / "checkpoints"
    initial_states = GYM_PENDULUM.sample_initial_states(config.eval_episodes,
                                                        config.seed + 10_000)
    sources = {"teacher": "teacher", **{kind: str(checkpoints / f"{kind}.npz")
                                        for kind in (*BASELINES, "moe")}}
    sources.update({f"sdn_seed{s}": str(checkpoints / f"sdn_seed{s}.npz") for s in seeds})
    # The longest job first, so that the pool stays busy to the end.
    jobs = [(_stability_job, sources[f"sdn_seed{chosen_seed}"], str(run.work / "stability"),
             config)]
    for name, source in sources.items():
        restart = name.startswith("sdn_seed") and name != f"sdn_seed{chosen_seed}"
        states = initial_states[:restart_episodes(config)] if restart else initial_states
        jobs.append((_evaluate_job, name, source, states, config.teacher))
    results = dict(run.jobs(call, jobs, "closed-loop evaluation"))
    stability = results.pop("stability")
    return results, stability


def identification(config: PendulumPipelineConfig, demos: Demonstrations, path: Path):
    """(mode agreement, largest gain error, matching learned -> teacher mode) of the
    switch-then-law checkpoint at ``path`` against the teacher (evaluation only)."""
    policy = Policy(path)
    predicted = policy.mode(demos.states)
    matching = best_mode_matching(predicted, demos.teacher_mode, policy.num_modes, 3)
    errors = gain_relative_errors(GYM_PENDULUM.law_family(), policy.mode_table,
                                  config.teacher.mode_parameters(config.action_noise), matching)
    return (mode_agreement(predicted, demos.teacher_mode, policy.num_modes, 3),
            max(errors.values()), matching)


def score_restarts(config: PendulumPipelineConfig, demos: Demonstrations, checkpoints: Path,
                   histories: dict, rewards: dict, chosen_seed: int) -> list[RestartResult]:
    """Mode agreement and gain error of every restart against the teacher (evaluation only)."""
    episodes = restart_episodes(config)
    rows = []
    for seed in histories:
        agreement, gain_error, matching = identification(config, demos,
                                                         checkpoints / f"sdn_seed{seed}.npz")
        rows.append(RestartResult(
            seed=seed, mean_reward=float(rewards[f"sdn_seed{seed}"][:episodes].mean()),
            mode_agreement=agreement, gain_rel_error=gain_error,
            training_nll=histories[seed]["final_nll"],
            training_seconds=histories[seed]["seconds"],
            matching={str(k): MODE_NAMES[v] for k, v in matching.items()},
            chosen=seed == chosen_seed))
    return rows


def score_mixture_restarts(config: PendulumPipelineConfig, demos: Demonstrations,
                           checkpoints: Path, histories: dict,
                           chosen_seed: int) -> list[MixtureRestartResult]:
    """Mode agreement and gain error of every mixture-of-experts restart (evaluation only)."""
    rows = []
    for seed, history in histories.items():
        agreement, gain_error, _ = identification(config, demos,
                                                  checkpoints / f"moe_seed{seed}.npz")
        rows.append(MixtureRestartResult(
            seed=seed, mode_agreement=agreement, gain_rel_error=gain_error,
            training_nll=history["final_nll"], training_seconds=history["seconds"],
            iterations=history["iterations"], converged=history["converged"],
            chosen=seed == chosen_seed))
    return rows


def sdn_versus_mixture(controllers: dict, rows: list[RestartResult],
                       moe_rows: list[MixtureRestartResult]) -> dict:
    """The SDN beside the mixture of experts: mean fit seconds per restart, and the chosen
    restarts' mode agreement, largest gain error and closed-loop reward; with the issue's
    requirement that the SDN fit at least as fast and agree at least as well."""
    def summary(restarts, key):
        chosen = next(r for r in restarts if r.chosen)
        return {"seconds_per_restart": float(np.mean([r.training_seconds for r in restarts])),
                "mode_agreement": chosen.mode_agreement,
                "gain_rel_error": chosen.gain_rel_error,
                "mean_reward": controllers[key].mean_reward}
    sdn, moe = summary(rows, "sdn"), summary(moe_rows, "moe")
    return {"sdn": sdn, "moe": moe,
            "sdn_fits_at_least_as_fast": sdn["seconds_per_restart"]
            <= moe["seconds_per_restart"],
            "sdn_agrees_at_least_as_well": sdn["mode_agreement"] >= moe["mode_agreement"]}


def learned_laws(policy: Policy, matching: dict[str, str], config: PendulumPipelineConfig):
    """The chosen SDN's laws beside the teacher's (by the label matching)."""
    family = GYM_PENDULUM.law_family()
    teacher_table = config.teacher.mode_parameters(config.action_noise)
    rows = []
    for k in range(policy.num_modes):
        p = policy.parameters(k)
        name = matching.get(str(k))
        t = family.unpack(teacher_table[MODE_NAMES.index(name)]) if name else None
        rows.append(LearnedLaw(
            mode=k, teacher_mode=name, kp=float(p["kp"][0]), kd=float(p["kd"][0]),
            noise=float(np.exp(p["log_noise"][0])),
            teacher_kp=None if t is None else float(t["kp"][0]),
            teacher_kd=None if t is None else float(t["kd"][0]),
            teacher_noise=None if t is None else float(np.exp(t["log_noise"][0]))))
    return rows


def targets(controllers: dict, rows: list[RestartResult], teacher_restart_reward: float) -> dict:
    """The pendulum issue's targets, measured. A restart's reward is compared with the
    teacher's over the same episodes (``teacher_restart_reward``)."""
    within = [abs(r.mean_reward - teacher_restart_reward) <= 0.03 * abs(teacher_restart_reward)
              for r in rows]
    good = [w and r.mode_agreement >= 0.95 and r.gain_rel_error <= 0.10
            for w, r in zip(within, rows)]
    return {"teacher_at_least_paper": controllers["teacher"].mean_reward
            >= reports.PAPER_TABLE_1["teacher"][0],
            "teacher_restart_reward": teacher_restart_reward,
            "seeds_meeting_all": int(sum(good)), "seeds_total": len(rows),
            "seeds_within_3pct_reward": int(sum(within)),
            "chosen_sdn_beats_fc": controllers["sdn"].mean_reward
            > controllers["fc"].mean_reward}


def demonstration_summary(demos: Demonstrations) -> dict:
    limit = GYM_PENDULUM.torque_limit
    modes = demos.teacher_mode
    return {"samples": len(demos), "episodes": demos.num_episodes,
            "mode_fractions": {MODE_NAMES[k]: float(np.mean(modes == k)) for k in range(3)},
            "saturated_fraction": {MODE_NAMES[k]: float(np.mean(np.abs(demos.actions[modes == k])
                                                                >= limit - 1e-9))
                                   for k in range(3)}}


def figures_stage(work: Path, policy: Policy, chosen: RestartResult, histories: dict,
                  config: PendulumPipelineConfig) -> float:
    """Figure 1, training curves and mode usage; returns the grid mode agreement."""
    spec = GYM_PENDULUM
    family = spec.law_family()
    theta_up, theta_dot, grid = state_grid()
    t_modes = teacher_mode(grid, config.teacher, spec)
    laws = [family.unpack(row) for row in config.teacher.mode_parameters(config.action_noise)]
    t_torque = np.choose(t_modes, [family.action(law, grid[:, :1], grid[:, 1:])[:, 0]
                                   for law in laws])
    mapping = {int(k): MODE_NAMES.index(v) for k, v in chosen.matching.items()}
    s_modes_as_teacher = np.vectorize(lambda m: mapping.get(int(m), -1))(policy.mode(grid))
    figures.controller_response_figure(
        work / "controller_response.png", (theta_up, theta_dot),
        figures.ControllerResponse(t_torque, t_modes),
        figures.ControllerResponse(policy.action(grid)[:, 0], s_modes_as_teacher),
        spec.torque_limit)
    figures.training_curves_figure(work / "training_curves.png", histories, chosen.seed)
    labels = [f"mode {k} ({chosen.matching.get(str(k), '?')})" for k in range(policy.num_modes)]
    figures.mode_usage_figure(work / "mode_usage.png", histories[chosen.seed]["mode_usage"],
                              labels, [mapping.get(k, k) for k in range(policy.num_modes)])
    return float(np.mean(s_modes_as_teacher == t_modes))


def media_stage(work: Path, policy: Policy, chosen: RestartResult,
                config: PendulumPipelineConfig) -> list[tuple[str, str]]:
    """The Meshcat replay (teacher and SDN side by side from the same two start states, the rods
    coloured by mode, the SDN's modes matched to the teacher's) and the SDN's swing-up GIF over
    its mode map; returns the (file, caption) pairs for report.html."""
    spec = GYM_PENDULUM
    mapping = {int(k): MODE_NAMES.index(v) for k, v in chosen.matching.items()}

    def as_teacher(modes):
        return np.array([mapping.get(int(m), 0) for m in np.atleast_1d(modes)])

    starts = {"A": (0.05, 0.0), "B": (np.pi / 2, -1.0)}     # from hanging; sideways, falling
    loops = {"teacher": PendulumClosedLoop(PendulumEnergyTeacher(config.teacher, spec)),
             "SDN": PendulumClosedLoop(SdnController(policy))}
    episodes, labels = [], []
    for start, x0 in starts.items():
        for name, loop in loops.items():
            rollout = loop.rollout(x0)
            if name == "SDN":
                rollout.modes = as_teacher(rollout.modes)
            episodes.append(rollout)
            labels.append(f"{name} {start}")
    write_pendulum_replay(work / "replay.html", episodes, labels, MODE_NAMES, MODE_COLOURS,
                          spec.torque_limit, title="teacher and SDN from the same starts: "
                          "A from hanging, B sideways and falling")
    theta_up, theta_dot, grid = state_grid()
    mode_map = ModeMap(theta_up, theta_dot,
                       as_teacher(policy.mode(grid)).reshape(len(theta_dot), len(theta_up)))
    swing_up = episodes[1]
    write_pendulum_gif(work / "swing_up.gif", swing_up.times, swing_up.states, swing_up.modes,
                       swing_up.actions, MODE_NAMES, MODE_COLOURS, mode_map, spec.torque_limit,
                       title="SDN swing-up from hanging, over its mode map")
    return [("swing_up.gif", "The SDN swinging up from hanging, beside its path over the SDN's "
             "mode map (colours: the matched teacher modes)"),
            ("replay.html", "Meshcat replay: teacher and SDN from the same two start states")]


FIGURES = [("controller_response.png", "Figure 1: torques and mode regions"),
           ("training_curves.png", "Training curves of every restart"),
           ("mode_usage.png", "Mode usage per epoch of the chosen restart"),
           ("stability/certified_regions.png", "Certified regions over the mode map"),
           ("stability/eigenvalues.png", "Eigenvalues of every mode")]


# --------------------------------------------------------------------------- pipeline
def run_pendulum_pipeline(out, config: PendulumPipelineConfig | None = None,
                          progress: bool = True, force: bool = False,
                          inputs=()) -> PendulumResult:
    """Runs every stage and writes ``out`` (atomically; see :func:`sdn_drake.files.
    atomic_output_dir` for which folders it refuses, ``inputs`` among them: the files the
    command read, such as its ``--config``); returns the result."""
    config = PendulumPipelineConfig() if config is None else config
    with Run(out, config.execution, progress, force, inputs) as run:
        with run.stage("demonstrations"):
            demos = record_stage(config, run.work / "demonstrations.npz", progress)
        histories, moe_histories = train_stage(run, config, run.work / "demonstrations.npz")
        chosen_seed = choose_restart(histories)
        chosen_policy = Policy(run.keep(f"sdn_seed{chosen_seed}.npz"))
        moe_seed = choose_restart(moe_histories)
        run.keep(f"moe_seed{moe_seed}.npz", "checkpoints/moe.npz")
        with run.stage("evaluation_and_stability"):
            rewards, stability = evaluate_stage(run, config, list(histories), chosen_seed)
        rewards["sdn"] = rewards[f"sdn_seed{chosen_seed}"]
        checkpoints = run.work / "checkpoints"
        rows = score_restarts(config, demos, checkpoints, histories, rewards, chosen_seed)
        controllers = {name: ControllerScore(float(rewards[name].mean()),
                                             float(rewards[name].std()))
                       for name in ("teacher", "sdn", "fc", "mdn", "moe")}
        moe_rows = score_mixture_restarts(config, demos, checkpoints, moe_histories, moe_seed)
        chosen_row = next(r for r in rows if r.chosen)
        grid_agreement = figures_stage(run.work, chosen_policy, chosen_row, histories, config)
        with run.stage("media"):
            media = media_stage(run.work, chosen_policy, chosen_row, config)
        result = PendulumResult(
            checkpoint="sdn.npz", chosen_seed=chosen_seed, controllers=controllers,
            sdn_seeds=rows, moe_seeds=moe_rows,
            sdn_vs_moe=sdn_versus_mixture(controllers, rows, moe_rows),
            learned_modes=learned_laws(chosen_policy, chosen_row.matching, config),
            targets=targets(controllers, rows,
                            float(rewards["teacher"][:restart_episodes(config)].mean())),
            demonstrations=demonstration_summary(demos),
            stability={**stability_summary(stability), "grid_mode_agreement": grid_agreement},
            config=config_to_dict(config), timings=run.timings, provenance=provenance())
        run.finish(result, lambda: reports.pendulum_report(result, config), FIGURES,
                   animations=[m for m in media if m[0].endswith(".gif")],
                   replays=[m for m in media if m[0].endswith(".html")])
    return result


def summary_line(result: PendulumResult) -> str:
    """What ``sdn-drake pendulum`` prints when it is done."""
    return "mean per-step reward: " + ", ".join(
        f"{k} {v.mean_reward:.3f}" for k, v in result.controllers.items())
