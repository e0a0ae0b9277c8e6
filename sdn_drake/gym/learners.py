"""Learners on the environments of :mod:`sdn_drake.gym.envs`, scored on shared evaluation
episodes: stable-baselines3 schedulers over the options and raw-action learners, the
checkpoint's own switch (zero-shot) and, for the inspection, a planner.

Every score is the mean return over the same ``episodes`` evaluation starts (``reset(seed=
EVALUATION_SEED + i)``), so methods meet the same episodes. Budgets count environment steps
(decisions: one per ``env.step``) and, beside them, control periods (``hold`` per decision),
the plant time both kinds of learner consume.
"""

import time
from dataclasses import dataclass

import numpy as np

from sdn_drake.checks import Checked, at_least, one_of, positive, require

TARGET_FRACTION = 0.9
"""The options scheduler's target: this fraction of the best mean return any method found..."""
BUDGET_RATIO = 10
"""... within at most 1/BUDGET_RATIO of the environment steps the raw-action learner needs."""

EVALUATION_SEED = 10_000
"""Evaluation episode i starts from ``reset(seed=EVALUATION_SEED + i)``; training episodes
draw from the learner's own seed, so no evaluation start is trained on by design."""

ALGORITHMS = ("dqn", "ppo", "sac")
OPTIONAL_SETTINGS = ("learning_rate", "gamma", "learning_starts", "exploration_fraction",
                     "exploration_final_eps", "target_update_interval")
OPTION_ALGORITHMS = ("dqn", "ppo")


@dataclass
class LearnerConfig(Checked):
    """One stable-baselines3 learner.

    Attributes:
        algorithm: "dqn" or "ppo" (a scheduler over the options) or "sac" (raw actions).
        steps: the training budget (environment steps).
        evaluate_every: environment steps between evaluations (the learning curve's points).
        hold: control periods per options decision (1 for "sac", which acts every period).
        learning_rate, gamma (the discount per environment step), learning_starts (steps
            before the first update), exploration_fraction, exploration_final_eps and
            target_update_interval (DQN's exploration schedule: the fraction of ``steps`` over
            which its random-action probability falls to the final one; its target network's
            period in steps): None keeps this module's default for the algorithm
            (``DEFAULT_SETTINGS``, otherwise stable-baselines3's).
    """

    algorithm: str = "dqn"
    steps: int = 10_000
    evaluate_every: int = 1_000
    hold: int = 1
    learning_rate: float | None = None
    gamma: float | None = None
    learning_starts: int | None = None
    exploration_fraction: float | None = None
    exploration_final_eps: float | None = None
    target_update_interval: int | None = None

    def validate(self):
        one_of(self, "algorithm", ALGORITHMS)
        at_least(self, 1, "steps")
        at_least(self, 1, "evaluate_every")
        at_least(self, 1, "hold")
        if self.algorithm == "sac" and self.hold != 1:
            raise ValueError(f"LearnerConfig.hold must be 1 for sac (it acts every control "
                             f"period), got {self.hold}")
        if self.learning_rate is not None:
            positive(self, "learning_rate")
        if self.gamma is not None:
            require(self, 0 < self.gamma <= 1, "gamma", "in (0, 1]")
        if self.learning_starts is not None:
            at_least(self, 0, "learning_starts")
        for name in ("exploration_fraction", "exploration_final_eps", "target_update_interval"):
            if getattr(self, name) is not None and self.algorithm != "dqn":
                raise ValueError(f"LearnerConfig.{name} is a DQN setting; algorithm is "
                                 f"{self.algorithm!r}")
        if self.exploration_fraction is not None:
            require(self, 0 < self.exploration_fraction <= 1, "exploration_fraction",
                    "in (0, 1]")
        if self.exploration_final_eps is not None:
            require(self, 0 <= self.exploration_final_eps <= 1, "exploration_final_eps",
                    "in [0, 1]")
        if self.target_update_interval is not None:
            at_least(self, 1, "target_update_interval")

    def settings(self) -> dict:
        """The stable-baselines3 constructor's keyword arguments: the defaults, then what
        this config sets."""
        settings = dict(DEFAULT_SETTINGS[self.algorithm])
        for name in OPTIONAL_SETTINGS:
            if getattr(self, name) is not None:
                settings[name] = getattr(self, name)
        return settings

    @property
    def action(self) -> str:
        return "options" if self.algorithm in OPTION_ALGORITHMS else "raw"


