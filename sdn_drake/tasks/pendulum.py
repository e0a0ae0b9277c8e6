"""The pendulum pipeline: record the teacher, identify it with SDNs, compare in closed loop.

``run_pendulum_pipeline(out, config)`` is what ``sdn-drake pendulum`` and ``make demo`` run. It
writes into ``out`` (atomically): demonstrations, checkpoints, ``metrics.json``, ``report.md``
and figures. Training code and Drake code meet only through files (demonstrations, checkpoints).
"""

from __future__ import annotations

import dataclasses
import json
import platform
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sdn_drake.demonstrations import Demonstrations
from sdn_drake.evaluation import best_mode_matching, gain_relative_errors, mode_agreement
from sdn_drake.models.training import BaselineConfig, SdnConfig
from sdn_drake.pendulum import GYM_PENDULUM
from sdn_drake.policy import Policy
from sdn_drake.systems.teacher import MODE_NAMES, EnergyTeacherGains, teacher_mode
from sdn_drake.tasks.common import atomic_output_dir, default_workers, worker_pool, write_json

PAPER_TABLE_1 = {"teacher": (-0.812, 0.514), "sdn": (-0.857, 0.621), "fc": (-0.850, 0.538)}


@dataclass
class PendulumPipelineConfig:
    """Everything the pendulum pipeline does; the same config and seed give the same numbers."""

    seed: int = 0
    num_seeds: int = 10
    num_samples: int = 10_000
    demo_episode_steps: int = 40
    demo_start_speed: float = 6.0       # rad/s
    action_noise: float = 0.05          # N·m, the demonstrator's
    eval_episodes: int = 1000
    stability_episodes: int = 100       # SDN swing-ups checked for sequential composition
    teacher: EnergyTeacherGains = field(default_factory=EnergyTeacherGains)
    sdn: SdnConfig = field(default_factory=SdnConfig)
    baseline: BaselineConfig = field(default_factory=BaselineConfig)
    workers: int = field(default_factory=default_workers)

    def __post_init__(self):
        for name in ("num_seeds", "num_samples", "demo_episode_steps", "eval_episodes",
                     "stability_episodes", "workers"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.action_noise < 0 or self.demo_start_speed < 0:
            raise ValueError("action_noise and demo_start_speed must be >= 0")

    @classmethod
    def quick(cls, **overrides) -> "PendulumPipelineConfig":
        """Small settings for CI and tests (a minute or two on 2 cores)."""
        settings = dict(num_seeds=2, num_samples=2000, eval_episodes=20, stability_episodes=5,
                        sdn=SdnConfig(epochs=40), baseline=BaselineConfig(epochs=40))
        settings.update(overrides)
        return cls(**settings)

    def to_json(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self)))


# --------------------------------------------------------------------------- worker jobs
def _train_job(kind: str, demo_path: str, seed: int, config_json: dict, out_path: str):
    """Trains one model from the demonstrations file and saves its checkpoint."""
    from sdn_drake.models.io import save_model
    from sdn_drake.models.training import (sdn_training_nll, train_fc, train_mdn, train_sdn)

    demos = Demonstrations.load(demo_path)
    family = GYM_PENDULUM.law_family()
    if kind == "sdn":
        config = SdnConfig(**config_json)
        model, history = train_sdn(demos.states, demos.actions, family, config, seed)
        history["final_nll"] = sdn_training_nll(model, demos.states, demos.actions)
    else:
        config = BaselineConfig(**config_json)
        trainer = train_fc if kind == "fc" else train_mdn
        model, history = trainer(demos.states, demos.actions, family, config, seed)
    save_model(model, out_path, family, {"seed": seed, "config": config.to_json(),
                                         "seconds": history["seconds"]})
    return kind, seed, history


