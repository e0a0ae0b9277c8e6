"""``sdn-drake options TASK --checkpoint CKPT``: the identified modes re-used as options on a
task no demonstration shows, learners side by side on the same evaluation episodes.

Stages: check the checkpoint against the task and both environments with gymnasium's
``check_env``; score the checkpoint's own switch (zero-shot) and, for the inspection, a planner
that applies the goal modes in the requested order; train a stable-baselines3 scheduler over the
options and a raw-action learner, ``num_seeds`` seeds each, as parallel jobs; compare; write
metrics.json, report.md, report.html, the learning curves and a Meshcat replay of the learned
scheduler. Needs the ``rl`` extra (gymnasium, stable-baselines3).
"""

import warnings
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from sdn_drake.checkpoint import CheckpointError
from sdn_drake.checks import SEED_LIMIT, Checked, at_least, require
from sdn_drake.config import config_to_dict
from sdn_drake.gym.learners import BUDGET_RATIO, TARGET_FRACTION, LearnerConfig
from sdn_drake.gym.tasks import InspectionOrderTask, PendulumSwingUpTask
from sdn_drake.systems.learned import as_policy
from sdn_drake.tasks import reports
from sdn_drake.tasks.common import provenance
from sdn_drake.tasks.execution import ExecutionConfig
from sdn_drake.tasks.run import Run



def _learner(algorithm: str, steps: int, evaluate_every: int, hold: int = 1, **settings):
    return field(default_factory=lambda: LearnerConfig(algorithm, steps, evaluate_every, hold,
                                                       **settings))


@dataclass
class OptionsConfig(Checked):
    """Settings of an options run (the task's own settings in ``task``).

    Attributes:
        scheduler: the learner over the options (DQN or PPO; its ``hold`` is the options'
            hold, control periods per decision).
        raw: the raw-action learner (SAC), trained on the same task for ``raw.steps``.
        num_seeds: seeds per learner (seed, seed + 1, ...).
        seed: the first learner seed.
        evaluation_episodes: the shared evaluation episodes every method is scored on.
        execution: how the learner jobs run (one job per learner and seed).
    """

    num_seeds: int = 3
    seed: int = 0
    evaluation_episodes: int = 10
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)

    def validate(self):
        at_least(self, 1, "num_seeds")
        require(self, 0 <= self.seed < SEED_LIMIT, "seed", "in [0, 2^31)")
        at_least(self, 1, "evaluation_episodes")
        require(self, self.scheduler.action == "options", "scheduler",
                "an options learner (algorithm dqn or ppo)")
        require(self, self.raw.algorithm == "sac", "raw", "a raw-action learner (algorithm sac)")


@dataclass
class PendulumOptionsConfig(OptionsConfig):
    """``sdn-drake options pendulum``: swing up with 1.5 N·m (see PendulumSwingUpTask)."""

    name: ClassVar[str] = "pendulum"
    task: PendulumSwingUpTask = field(default_factory=PendulumSwingUpTask)
    # The DQN settings did best of those tried (docs/options.md); SAC reaches its best well
    # inside its budget.
    scheduler: LearnerConfig = _learner("dqn", 3_000, 200, 5, learning_rate=3e-4, gamma=0.99,
                                        exploration_fraction=0.4, target_update_interval=1000)
    raw: LearnerConfig = _learner("sac", 15_000, 1_000)

    @classmethod
    def quick(cls, **overrides) -> "PendulumOptionsConfig":
        """Small settings for CI and tests: one seed, short budgets, two evaluation
        episodes of 2 s."""
        settings = dict(num_seeds=1, evaluation_episodes=2,
                        task=PendulumSwingUpTask(episode_steps=40),
                        scheduler=LearnerConfig("dqn", 300, 150, 5),
                        raw=LearnerConfig("sac", 600, 300))
        settings.update(overrides)
        return cls(**settings)


@dataclass
class InspectionOptionsConfig(OptionsConfig):
    """``sdn-drake options inspection``: visit the components in a new order (see
    InspectionOrderTask)."""

    name: ClassVar[str] = "inspection"
    task: InspectionOrderTask = field(default_factory=InspectionOrderTask)
    # One decision per second (hold 20); a long exploration, so that the late components'
    # options are tried too (docs/options.md).
    scheduler: LearnerConfig = _learner("dqn", 2_000, 100, 20, learning_starts=300,
                                        exploration_fraction=0.5, exploration_final_eps=0.05,
                                        target_update_interval=500)
    raw: LearnerConfig = _learner("sac", 15_000, 1_000)

    @classmethod
    def quick(cls, **overrides) -> "InspectionOptionsConfig":
        """Small settings for CI and tests: one seed, short budgets, two evaluation episodes
        of 3 s."""
        settings = dict(num_seeds=1, evaluation_episodes=2,
                        task=InspectionOrderTask(episode_seconds=3.0),
                        scheduler=LearnerConfig("dqn", 30, 15, 20),
                        raw=LearnerConfig("sac", 300, 150))
        settings.update(overrides)
        return cls(**settings)


