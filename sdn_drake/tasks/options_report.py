"""What ``sdn-drake options`` writes besides metrics.json: the learning curves, the Meshcat
replay of the learned scheduler, report.md (from a template) and report.html."""

from pathlib import Path
from string import Template

import numpy as np
from matplotlib import colormaps
from matplotlib.figure import Figure

from sdn_drake.gym.learners import TARGET_FRACTION
from sdn_drake.tasks.reports import markdown_table

ROLE_NAMES = {"scheduler": "options scheduler", "raw": "raw-action learner"}
ROLE_COLOURS = {"scheduler": "#1b9e77", "raw": "#d95f02"}
FIXED_NAMES = {"zero_shot": "the checkpoint's own switch (zero-shot)",
               "planner": "planner (goal modes in the requested order)"}
FIXED_COLOURS = {"zero_shot": "#7570b3", "planner": "#444444"}


def option_names(policy) -> list[str]:
    """One name per mode: its learned law's parameters (gains, or the goal's first joints)."""
    names = []
    for k in range(policy.num_modes):
        p = policy.parameters(k)
        if "reference" in policy.family.learned and policy.num_joints > 2:
            names.append(f"mode {k}: goal [" + ", ".join(f"{x:.2f}" for x in p["reference"][:3])
                         + ", ...]")
        else:
            names.append(f"mode {k}: kp {p['kp'][0]:.2f}, kd {p['kd'][0]:.2f}")
    return names


def write_figures(out: Path, metrics: dict):
    """learning_curves.png: mean evaluation return against environment steps and against
    control periods, every seed thin, the seeds' mean thick; the fixed methods and the target
    level as horizontal lines."""
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    comparison = metrics["comparison"]
    for ax, unit, label in zip(fig.subplots(1, 2), ("steps", "periods"),
                               ("environment steps (decisions)", "control periods (0.05 s)")):
        for role, results in metrics["learners"].items():
            colour = ROLE_COLOURS[role]
            for r in results:
                ax.plot([p[unit] for p in r["curve"]], [p["return"] for p in r["curve"]],
                        color=colour, alpha=0.35, lw=1)
            mean = comparison["mean_curves"][role]
            algorithm = results[0]["algorithm"].upper()
            ax.plot([p[unit] for p in mean], [p["return"] for p in mean], color=colour, lw=2.2,
                    label=f"{ROLE_NAMES[role]} ({algorithm}, {len(results)} seed"
                    + ("s)" if len(results) > 1 else ")"))
        for name, scores in metrics["fixed"].items():
            ax.axhline(scores["mean"], color=FIXED_COLOURS[name], ls="--", lw=1.2,
                       label=FIXED_NAMES[name])
        ax.axhline(comparison["level"], color="black", ls=":", lw=1,
                   label=f"target: {TARGET_FRACTION:.0%} of the best "
                   f"({comparison['level']:.1f})")
        ax.set_xscale("log")
        ax.set_xlabel(label + " (log)")
        ax.set_ylabel("mean evaluation return")
        ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.suptitle(f"{metrics['task']}: return on the {len(metrics['fixed']['zero_shot']['returns'])}"
                 " evaluation episodes while learning")
    fig.savefig(out / "learning_curves.png", dpi=110)


def write_replay(path: Path, policy, task, episode: dict):
    """replay.html: the learned scheduler's recorded evaluation episode, the active option
    shown (the pendulum's rod coloured by it; the arm's marker at its goal)."""
    from sdn_drake.diagrams.pendulum import Rollout
    from sdn_drake.viz.replay import write_arm_replay, write_pendulum_replay
    options = episode["options"]
    title = f"options scheduler, one evaluation episode (return {episode['return']:.1f})"
    if task.name == "pendulum":
        colours = [colormaps["tab10"](k)[:3] for k in range(policy.num_modes)]
        rollout = Rollout(episode["times"], episode["states"], episode["actuation"][:, 0],
                          options)
        write_pendulum_replay(path, [rollout], ["options scheduler"], option_names(policy),
                              colours, torque_limit=task.torque_limit, title=title)
    else:
        goals = np.array([policy.parameters(k)["reference"] for k in range(policy.num_modes)])
        write_arm_replay(path, episode["times"], episode["states"][:, :8], goals, options,
                         title=title + "; marker: the active option's goal")