def _evaluate_job(name: str, controller_source, initial_states: np.ndarray, teacher_json: dict):
    """Mean per-step reward of every episode of one controller in Drake closed loop."""
    from sdn_drake.diagrams.pendulum import evaluate_closed_loop
    from sdn_drake.systems import PendulumEnergyTeacher, controller_for

    if controller_source == "teacher":
        controller = PendulumEnergyTeacher(EnergyTeacherGains(**teacher_json))
    else:
        controller = controller_for(controller_source)
    return name, evaluate_closed_loop(controller, initial_states)


# --------------------------------------------------------------------------- pipeline
def run_pendulum_pipeline(out, config: PendulumPipelineConfig = PendulumPipelineConfig(),
                          progress: bool = True) -> dict:
    """Runs everything and writes ``out``; returns the metrics dict."""
    from sdn_drake.diagrams.pendulum import record_demonstrations
    from sdn_drake.models.io import package_version
    from sdn_drake.systems import PendulumEnergyTeacher

    out = Path(out)
    spec = GYM_PENDULUM
    family = spec.law_family()
    started = time.perf_counter()
    timings = {}
    with atomic_output_dir(out) as work:
        # 1. Demonstrations from the teacher in Drake.
        t0 = time.perf_counter()
        teacher = PendulumEnergyTeacher(config.teacher, spec, config.action_noise)
        states, actions, modes, times, episodes = record_demonstrations(
            teacher, config.num_samples, config.seed, spec, config.demo_start_speed,
            config.demo_episode_steps, progress="demonstrations" if progress else None)
        demos = Demonstrations(states, actions, modes, times, episodes, metadata={
            "plant": dataclasses.asdict(spec), "teacher": dataclasses.asdict(config.teacher),
            "action_noise": config.action_noise, "seed": config.seed,
            "episode_steps": config.demo_episode_steps,
            "start_speed_range": config.demo_start_speed,
            "package_version": package_version()})
        demo_path = work / "demonstrations.npz"
        demos.save(demo_path)
        timings["demonstrations_s"] = time.perf_counter() - t0

        # 2. Training: SDN restarts and the baselines, in parallel processes.
        t0 = time.perf_counter()
        ckpt_dir = work / "checkpoints"
        ckpt_dir.mkdir()
        sdn_seeds = [config.seed + i for i in range(config.num_seeds)]
        jobs = [("sdn", s, config.sdn.to_json(), ckpt_dir / f"sdn_seed{s}.npz") for s in sdn_seeds]
        jobs += [(k, config.seed, config.baseline.to_json(), ckpt_dir / f"{k}.npz")
                 for k in ("fc", "mdn")]
        histories, baseline_histories = {}, {}
        with worker_pool(config.workers) as pool:
            futures = [pool.submit(_train_job, kind, str(demo_path), seed, cfg, str(path))
                       for kind, seed, cfg, path in jobs]
            for fut in tqdm(futures, desc="training", disable=not progress):
                kind, seed, history = fut.result()
                (histories if kind == "sdn" else baseline_histories)[
                    seed if kind == "sdn" else kind] = history
        timings["training_s"] = time.perf_counter() - t0

        # 3. Choose the SDN restart by training likelihood alone (no labels).
        chosen_seed = min(sdn_seeds, key=lambda s: histories[s]["final_nll"])
        shutil.copy(ckpt_dir / f"sdn_seed{chosen_seed}.npz", work / "sdn.npz")

        # 4. Closed-loop evaluation in Drake on the same initial states.
        t0 = time.perf_counter()
        initial_states = spec.sample_initial_states(config.eval_episodes, config.seed + 10_000)
        sources = {"teacher": "teacher", "fc": str(ckpt_dir / "fc.npz"),
                   "mdn": str(ckpt_dir / "mdn.npz")}
        sources.update({f"sdn_seed{s}": str(ckpt_dir / f"sdn_seed{s}.npz") for s in sdn_seeds})
        rewards = {}
        teacher_json = dataclasses.asdict(config.teacher)
        with worker_pool(config.workers) as pool:
            futures = [pool.submit(_evaluate_job, name, src, initial_states, teacher_json)
                       for name, src in sources.items()]
            for fut in tqdm(futures, desc="closed-loop evaluation", disable=not progress):
                name, r = fut.result()
                rewards[name] = r
        rewards["sdn"] = rewards[f"sdn_seed{chosen_seed}"]
        timings["evaluation_s"] = time.perf_counter() - t0

        # 5. Identification metrics against the teacher (evaluation only).
        teacher_table = config.teacher.mode_parameters(config.action_noise)
        seed_rows = []
        for s in sdn_seeds:
            policy = Policy(ckpt_dir / f"sdn_seed{s}.npz")
            predicted = policy.mode(demos.states)
            matching = best_mode_matching(predicted, demos.teacher_mode, policy.num_modes, 3)
            errors = gain_relative_errors(family, policy.mode_table, teacher_table, matching)
            seed_rows.append({
                "seed": s, "mean_reward": float(rewards[f"sdn_seed{s}"].mean()),
                "mode_agreement": mode_agreement(predicted, demos.teacher_mode,
                                                 policy.num_modes, 3),
                "gain_rel_error": max(errors.values()),
                "training_nll": histories[s]["final_nll"],
                "training_seconds": histories[s]["seconds"],
                "matching": {str(k): MODE_NAMES[v] for k, v in matching.items()},
                "chosen": s == chosen_seed})

        teacher_mean = float(rewards["teacher"].mean())
        controllers = {name: {"mean_reward": float(rewards[name].mean()),
                              "std_reward": float(rewards[name].std())}
                       for name in ("teacher", "sdn", "fc", "mdn")}
        within = [abs(r["mean_reward"] - teacher_mean) <= 0.03 * abs(teacher_mean)
                  for r in seed_rows]
        good = [w and r["mode_agreement"] >= 0.95 and r["gain_rel_error"] <= 0.10
                for w, r in zip(within, seed_rows)]
        chosen_policy = Policy(work / "sdn.npz")
        chosen_row = next(r for r in seed_rows if r["chosen"])
        metrics = {
            "checkpoint": "sdn.npz",
            "chosen_seed": chosen_seed,
            "controllers": controllers,
            "sdn_seeds": seed_rows,
            "learned_modes": _mode_rows(chosen_policy, chosen_row["matching"], teacher_table,
                                        family),
            "targets": {
                "teacher_at_least_paper": teacher_mean >= PAPER_TABLE_1["teacher"][0],
                "seeds_meeting_all": int(sum(good)),
                "seeds_total": len(seed_rows),
                "seeds_within_3pct_reward": int(sum(within)),
                "chosen_sdn_beats_fc": controllers["sdn"]["mean_reward"]
                > controllers["fc"]["mean_reward"]},
            "demonstrations": {"samples": len(demos), "episodes": int(demos.episode.max() + 1),
                               "mode_fractions": {MODE_NAMES[k]: float(np.mean(modes == k))
                                                  for k in range(3)},
                               "saturated_fraction": {
                                   MODE_NAMES[k]: float(np.mean(np.abs(actions[modes == k])
                                                                >= spec.torque_limit - 1e-9))
                                   for k in range(3)}},
            "config": config.to_json(),
            "timings": timings,
            "machine": {"python": platform.python_version(), "processor": platform.machine()},
        }

        # 6. Per-mode stability of the chosen SDN with Drake's tools (sdn-drake analyse).
        t0 = time.perf_counter()
        from sdn_drake.analysis.pendulum import analyse_pendulum_checkpoint
        from sdn_drake.analysis.report import write_stability_report

        stability_dir = work / "stability"
        stability_dir.mkdir()
        stability = analyse_pendulum_checkpoint(
            chosen_policy, teacher_gains=(config.teacher.balance_kp, config.teacher.balance_kd),
            swing_up_episodes=config.stability_episodes, seed=config.seed, spec=spec,
            progress=progress)
        stability["checkpoint"] = "sdn.npz"
        write_stability_report(stability, chosen_policy, stability_dir)
        metrics["stability"] = _stability_summary(stability)
        timings["stability_s"] = time.perf_counter() - t0

        # 7. Figures and the report.
        _figures(work, chosen_policy, chosen_row, histories, chosen_seed, config)
        metrics["timings"]["total_s"] = time.perf_counter() - started
        write_json(work / "metrics.json", metrics)
        (work / "report.md").write_text(_report(metrics, config))
    return metrics