CONFIGS = {config.name: config for config in (PendulumOptionsConfig, InspectionOptionsConfig)}


# ------------------------------------------------------------------------------- stages
def check_checkpoint(policy, config: OptionsConfig):
    """CheckpointError unless ``policy`` is an SDN whose modes can serve the task."""
    if policy.model != "sdn":
        raise CheckpointError(f"{policy.path}: options are the modes of an sdn checkpoint, "
                              f"got {policy.model!r}")
    task = config.task
    if policy.num_joints != task.num_positions:
        raise CheckpointError(f"{policy.path}: the {task.name} task needs a "
                              f"{task.num_positions}-joint checkpoint, this one has "
                              f"{policy.num_joints} joints")
    if isinstance(task, InspectionOrderTask) and "reference" not in policy.family.learned:
        raise CheckpointError(f"{policy.path}: the inspection's options are goal modes (a "
                              "learned reference); this checkpoint learns "
                              f"{policy.family.learned}")


def check_environments(config: OptionsConfig, checkpoint: str) -> dict:
    """gymnasium's ``check_env`` on both action spaces; {action: "passed"} (it raises
    otherwise)."""
    from gymnasium.utils.env_checker import check_env

    from sdn_drake.gym.envs import make_env
    result = {}
    for action, hold in (("options", config.scheduler.hold), ("raw", 1)):
        with warnings.catch_warnings():
            # check_env warns about unbounded observation spaces (the state's speeds are).
            warnings.simplefilter("ignore")
            check_env(make_env(config.task, action, checkpoint, hold), skip_render_check=True)
        result[action] = "passed"
    return result


def goal_modes(policy) -> list[int]:
    """The SDN mode whose learned goal is nearest each component's goal posture (an
    assignment; scipy's linear_sum_assignment), component by component."""
    from scipy.optimize import linear_sum_assignment

    from sdn_drake.gym.tasks import inspection_scene
    goals = inspection_scene()[0]
    if policy.num_modes < len(goals):
        raise CheckpointError(f"{policy.path}: {policy.num_modes} modes cannot be the "
                              f"{len(goals)} components' goals")
    references = np.array([policy.parameters(k)["reference"] for k in range(policy.num_modes)])
    cost = np.linalg.norm(references[:, None, :] - goals[None, :, :], axis=2)
    modes, components = linear_sum_assignment(cost)
    order = np.argsort(components)
    return [int(m) for m in modes[order]]


def fixed_policies_stage(policy, config: OptionsConfig, progress: bool = False) -> dict:
    """The non-learning methods on the evaluation episodes: the checkpoint's own switch
    (zero-shot; deciding every control period, reading the camera for an image checkpoint)
    and, for the inspection, the planner (the goal modes in the task's order, at the
    scheduler's hold)."""
    from sdn_drake.gym.envs import make_env
    from sdn_drake.gym.learners import evaluate
    task, episodes = config.task, config.evaluation_episodes
    image = policy.observation == "image"
    zero_shot_env = make_env(task, "options", policy, 1, camera=image)

    def switch(observation, env):
        return policy.mode(env.render() if image else env.state())
    results = {"zero_shot": _scores(evaluate(zero_shot_env, switch, episodes,
                                             "zero-shot switch" if progress else None))}
    if isinstance(task, InspectionOrderTask):
        modes = goal_modes(policy)

        def planner(observation, env):
            progress = min(int(np.argmax(observation[16:])), len(task.order) - 1)
            return modes[task.order[progress]]
        planner_env = make_env(task, "options", policy, config.scheduler.hold)
        results["planner"] = _scores(evaluate(planner_env, planner, episodes,
                                              "planner" if progress else None))
        results["planner"]["goal_modes"] = modes
    return results


def _scores(returns: np.ndarray) -> dict:
    return {"returns": [float(r) for r in returns], "mean": float(np.mean(returns)),
            "std": float(np.std(returns))}


def _learner_job(task, checkpoint: str, learner, seed: int, episodes: int,
                 record: int | None) -> dict:
    """One learner and seed (a worker job): :func:`sdn_drake.gym.learners.train`."""
    from sdn_drake.gym.envs import make_env
    from sdn_drake.gym.learners import train

    def env(action, hold):
        return make_env(task, action, checkpoint, hold)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return train(env, learner, seed, episodes, record=record)


