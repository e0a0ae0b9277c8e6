"""The identified modes as options (sdn_drake.gym, ``sdn-drake options``): the environments pass
gymnasium's checks, apply exactly the checkpoint's laws, repeat with a seed; the command writes
its report, and refuses what it cannot use."""

import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import sdn_drake  # noqa: E402
from sdn_drake.cli import main  # noqa: E402
from sdn_drake.gym import (InspectionOrderTask, PendulumSwingUpTask,  # noqa: E402
                           inspection_env, make_env, pendulum_env)
from sdn_drake.gym.learners import LearnerConfig, evaluate, train  # noqa: E402

DATA = Path(__file__).parent / "data"
PENDULUM_SDN = DATA / "d7cc5e9_pendulum_sdn.npz"
ARM_SDN = DATA / "d7cc5e9_arm_sdn.npz"


@pytest.fixture(scope="module")
def arm_goal_sdn(tmp_path_factory):
    """An 8-joint state SDN of the inspection family whose five modes are the components'
    goal postures (its switch untrained), listed in reverse so that mode k is not component
    k."""
    import torch

    from sdn_drake.diagrams.inspection import DEFAULT_INSPECTION, inspection_goals
    from sdn_drake.features import StateEncoderSpec
    from sdn_drake.models.io import save_model
    from sdn_drake.models.networks import SwitchingDensityNetwork
    torch.manual_seed(0)
    model = SwitchingDensityNetwork(StateEncoderSpec(hidden=[8]),
                                    DEFAULT_INSPECTION.law_family(), 5)
    with torch.no_grad():
        model.mode_parameters.weight.copy_(
            torch.as_tensor(inspection_goals()[::-1].copy().T))
    path = tmp_path_factory.mktemp("arm") / "goals_sdn.npz"
    save_model(model, path)
    return path


def _check_env(env):
    import warnings

    from gymnasium.utils.env_checker import check_env
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")       # unbounded observation spaces (speeds)
        check_env(env, skip_render_check=True)


@pytest.mark.parametrize("action", ["raw", "options"])
def test_pendulum_environments_pass_gymnasiums_check(action):
    env = pendulum_env(action=action, checkpoint=PENDULUM_SDN)
    _check_env(env)
    policy = sdn_drake.load(PENDULUM_SDN)
    if action == "options":
        assert env.action_space.n == policy.num_modes
    else:
        assert env.action_space.shape == (1,)
    assert env.observation_space.shape == (3,)


@pytest.mark.parametrize("action", ["raw", "options"])
def test_inspection_environments_pass_gymnasiums_check(action, arm_goal_sdn):
    env = inspection_env(action=action, checkpoint=arm_goal_sdn)
    _check_env(env)
    assert env.observation_space.shape == (16 + 6,)
    observation, info = env.reset(seed=3)
    assert info["progress"] == 0 and observation[16] == 1.0


def test_the_planner_visits_the_components_in_the_requested_order(arm_goal_sdn):
    """The goal modes found by assignment, applied in the task's order, reach every component
    in that order and end the episode."""
    from sdn_drake.tasks.options import goal_modes
    policy = sdn_drake.load(arm_goal_sdn)
    task = InspectionOrderTask(order=[3, 1, 4])
    modes = goal_modes(policy)
    assert modes == [4, 3, 2, 1, 0]                      # the goals were stored reversed
    env = inspection_env(task, "options", arm_goal_sdn)
    returns = evaluate(env, lambda o, e: modes[task.order[min(int(np.argmax(o[16:])), 2)]], 2)
    assert list(returns) == [3.0, 3.0]
    assert env.task.finished(int(np.argmax(env.observation_port.Eval(
        env.simulator.get_context())[16:])))


def test_options_apply_the_checkpoints_law_for_the_chosen_mode():
    """Every control period, the torque applied is the chosen mode's law (the checkpoint's
    parameters) at that period's state, saturated at the task's limit; with the
    demonstrations' limit it is Policy.act's action wherever the mode is the switch's."""
    policy = sdn_drake.load(PENDULUM_SDN)
    rng = np.random.default_rng(0)
    for limit in (1.5, policy.family.action_limit):
        env = pendulum_env(PendulumSwingUpTask(torque_limit=limit, episode_steps=60),
                           "options", PENDULUM_SDN, hold=3)
        env.reset(seed=5)
        chosen, done = [], False
        while not done:
            option = int(rng.integers(policy.num_modes))
            *_, terminated, truncated, _ = env.step(option)
            chosen += [option] * 3
            done = terminated or truncated
        _, states, actuation = env.episode_log()
        assert len(states) == 60
        switch_agrees = 0
        for state, option, applied in zip(states, chosen, actuation):
            law = policy.family.action(policy.parameters(option), state[:1], state[1:])
            assert applied == pytest.approx(np.clip(law, -limit, limit), abs=1e-12)
            if limit == policy.family.action_limit and option == policy.mode(state):
                assert applied == pytest.approx(policy.act(state)[0], abs=1e-12)
                switch_agrees += 1
        if limit == policy.family.action_limit:
            assert switch_agrees > 0


def test_an_options_step_rejects_a_mode_out_of_range():
    env = pendulum_env(action="options", checkpoint=PENDULUM_SDN)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"one mode index \(a whole number\) in \[0, 2\)"):
        env.step(7)