def _stability_summary(stability: dict) -> dict:
    """The per-mode verdicts and composition numbers that the report quotes."""
    modes = []
    for m in stability["modes"]:
        modes.append({"mode": m["mode"], "energy": m["energy"]["effect"],
                      "equilibria": {e["name"]: e["verdict"] for e in m["equilibria"]},
                      "certified": None if m["certificate"] is None else {
                          "equilibrium": m["certificate"]["equilibrium"],
                          "area": m["certificate"]["area"],
                          "boundary_converged": m["certificate"]["check"]}})
    return {"modes": modes, "sequential_composition": stability["sequential_composition"],
            "file": "stability/stability.json"}


def _mode_rows(policy: Policy, matching: dict, teacher_table, family) -> list[dict]:
    rows = []
    for k in range(policy.num_modes):
        p = policy.parameters(k)
        teacher_name = matching.get(str(k))
        t = family.unpack(teacher_table[MODE_NAMES.index(teacher_name)]) if teacher_name else None
        rows.append({"mode": k, "teacher_mode": teacher_name,
                     "kp": float(p["kp"][0]), "kd": float(p["kd"][0]),
                     "noise": float(np.exp(p["log_noise"][0])),
                     "teacher_kp": None if t is None else float(t["kp"][0]),
                     "teacher_kd": None if t is None else float(t["kd"][0]),
                     "teacher_noise": None if t is None else float(np.exp(t["log_noise"][0]))})
    return rows