def learners_stage(run: Run, config: OptionsConfig, checkpoint: str,
                   replay_episode: int) -> dict:
    """Every learner and seed, as parallel jobs; {"scheduler": [...], "raw": [...]} of
    :func:`~sdn_drake.gym.learners.train` results (the scheduler's first seed records
    evaluation episode ``replay_episode`` for the replay)."""
    seeds = [config.seed + i for i in range(config.num_seeds)]
    # The raw learner's jobs, the long ones, first: the workers finish together.
    jobs = [(config.task, checkpoint, learner, seed, config.evaluation_episodes,
             replay_episode if role == "scheduler" and seed == seeds[0] else None)
            for role, learner in (("raw", config.raw), ("scheduler", config.scheduler))
            for seed in seeds]
    results = list(run.jobs(_learner_job, jobs, "learners", unit="learner"))
    return {"scheduler": results[len(seeds):], "raw": results[:len(seeds)]}


def compare(fixed: dict, learned: dict) -> dict:
    """The target's numbers: the best mean return any method found, the level (TARGET_FRACTION
    of it), where the seed-averaged curves first reach it (environment steps and control
    periods), and the verdict."""
    from sdn_drake.gym.learners import first_reaching, mean_curve
    curves = {role: mean_curve([r["curve"] for r in results])
              for role, results in learned.items()}
    best = max([f["mean"] for f in fixed.values()]
               + [max(p["return"] for p in c) for c in curves.values()])
    level = TARGET_FRACTION * best
    reach = {role: {unit: first_reaching(curve, level, unit) for unit in ("steps", "periods")}
             for role, curve in curves.items()}
    raw_budget = curves["raw"][-1]
    verdicts = {}
    for unit in ("steps", "periods"):
        options, raw = reach["scheduler"][unit], reach["raw"][unit]
        if options is None:
            verdicts[unit] = "not met: the options scheduler never reached the level"
        elif raw is not None:
            verdicts[unit] = ("met" if BUDGET_RATIO * options <= raw else
                              f"not met: the raw learner reached it in {raw}, under "
                              f"{BUDGET_RATIO} × {options}")
        elif raw_budget[unit] >= BUDGET_RATIO * options:
            verdicts[unit] = "met: the raw learner never reached it within its budget"
        else:
            verdicts[unit] = (f"undecided: the raw learner's budget ({raw_budget[unit]}) is "
                              f"under {BUDGET_RATIO} × {options}")
    return {"best_return": best, "level": level, "mean_curves": curves, "reach": reach,
            "raw_best": max(p["return"] for p in curves["raw"]),
            "scheduler_best": max(p["return"] for p in curves["scheduler"]),
            "verdict": verdicts}


REPLAYS = [("replay.html", "The options scheduler on one evaluation episode, the active option "
            "shown")]


def run_options_pipeline(config: OptionsConfig, checkpoint, out, progress: bool = True,
                         force: bool = False, inputs=()) -> dict:
    """The whole run of ``config``'s task (``PendulumOptionsConfig()`` or
    ``InspectionOptionsConfig()``, settings changed as wanted) on the modes of ``checkpoint``,
    written atomically to ``out``; returns metrics.json's content."""
    from sdn_drake.viz.figures import learning_curves_figure
    from sdn_drake.viz.replay import write_options_replay
    config.check()
    policy = as_policy(checkpoint)
    check_checkpoint(policy, config)
    with Run(out, config.execution, progress, force, [policy.path, *inputs]) as run:
        environments = check_environments(config, policy.path)
        fixed = fixed_policies_stage(policy, config, progress)
        # The replay shows the episode the zero-shot switch did worst on (the first such).
        replay_episode = int(np.argmin(fixed["zero_shot"]["returns"]))
        learned = learners_stage(run, config, policy.path, replay_episode)
        comparison = compare(fixed, learned)
        episode = learned["scheduler"][0].pop("episode")
        metrics = {"task": config.name, "checkpoint": str(policy.path),
                   "config": config_to_dict(config), "check_env": environments,
                   "fixed": fixed, "learners": learned, "comparison": comparison,
                   "replay": {"episode": replay_episode, "return": episode["return"]},
                   "provenance": provenance()}
        learning_curves_figure(run.work / "learning_curves.png", metrics, TARGET_FRACTION)
        write_options_replay(run.work / "replay.html", policy, config.task, episode)
        run.finish(metrics, lambda: reports.options_report(metrics, policy), replays=REPLAYS)
    return metrics


def summary_lines(metrics: dict) -> list[str]:
    """What ``sdn-drake options`` prints when it is done (before the report's path)."""
    comparison = metrics["comparison"]
    return ["best mean return: " + ", ".join(
        [f"{name} {scores['mean']:.2f}" for name, scores in metrics["fixed"].items()]
        + [f"{role} {comparison[role + '_best']:.2f}" for role in ("scheduler", "raw")]),
        f"target (steps): {comparison['verdict']['steps']}"]


__all__ = ["OptionsConfig", "PendulumOptionsConfig", "InspectionOptionsConfig", "CONFIGS",
           "run_options_pipeline", "compare", "goal_modes"]