REPORT = Template("""# Options: the identified modes re-used on a new task ($task)

Checkpoint: `$checkpoint` ($num_modes modes). Task: $task_text
Every method is scored on the same $episodes evaluation episodes (mean return ± standard
deviation over them); gymnasium's `check_env` passed on both action spaces ($check_env).

## Methods on the evaluation episodes

$methods_table

The options: $options_text

## The target

The best mean return any method found is $best; the level is $fraction of it, $level. Where the
seed-averaged curves first reach it: the options scheduler's $scheduler_reach; the
raw-action learner's $raw_reach (its best: $raw_best).

$verdict_table

## Learning curves

![learning curves](learning_curves.png)

The Meshcat replay (`replay.html`) shows the options scheduler (seed $first_seed) on
evaluation episode $replay_episode (the one the zero-shot switch did worst on), return
$replay_return, the active option shown.

$footer""")


def _reach_text(reach: dict) -> str:
    if reach["steps"] is None:
        return "never, within its budget"
    return f"after {reach['steps']} environment steps ({reach['periods']} control periods)"


def _task_text(metrics: dict) -> str:
    task = metrics["config"]["task"]
    if metrics["task"] == "pendulum":
        return (f"swing up and hold upright with a {task['torque_limit']} N·m motor (the "
                f"demonstrations had 2 N·m); reward (1 + cos θ_up) / 2 per 0.05 s control "
                f"period, {task['episode_steps']} periods per episode (return at most "
                f"{task['episode_steps']}).")
    return (f"visit the components in the order {task['order']} (the demonstrations toured "
            f"0, 1, 2, 3, 4); reward +1 per component reached in that order (tool within "
            f"{task['reach_tolerance']} m of its hover point), episodes of "
            f"{task['episode_seconds']} s (return at most {len(task['order'])}).")


def report(metrics: dict, policy) -> str:
    """report.md of an options run."""
    from sdn_drake.tasks.reports import footer
    comparison, config = metrics["comparison"], metrics["config"]
    rows = []
    for role, results in metrics["learners"].items():
        finals = [r["curve"][-1]["return"] for r in results]
        learner = config[role]
        rows.append([f"{ROLE_NAMES[role]}, {results[0]['algorithm'].upper()}",
                     f"{np.mean(finals):.2f} ± {np.std(finals):.2f} (seeds)",
                     f"{max(p['return'] for p in comparison['mean_curves'][role]):.2f}",
                     f"{learner['steps']} steps"
                     + (f", hold {learner['hold']}" if role == "scheduler" else "")])
    for name, scores in metrics["fixed"].items():
        rows.append([FIXED_NAMES[name], f"{scores['mean']:.2f} ± {scores['std']:.2f}",
                     "–", "none"])
    methods = markdown_table(["method", "return after training", "best seed-mean curve point",
                              "budget"], rows)
    verdicts = markdown_table(["counted in", "verdict"],
                              [[unit, text] for unit, text in comparison["verdict"].items()])
    names = option_names(policy)
    options_text = "; ".join(names) + "."
    if "planner" in metrics["fixed"]:
        options_text += (" Component → mode (nearest learned goal): "
                         + ", ".join(f"{c} → {m}" for c, m in
                                     enumerate(metrics["fixed"]["planner"]["goal_modes"])) + ".")
    return REPORT.substitute(
        task=metrics["task"], checkpoint=metrics["checkpoint"], num_modes=policy.num_modes,
        task_text=_task_text(metrics), episodes=config["evaluation_episodes"],
        check_env=", ".join(metrics["check_env"]), methods_table=methods,
        options_text=options_text, best=f"{comparison['best_return']:.2f}",
        level=f"{comparison['level']:.2f}", fraction=f"{TARGET_FRACTION:.0%}",
        scheduler_reach=_reach_text(comparison["reach"]["scheduler"]),
        raw_reach=_reach_text(comparison["reach"]["raw"]),
        raw_best=f"{comparison['raw_best']:.2f}", verdict_table=verdicts,
        first_seed=config["seed"], replay_episode=metrics["replay"]["episode"],
        replay_return=f"{metrics['replay']['return']:.2f}",
        footer=footer(metrics))


REPLAYS = [("replay.html", "The options scheduler on one evaluation episode, the active option "
            "shown")]
