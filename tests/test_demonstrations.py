import numpy as np
import pytest

from sdn_drake.demonstrations import DemonstrationError, Demonstrations
from sdn_drake.diagrams.pendulum import record_demonstrations
from sdn_drake.systems import PendulumEnergyTeacher


def _demos():
    states, actions, modes, times, episodes = record_demonstrations(
        PendulumEnergyTeacher(action_noise=0.05), 120, seed=3, episode_steps=40)
    return Demonstrations(states, actions, modes, times, episodes, metadata={"seed": 3})


def test_recording_is_reproducible_and_round_trips(tmp_path):
    a, b = _demos(), _demos()
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.actions, b.actions)
    assert len(a) == 120 and a.episode.max() == 2
    path = tmp_path / "d.npz"
    a.save(path)
    c = Demonstrations.load(path)
    np.testing.assert_array_equal(c.states, a.states)
    np.testing.assert_array_equal(c.teacher_mode, a.teacher_mode)
    assert c.metadata == {"seed": 3}


def test_noise_makes_actions_differ_from_the_noise_free_law():
    d = _demos()
    quiet = record_demonstrations(PendulumEnergyTeacher(), 40, seed=3, episode_steps=40)
    assert not np.allclose(d.actions[:40, 0], quiet[1])


def test_nan_and_corrupt_files_are_rejected(tmp_path):
    d = _demos()
    states = d.states.copy()
    states[7, 1] = np.nan
    with pytest.raises(DemonstrationError, match="row 7"):
        Demonstrations(states, d.actions, d.teacher_mode, d.time, d.episode)
    path = tmp_path / "d.npz"
    d.save(path)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(DemonstrationError, match="corrupt"):
        Demonstrations.load(path)
    with pytest.raises(DemonstrationError, match="no such"):
        Demonstrations.load(tmp_path / "missing.npz")