def _figures(work: Path, policy: Policy, chosen_row: dict, histories, chosen_seed, config):
    from sdn_drake.tasks import pendulum_figures as figs

    spec = GYM_PENDULUM
    family = spec.law_family()
    theta_up, theta_dot, grid = figs.state_grid()
    t_modes = teacher_mode(grid, config.teacher, spec)
    table = config.teacher.mode_parameters(config.action_noise)
    laws = [family.unpack(row) for row in table]
    t_torque = np.choose(t_modes, [family.action(law, grid[:, :1], grid[:, 1:])[:, 0]
                                   for law in laws])
    s_modes = policy.mode(grid)
    mapping = {int(k): MODE_NAMES.index(v) for k, v in chosen_row["matching"].items()}
    s_modes_as_teacher = np.vectorize(lambda m: mapping.get(int(m), -1))(s_modes)
    s_torque = policy.action(grid)[:, 0]
    figs.controller_response_figure(work / "controller_response.png", theta_up, theta_dot,
                                    t_torque, t_modes, s_torque, s_modes_as_teacher,
                                    spec.torque_limit)
    figs.training_curves_figure(work / "training_curves.png", histories, chosen_seed)
    labels = [f"mode {k} ({chosen_row['matching'].get(str(k), '?')})"
              for k in range(policy.num_modes)]
    figs.mode_usage_figure(work / "mode_usage.png", histories[chosen_seed]["mode_usage"], labels,
                           [mapping.get(k, k) for k in range(policy.num_modes)])
    agreement_grid = float(np.mean(s_modes_as_teacher == t_modes))
    (work / "figures.json").write_text(json.dumps({"grid_mode_agreement": agreement_grid}) + "\n")