DEFAULT_SETTINGS = {
    # A short budget's settings (each task's config refines them): a scheduler over a few
    # options has little to learn, and a short budget is the point of options.
    "dqn": dict(learning_rate=1e-3, learning_starts=200, buffer_size=50_000, batch_size=64,
                train_freq=1, gradient_steps=1, target_update_interval=250,
                exploration_fraction=0.2, exploration_final_eps=0.02, gamma=0.98),
    "ppo": dict(n_steps=256, batch_size=64, n_epochs=10, gamma=0.98),
    "sac": dict(learning_starts=500),
}


def evaluate(env, act, episodes: int, progress: str | None = None) -> np.ndarray:
    """Returns (episodes,) of ``act(observation, env) -> action`` on the evaluation starts
    (with a progress bar named ``progress``)."""
    from tqdm import tqdm
    returns = np.empty(episodes)
    for i in tqdm(range(episodes), desc=progress, disable=progress is None, leave=False,
                  unit="episode"):
        observation, _ = env.reset(seed=EVALUATION_SEED + i)
        total, done = 0.0, False
        while not done:
            observation, reward, terminated, truncated, _ = env.step(act(observation, env))
            total += reward
            done = terminated or truncated
        returns[i] = total
    return returns


def record_episode(env, act, episode: int = 0) -> dict:
    """One evaluation episode's trajectory, one row per control period: ``times`` (s),
    ``states`` (plant [q, v] at the period's start), ``actuation`` (applied over the period),
    ``options`` (the option in force; None for raw actions), and the ``return``."""
    observation, _ = env.reset(seed=EVALUATION_SEED + episode)
    options, total, done = [], 0.0, False
    while not done:
        action = act(observation, env)
        observation, reward, terminated, truncated, _ = env.step(action)
        total += reward
        done = terminated or truncated
        if env.action == "options":
            options.extend([int(np.asarray(action).reshape(-1)[0])] * env.hold)
    times, states, actuation = env.episode_log()
    return {"times": times, "states": states, "actuation": actuation,
            "options": np.array(options[:len(times)]) if options else None, "return": total}


def _model(config: LearnerConfig, env, seed: int):
    """The stable-baselines3 learner, with a logger that writes nowhere: SB3's default makes
    an empty ``SB3-<time>`` folder in the system's temporary folder at every ``learn``."""
    import stable_baselines3 as sb3
    from stable_baselines3.common.logger import Logger
    algorithm = {"dqn": sb3.DQN, "ppo": sb3.PPO, "sac": sb3.SAC}[config.algorithm]
    model = algorithm("MlpPolicy", env, seed=seed, verbose=0, device="cpu", **config.settings())
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def train(make_env, config: LearnerConfig, seed: int, episodes: int,
          record: int | None = None) -> dict:
    """Trains one learner on ``make_env(action, hold)``'s environment and evaluates it every
    ``config.evaluate_every`` steps on a second one.

    Returns ``curve``: a list of {steps, periods, return, seconds} (the mean evaluation return
    after ``steps`` environment steps, ``periods`` = steps × hold control periods, ``seconds``
    of wall time since the start); with ``record`` (an evaluation episode's index),
    ``episode``: the trained policy's :func:`record_episode` of that episode.
    """
    import torch
    torch.manual_seed(seed)
    hold = config.hold
    env, evaluation_env = make_env(config.action, hold), make_env(config.action, hold)
    env.reset(seed=seed)
    model = _model(config, env, seed)

    def act(observation, _env):
        return model.predict(observation, deterministic=True)[0]

    curve, start = [], time.perf_counter()
    while model.num_timesteps < config.steps:
        model.learn(min(config.evaluate_every, config.steps - model.num_timesteps),
                    reset_num_timesteps=False)
        # The steps the learner took (PPO collects whole rollouts of n_steps, so it can take
        # more than it was asked for).
        steps = model.num_timesteps
        score = float(evaluate(evaluation_env, act, episodes).mean())
        curve.append({"steps": steps, "periods": steps * hold, "return": score,
                      "seconds": time.perf_counter() - start})
    result = {"algorithm": config.algorithm, "action": config.action, "seed": seed,
              "hold": hold, "curve": curve}
    if record is not None:
        result["episode"] = record_episode(evaluation_env, act, record)
    return result


def first_reaching(curve: list[dict], level: float, unit: str = "steps") -> int | None:
    """The first point of a learning curve whose return reaches ``level``: its ``unit``
    ("steps" or "periods"), or None when none does."""
    for point in curve:
        if point["return"] >= level:
            return point[unit]
    return None


def mean_curve(curves: list[list[dict]]) -> list[dict]:
    """The seeds' curves averaged point by point (over the points every seed has)."""
    length = min(len(c) for c in curves)
    return [{"steps": curves[0][i]["steps"], "periods": curves[0][i]["periods"],
             "return": float(np.mean([c[i]["return"] for c in curves]))}
            for i in range(length)]
