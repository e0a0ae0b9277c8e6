"""Readers of a user's own demonstrations: CSV and Drake logs, with errors that name the file,
line and column."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from sdn_drake.testing import systems as testing_systems
from sdn_drake.demonstrations import (DemonstrationError, Demonstrations, from_drake_logs,
                                      read_csv, read_demonstrations)
from sdn_drake.diagrams.episodes import EpisodeProbes, output, run_episode
from sdn_drake.diagrams.plant import (PLANT_ACCURACY, PlantModelError, add_model,
                                     build_plant_loop, connect_actuation, load_plant,
                                     simulate_episode)

HEADER = "q0,q1,v0,v1,u0,u1,episode,time,mode"


def _write(tmp_path, lines, name="demos.csv"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def _rows(episodes=2, steps=3):
    rows = []
    for e in range(episodes):
        for k in range(steps):
            rows.append(f"{0.1 * k},{-0.1 * k},{k},{2 * k},{0.5},{-0.5},{e},{0.05 * k},{e % 2}")
    return rows


def test_csv_reads_columns_in_any_order_and_round_trips(tmp_path):
    path = _write(tmp_path, [HEADER] + _rows())
    demos = read_demonstrations(path)
    assert len(demos) == 6 and demos.num_joints == 2 and demos.num_episodes == 2
    np.testing.assert_allclose(demos.states[1], [0.1, -0.1, 1, 2])
    np.testing.assert_array_equal(demos.teacher_mode, [0, 0, 0, 1, 1, 1])
    shuffled = _write(tmp_path, ["episode,u1,u0,v1,v0,q1,q0"] + [
        "0,1,2,3,4,5,6", "0,1,2,3,4,5,6"], "shuffled.csv")
    d = read_csv(shuffled, period=0.1)
    np.testing.assert_allclose(d.states[0], [6, 5, 4, 3])
    np.testing.assert_allclose(d.actions[0], [2, 1])
    np.testing.assert_allclose(d.time, [0, 0.1])


@pytest.mark.parametrize("edit, match", [
    (lambda r: [HEADER.replace("v1", "w1")] + r, r"unknown column 'w1' \(column 4\)"),
    (lambda r: [HEADER.replace("u0,", "u2,")] + r, "actions columns are"),
    (lambda r: [HEADER] + r[:2] + [r[2].replace("0.5", "abc", 1)] + r[3:],
     r"line 4, column 'u0': 'abc' is not a number"),
    (lambda r: [HEADER] + r[:4] + [r[4].replace("0.5", "nan", 1)] + r[5:],
     r"line 6, column 'u0': nan"),
    (lambda r: [HEADER] + r[:2] + [r[2].replace(",0.1,", ",0.01,")] + r[3:],
     r"line 4, column 'time'.*does not increase"),
    (lambda r: [HEADER] + r + [r[0]], r"line 8: episode 0 starts again"),
    (lambda r: [HEADER] + r + [r[0].replace(",0,0.0,0", ",7,0.0,0")],
     r"line 8: episode 7 has one sample"),
    (lambda r: [HEADER] + r[:1] + ["1,2"] + r[2:], r"line 3 has 2 fields, the header 9"),
    (lambda r: [HEADER.replace(",episode", "")] + [x.replace(",0,0.", ",0.").replace(",1,0.", ",0.")
                                                   for x in r], "no 'episode' column"),
])
def test_csv_errors_name_file_line_and_column(tmp_path, edit, match):
    path = _write(tmp_path, edit(_rows()))
    with pytest.raises(DemonstrationError, match=match) as info:
        read_csv(path)
    assert str(path) in str(info.value)


def test_csv_without_time_needs_a_period(tmp_path):
    path = _write(tmp_path, ["q0,v0,u0,episode", "0,0,1,0", "1,0,1,0"])
    with pytest.raises(DemonstrationError, match="no 'time' column; give the control period"):
        read_csv(path)
    assert read_csv(path, period=0.02).time[1] == pytest.approx(0.02)
    with pytest.raises(DemonstrationError, match="differs from the period"):
        read_csv(_write(tmp_path, [HEADER] + _rows()), period=0.1)
    for period in (0.0, -0.05, float("nan")):
        with pytest.raises(DemonstrationError, match="period must be > 0 s"):
            read_csv(path, period=period)


def test_drake_logs_pair_each_state_with_the_action_applied_after_it():
    """A noise-free demonstrator logged by LogVectorOutput: every pair's action is the law of
    the mode the controller chose at that state (the action log is shifted by one sample)."""
    system = testing_systems.arm_gains()
    demos = testing_systems.record_episodes(
        build_plant_loop(system.model, system.teacher(noise=False), system.family),
        system.initial_states(2, seed=5), 40)
    assert len(demos) == 80 and demos.num_episodes == 2
    family, n = system.family, 2
    expected = np.stack([family.action(family.unpack(system.laws[m]), x[:n], x[n:])
                         for m, x in zip(system.switch(demos.states), demos.states)])
    np.testing.assert_allclose(demos.actions, expected, atol=1e-9)
    np.testing.assert_array_equal(demos.teacher_mode, system.switch(demos.states))
    np.testing.assert_allclose(demos.time[:3], [0, 0.05, 0.1])


class _Log:
    def __init__(self, times, data):
        self.t, self.d = np.asarray(times, float), np.asarray(data, float)

    def sample_times(self):
        return self.t

    def data(self):
        return self.d


def test_drake_log_errors():
    t = np.arange(6) * 0.05
    state = _Log(t, np.zeros((2, 6)))
    with pytest.raises(DemonstrationError, match="state_log has 2 entries per sample, "
                                                 "action_log 2"):
        from_drake_logs(state, _Log(t, np.zeros((2, 6))), 0.05)
    bad = np.zeros((1, 6))
    bad[0, 3] = np.nan
    with pytest.raises(DemonstrationError, match=r"action_log: NaN or inf at sample 3"):
        from_drake_logs(state, _Log(t, bad), 0.05)
    with pytest.raises(DemonstrationError, match="sample times go back at sample 2"):
        from_drake_logs(_Log([0, 0.05, 0.04, 0.1], np.zeros((2, 4))), _Log(t, np.zeros((1, 6))),
                        0.05)
    with pytest.raises(DemonstrationError, match="fewer than two control periods"):
        from_drake_logs(state, _Log(t, np.zeros((1, 6))), 1.0)
    with pytest.raises(DemonstrationError, match="expected a Drake VectorLog"):
        from_drake_logs(state, np.zeros(3), 0.05)
    demos = from_drake_logs(state, _Log(t, np.arange(6.0)[None]), 0.05)
    np.testing.assert_allclose(demos.actions[:, 0], [1, 2, 3, 4, 5])   # shifted by one


def test_concatenate_renumbers_episodes():
    a = Demonstrations.from_arrays(np.zeros((4, 2)), np.zeros(4), 0.1, episode=[3, 3, 9, 9])
    b = Demonstrations.from_arrays(np.zeros((2, 2)), np.zeros(2), 0.1, episode=[5, 5])
    np.testing.assert_array_equal(Demonstrations.concatenate([a, b]).episode,
                                  [0, 0, 1, 1, 2, 2])


def test_plant_must_be_fully_actuated_and_fit_the_family(tmp_path):
    with pytest.raises(PlantModelError, match="2 positions, 2 velocities and 1 actuators"):
        load_plant("package://drake/examples/acrobot/Acrobot.urdf")
    with pytest.raises(PlantModelError, match="the plant has 2 joints, the law family 1"):
        load_plant(testing_systems.ARM_URL, testing_systems.pendulum_gains().family)
    with pytest.raises(PlantModelError, match="no such model file"):
        load_plant(tmp_path / "missing.urdf")


def test_drake_logs_taken_every_period_pair_the_same_way():
    """LogVectorOutput(..., publish_period=period): the same pairing as per-step logs."""
    system = testing_systems.arm_gains()
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    add_model(plant, system.model)
    plant.Finalize()
    teacher = builder.AddSystem(system.teacher(noise=False))
    builder.Connect(plant.get_state_output_port(), teacher.state_input_port)
    connect_actuation(builder, plant, system.family, teacher.action_output_port)
    state_log = LogVectorOutput(plant.get_state_output_port(), builder, publish_period=0.05)
    action_log = LogVectorOutput(teacher.action_output_port, builder, publish_period=0.05)
    simulator = Simulator(builder.Build())
    simulator.get_mutable_integrator().set_target_accuracy(PLANT_ACCURACY)
    context = simulator.get_mutable_context()
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(context),
                                    [0.9, -0.4, 1.0, 0.0])
    simulator.AdvanceTo(2.0)
    demos = from_drake_logs(state_log.FindLog(context), action_log.FindLog(context), 0.05)
    family = system.family
    expected = np.stack([family.action(family.unpack(system.laws[m]), x[:2], x[2:])
                         for m, x in zip(system.switch(demos.states), demos.states)])
    assert len(demos) == 40
    np.testing.assert_allclose(demos.actions, expected, atol=1e-12)
    # The package's own recorder (diagrams.episodes.run_episode) pairs them as the logs do.
    loop = build_plant_loop(system.model, system.teacher(noise=False), system.family)
    recorded, _ = simulate_episode(loop, [0.9, -0.4, 1.0, 0.0], 40)
    np.testing.assert_array_equal(recorded.states, demos.states)
    np.testing.assert_array_equal(recorded.actions, demos.actions)


def test_the_episode_runner_stops_after_a_switch_with_its_rows_paired():
    """run_episode's early stop: the rows up to the first switch, each state with the action
    and mode applied after it, as in the whole episode; fewer than one period is refused."""
    system = testing_systems.arm_gains()          # "far" from hanging, then "near"
    loop = build_plant_loop(system.model, system.teacher(noise=False), system.family)

    def episode(**stop):
        simulator = Simulator(loop.diagram)
        context = simulator.get_mutable_context()
        loop.plant.SetPositionsAndVelocities(loop.plant.GetMyMutableContextFromRoot(context),
                                             [0.9, -0.4, 1.0, 0.0])
        probes = EpisodeProbes(state=output(loop.plant, "state", context),
                               action=output(loop.controller, "action", context),
                               mode=output(loop.controller, "mode", context))
        return run_episode(simulator, probes, loop.period, 40, **stop)

    whole, first = episode(), episode(stop_after_switches=1)
    switch = int(np.argmax(whole.modes != whole.modes[0]))
    assert 0 < switch < 39 and len(first) == switch + 1
    assert len(first.states) == len(first.actions) == len(first.modes) == switch + 1
    np.testing.assert_array_equal(first.states, whole.states[:switch + 1])
    np.testing.assert_array_equal(first.actions, whole.actions[:switch + 1])
    assert list(first.modes) == list(system.switch(first.states))
    with pytest.raises(ValueError, match="at least one control period, got 0"):
        run_episode(Simulator(loop.diagram), EpisodeProbes(*(lambda: None,) * 3), loop.period, 0)