def _report(m: dict, config: PendulumPipelineConfig) -> str:
    c = m["controllers"]
    t = m["targets"]
    lines = ["# Pendulum: hybrid controller identification with a switching density network", "",
             f"Made by `sdn-drake pendulum` (seed {config.seed}, {config.num_seeds} SDN restarts, "
             f"{m['demonstrations']['samples']} demonstration pairs, "
             f"{config.eval_episodes} closed-loop episodes of "
             f"{GYM_PENDULUM.episode_steps} steps per controller).", "",
             "## Table 1: mean per-step reward in Drake closed loop", "",
             "| controller | this run | paper |", "|---|---|---|"]
    names = {"teacher": "hybrid controller (teacher)", "sdn": "SDN PID (chosen by likelihood)",
             "fc": "fully connected", "mdn": "mixture density network"}
    for key, label in names.items():
        paper = PAPER_TABLE_1.get(key)
        paper_text = f"{paper[0]:.3f} ± {paper[1]:.3f}" if paper else "–"
        lines.append(f"| {label} | {c[key]['mean_reward']:.3f} ± {c[key]['std_reward']:.3f} | "
                     f"{paper_text} |")
    gap = (c["sdn"]["mean_reward"] - c["teacher"]["mean_reward"]) / abs(
        c["teacher"]["mean_reward"]) * 100
    lines += ["", f"The chosen SDN is {abs(gap):.1f}% {'worse' if gap < 0 else 'better'} than "
              f"the teacher (paper: 5.5% worse). ± is the standard deviation over episodes.", "",
              "## Learned laws of the chosen SDN beside the teacher's", "",
              "u = kp·wrap(θ − π) + kd·θ̇ (θ from hanging down, so θ − π is the upright error), "
              "then saturated at ±2 N·m; noise is the standard deviation of the demonstrator's "
              "action noise (N·m).", "",
              "| learned mode | matched teacher mode | kp | kd | noise | teacher kp | teacher kd "
              "| teacher noise |", "|---|---|---|---|---|---|---|---|"]
    for r in m["learned_modes"]:
        lines.append(f"| {r['mode']} | {r['teacher_mode']} | {r['kp']:.3f} | {r['kd']:.3f} | "
                     f"{r['noise']:.3f} | {r['teacher_kp']} | {r['teacher_kd']} | "
                     f"{r['teacher_noise']:.3f} |")
    lines += ["", "## Every restart", "",
              "| seed | mean reward | mode agreement | gain error | training NLL | seconds | "
              "chosen |", "|---|---|---|---|---|---|---|"]
    for r in m["sdn_seeds"]:
        lines.append(f"| {r['seed']} | {r['mean_reward']:.3f} | {r['mode_agreement']:.3f} | "
                     f"{r['gain_rel_error']:.3f} | {r['training_nll']:.2f} | "
                     f"{r['training_seconds']:.1f} | {'yes' if r['chosen'] else ''} |")
    lines += ["", "Mode agreement is over the demonstration states after the best permutation of "
              "mode indices; gain error is the largest over matched modes of "
              "‖K_learned − K_teacher‖ / ‖K_teacher‖ with K = [kp, kd]. The teacher's modes are "
              "used for these columns only, never in training or in choosing the restart.", "",
              "## Targets", "",
              f"- teacher at least as good as the paper's (−0.812): "
              f"{'met' if t['teacher_at_least_paper'] else 'NOT met'} "
              f"({c['teacher']['mean_reward']:.3f})",
              f"- restarts within 3% of the teacher's reward, agreement ≥ 95% and gain error ≤ 10%:"
              f" {t['seeds_meeting_all']} of {t['seeds_total']} (target: 9 of 10); within 3% "
              f"reward alone: {t['seeds_within_3pct_reward']}",
              f"- chosen SDN beats the FC baseline: {'yes' if t['chosen_sdn_beats_fc'] else 'no'}",
              "", "## How the problem was set up, and why", "",
              f"- **Teacher.** pump u = +{config.teacher.pump_kd:g} θ̇, spin u = "
              f"−{config.teacher.spin_kd:g} θ̇, balance u = {config.teacher.balance_kp:g} e "
              f"{config.teacher.balance_kd:+g} θ̇, balance used within "
              f"{config.teacher.balance_angle:g} rad of upright *where the balance law does not "
              "saturate*, else pump "
              "below the upright energy and spin above it. The spin gain is small so spin rarely "
              "saturates; balance is never saturated by construction; pump saturates at high "
              "speed but not around every swing's turning points. Every law's gains are visible "
              "in the data (saturated fractions per mode: "
              + ", ".join(f"{k} {v:.0%}" for k, v in
                          m["demonstrations"]["saturated_fraction"].items()) + ").",
              f"- **Demonstrations.** {m['demonstrations']['episodes']} episodes of "
              f"{config.demo_episode_steps} steps from angles uniform on the circle and speeds in "
              f"±{config.demo_start_speed} rad/s, with {config.action_noise} N·m Gaussian action "
              "noise (persistent excitation: 10 s episodes from gymnasium's start states would be "
              "89% balancing at rest, where the data say nothing about the gains). Mode "
              "fractions: " + ", ".join(f"{k} {v:.0%}" for k, v in
                                        m["demonstrations"]["mode_fractions"].items()) + ".",
              "- **Likelihood.** Saturated actions are censored observations "
              "(log Φ((μ − 2)/σ)), so saturated samples keep a gradient.",
              f"- **Switch.** Gumbel-softmax, temperature {config.sdn.temperature.start} → "
              f"{config.sdn.temperature.end} over {config.sdn.epochs} epochs, relaxation "
              f"'{config.sdn.relaxation}' (the soft switch blends the modes' likelihoods, "
              "not their parameters), batch cross-entropy regulariser weight "
              f"{config.sdn.regulariser_weight}.",
              "- **Restart choice.** The restart with the lowest training NLL (hard switch).", "",
              "## Stability of every learned mode (Drake)", "",
              "From `stability/stability.md` (also `sdn-drake analyse sdn.npz --out DIR`): each "
              "mode's law held fixed in closed loop, equilibria by Drake's MathematicalProgram, "
              "`Linearize`, and `RegionOfAttraction` certificates.", "",
              "| mode | matched teacher mode | energy | equilibria | certificate (area rad²/s, "
              "boundary states converging: continuous / 20 Hz) |", "|---|---|---|---|---|"]
    for s_mode, row in zip(m["stability"]["modes"], m["learned_modes"]):
        eq = ", ".join(f"{k}: {v}" for k, v in s_mode["equilibria"].items()) or "none"
        c = s_mode["certified"]
        cert = "–" if c is None else (
            f"{c['equilibrium']}, {c['area']:.2f}, "
            f"{c['boundary_converged']['converged_continuous']:.0%} / "
            f"{c['boundary_converged']['converged_sampled_20hz']:.0%}")
        lines.append(f"| {s_mode['mode']} | {row['teacher_mode']} | {s_mode['energy']} | {eq} | "
                     f"{cert} |")
    sc = m["stability"]["sequential_composition"]
    if sc is None:
        lines += ["", "No mode has a certified upright equilibrium: no balance funnel."]
    else:
        def pct(x):
            return "–" if x is None else f"{x:.0%}"
        lines += ["", f"Sequential composition: {pct(sc['balance_inside_certificate_fraction'])} "
                  "of the grid states where the SDN picks balance lie inside the balance "
                  f"certificate; over {sc['swing_up_episodes']} SDN swing-ups, "
                  f"{pct(sc['entries_inside_certificate_fraction'])} of the "
                  f"{sc['entries_into_balance']} switches into balance land inside it, "
                  f"{pct(sc['entries_reaching_certificate_before_leaving_balance_fraction'])} "
                  "reach it before leaving balance, and "
                  f"{pct(sc['episodes_ending_balanced_fraction'])} of episodes end balanced."]
    lines += ["",
              "## Figures", "",
              "- `controller_response.png`: (a) teacher torque over (θ, θ̇), (b) teacher and SDN "
              "mode regions, (c) SDN torque (the paper's Figure 1).",
              "- `training_curves.png`: NLL, regulariser and temperature per epoch.",
              "- `mode_usage.png`: share of demonstration states per learned mode per epoch.",
              "- `stability/certified_regions.png`, `stability/eigenvalues.png`: certificates "
              "over the SDN's mode map; eigenvalues per mode.", "",
              "## Time", "",
              ", ".join(f"{k.replace('_s', '')} {v:.0f} s" for k, v in m["timings"].items()), ""]
    return "\n".join(lines)