def test_environments_refuse_what_they_cannot_use():
    with pytest.raises(ValueError, match="needs checkpoint="):
        pendulum_env(action="options")
    with pytest.raises(ValueError, match="1-joint checkpoint"):
        pendulum_env(action="options", checkpoint=ARM_SDN)
    with pytest.raises(ValueError, match="8-joint checkpoint"):
        inspection_env(action="options", checkpoint=PENDULUM_SDN)
    with pytest.raises(ValueError, match="order"):
        InspectionOrderTask(order=[0, 9])
    with pytest.raises(ValueError, match="torque_limit"):
        PendulumSwingUpTask(torque_limit=-1.0)
    with pytest.raises(ValueError, match="hold must be 1 for sac"):
        LearnerConfig("sac", hold=2)
    with pytest.raises(ValueError, match="no camera"):
        make_env(PendulumSwingUpTask(), "raw", camera=True)


def test_the_reward_is_the_task_score_summed_over_the_held_periods():
    """An options step that holds 4 periods earns the 4 periods' (1 + cos θ_up) / 2."""
    env = pendulum_env(PendulumSwingUpTask(episode_steps=8), "options", PENDULUM_SDN, hold=4)
    env.reset(seed=1)
    rewards = [env.step(0)[1], env.step(1)[1]]
    _, states, _ = env.episode_log()
    per_period = 0.5 * (1 + np.cos(states[:, 0] - math.pi))
    assert rewards == pytest.approx([per_period[:4].sum(), per_period[4:].sum()], abs=1e-12)


@pytest.mark.slow
def test_a_seeded_learner_repeats_and_leaves_no_folder_behind(tmp_path, monkeypatch):
    def make(action, hold):
        return pendulum_env(PendulumSwingUpTask(episode_steps=20), action, PENDULUM_SDN, hold)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))   # where SB3's logger would write
    config = LearnerConfig("dqn", steps=240, evaluate_every=120, hold=2)
    first, second = (train(make, config, seed=4, episodes=2) for _ in range(2))
    # (torch may put its own compile cache, torchinductor_<user>, there: not ours to judge.)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("SB3-")] == []
    assert [p["return"] for p in first["curve"]] == [p["return"] for p in second["curve"]]
    assert [p["steps"] for p in first["curve"]] == [120, 240]
    assert [p["periods"] for p in first["curve"]] == [240, 480]


def test_evaluation_episodes_are_shared_between_methods():
    """Two methods meet the same start states: the evaluation starts depend on the episode's
    index alone."""
    starts = []
    for action in ("raw", "options"):
        env = pendulum_env(PendulumSwingUpTask(episode_steps=1), action, PENDULUM_SDN)
        seen = []
        evaluate(env, lambda o, e: (seen.append(e.state()), e.action_space.sample() * 0)[1], 3)
        starts.append(np.array(seen))
    np.testing.assert_array_equal(starts[0], starts[1])


@pytest.mark.slow
def test_inspection_options_command_runs_on_the_goal_modes(tmp_path, arm_goal_sdn):
    out = tmp_path / "options"
    assert main(["options", "inspection", "--quick", "--checkpoint", str(arm_goal_sdn),
                 "--out", str(out), "--no-progress"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["fixed"]["planner"]["goal_modes"] == [4, 3, 2, 1, 0]
    assert (out / "replay.html").stat().st_size > 100_000


@pytest.mark.slow
def test_options_command_writes_its_report(tmp_path):
    out = tmp_path / "options"
    assert main(["options", "pendulum", "--quick", "--checkpoint", str(PENDULUM_SDN),
                 "--out", str(out), "--no-progress"]) == 0
    for name in ("metrics.json", "report.md", "report.html", "learning_curves.png",
                 "replay.html"):
        assert (out / name).is_file(), name
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["check_env"] == {"options": "passed", "raw": "passed"}
    assert set(metrics["learners"]) == {"scheduler", "raw"}
    assert metrics["learners"]["scheduler"][0]["algorithm"] == "dqn"
    assert metrics["learners"]["raw"][0]["algorithm"] == "sac"
    assert set(metrics["comparison"]["verdict"]) == {"steps", "periods"}
    best = metrics["comparison"]["best_return"]
    assert best == max([metrics["fixed"]["zero_shot"]["mean"]]
                       + [p["return"] for c in metrics["comparison"]["mean_curves"].values()
                          for p in c])
    report = (out / "report.md").read_text()
    assert "Methods on the evaluation episodes" in report and "$" not in report


def test_options_command_refuses_a_checkpoint_of_another_task(tmp_path, capsys):
    code = main(["options", "pendulum", "--quick", "--checkpoint", str(ARM_SDN),
                 "--out", str(tmp_path / "o"), "--no-progress"])
    assert code == 2
    assert "needs a 1-joint checkpoint, this one has 2 joints" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    assert main(["options", "pendulum", "--out", str(tmp_path / "o")]) == 2
    assert "--checkpoint" in capsys.readouterr().err


def test_options_without_the_rl_extra_is_one_line_naming_it(tmp_path, capsys, monkeypatch):
    import sys
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)     # as if not installed
    assert main(["options", "pendulum", "--quick", "--checkpoint", str(PENDULUM_SDN),
                 "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "needs the rl extra" in err and "pip install 'sdn-drake[rl]'" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "o").exists()
