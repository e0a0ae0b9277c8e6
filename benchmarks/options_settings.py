"""Which scheduler settings learn the options fastest: the settings tried for ``sdn-drake
options``' defaults, each for three seeds, on the same evaluation episodes as the command.

    .venv/bin/python benchmarks/options_settings.py pendulum --checkpoint out/pendulum/sdn.npz
    .venv/bin/python benchmarks/options_settings.py inspection --checkpoint out/inspection/sdn.npz

Prints, per setting, the seeds' mean curve (mean evaluation return after every
``evaluate_every`` steps), where it first reaches 90 % of the level given by ``--best`` (the
best mean return of the command's run, default: the task's zero-shot or planner return
computed here), the checkpoint's own switch deciding at each setting's hold (what a
scheduler at that hold can reach), and the wall time; ``--out FILE.json`` keeps them. About
1-3 minutes per setting on 2 cores.
"""

import argparse
import dataclasses
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from sdn_drake.gym.learners import LearnerConfig, first_reaching, mean_curve, train
from sdn_drake.systems.learned import as_policy
from sdn_drake.tasks.execution import ExecutionConfig, run_jobs
from sdn_drake.tasks.options import CONFIGS, fixed_policies_stage

SETTINGS = {
    "pendulum": [
        dict(hold=5),
        dict(hold=1),
        dict(hold=2),
        dict(hold=5, gamma=0.995),
        dict(hold=5, exploration_fraction=0.5, exploration_final_eps=0.05),
        dict(hold=5, learning_rate=3e-4, target_update_interval=1000),
        dict(hold=5, learning_rate=3e-4, target_update_interval=1000, exploration_fraction=0.4,
             gamma=0.99),
        dict(algorithm="ppo", hold=5),
        dict(algorithm="ppo", hold=5, gamma=0.99),
        # Aimed at sample efficiency (run with --steps 1000: the target asks for the level
        # within a tenth of the raw learner's steps): more updates per step, n-step returns,
        # a wider network, soft target updates.
        *(dict(hold=hold, learning_rate=1e-3, gamma=gamma, exploration_fraction=0.3,
               target_update_interval=250, learning_starts=100, sb3=dict(gradient_steps=4,
                                                                         **sb3))
          for hold, gamma, sb3 in [(5, 0.99, {}), (5, 0.95, {}), (5, 0.97, {}), (3, 0.99, {}),
                                   (5, 0.99, dict(policy_kwargs=dict(net_arch=[256, 256]))),
                                   (5, 0.99, dict(n_steps=3)), (5, 0.99, dict(n_steps=8)),
                                   (5, 0.99, dict(n_steps=20))]),
        dict(hold=5, learning_rate=1e-3, gamma=0.99, exploration_fraction=0.3,
             target_update_interval=1, learning_starts=100, sb3=dict(gradient_steps=4,
                                                                     tau=0.01)),
        dict(hold=5, learning_rate=3e-4, gamma=0.99, exploration_fraction=0.3,
             target_update_interval=500, learning_starts=100, sb3=dict(gradient_steps=8)),
    ],
    "inspection": [
        dict(hold=10),
        dict(hold=20),
        dict(hold=10, learning_starts=500, exploration_fraction=0.3, target_update_interval=500),
        dict(hold=20, learning_starts=300, exploration_fraction=0.4, target_update_interval=500),
        dict(hold=20, learning_starts=300, exploration_fraction=0.5, exploration_final_eps=0.05,
             target_update_interval=500),
        dict(algorithm="ppo", hold=10),
    ],
}


@dataclasses.dataclass
class _WithSb3Settings(LearnerConfig):
    """A learner with stable-baselines3 keyword arguments that :class:`LearnerConfig` does
    not expose (``sb3``: updates per step, n-step returns, the network, ...)."""

    sb3: dict = dataclasses.field(default_factory=dict)

    def settings(self) -> dict:
        return super().settings() | self.sb3


def _job(task, checkpoint, learner, seed, episodes):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from sdn_drake.gym.envs import make_env
        return train(lambda action, hold: make_env(task, action, checkpoint, hold), learner,
                     seed, episodes)


def switch_at_holds(task, policy, holds, episodes: int) -> dict[int, float]:
    """The checkpoint's own switch deciding every ``hold`` control periods, for each hold: its
    mean return on the evaluation episodes (a policy over the options at that hold, so a
    scheduler at that hold can do at least as well)."""
    from sdn_drake.gym.envs import make_env
    from sdn_drake.gym.learners import evaluate
    image = policy.observation == "image"

    def switch(observation, env):
        return policy.mode(env.render() if image else env.state())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return {hold: float(evaluate(make_env(task, "options", policy, hold, camera=image),
                                     switch, episodes).mean()) for hold in sorted(holds)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("task", choices=sorted(SETTINGS))
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--steps", type=int, default=3000, help="budget per setting and seed")
    parser.add_argument("--best", type=float, default=None,
                        help="the best mean return to aim at (90 %% of it is the level)")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    config = CONFIGS[args.task]()
    policy = as_policy(args.checkpoint)
    if args.best is None:
        fixed = fixed_policies_stage(policy, config)
        args.best = max(f["mean"] for f in fixed.values())
    level = 0.9 * args.best
    holds = {setting.get("hold", 1) for setting in SETTINGS[args.task]}
    switch = switch_at_holds(config.task, policy, holds, config.evaluation_episodes)
    print(json.dumps({"switch_at_hold": switch}), flush=True)
    rows = []
    for setting in SETTINGS[args.task]:
        settings = dict(setting)
        algorithm = settings.pop("algorithm", "dqn")
        learner = _WithSb3Settings(algorithm, args.steps, max(args.steps // 20, 1), **settings)
        start = time.perf_counter()
        results = list(run_jobs(_job, [(config.task, str(policy.path), learner, seed,
                                         config.evaluation_episodes)
                                        for seed in range(args.seeds)], ExecutionConfig()))
        curve = mean_curve([r["curve"] for r in results])
        row = {"learner": dataclasses.asdict(learner), "level": level,
               "switch_at_hold": switch.get(learner.hold),
               "first_reaching_steps": first_reaching(curve, level),
               "curve": [round(p["return"], 2) for p in curve],
               "final_per_seed": [r["curve"][-1]["return"] for r in results],
               "seconds": time.perf_counter() - start}
        rows.append(row)
        print(json.dumps({k: row[k] for k in ("first_reaching_steps", "curve")}
                         | {"setting": setting}), flush=True)
    if args.out is not None:
        args.out.write_text(json.dumps(rows, indent=2))
    reached = [r for r in rows if r["first_reaching_steps"] is not None]
    first = min(reached, key=lambda r: r["first_reaching_steps"]) if reached else None
    print(f"level {level:.2f}; " + (f"first to reach it: {first['learner']}" if first
                                    else "no setting reached it"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
