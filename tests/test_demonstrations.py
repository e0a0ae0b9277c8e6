import numpy as np
import pytest

from sdn_drake.demonstrations import DemonstrationError, Demonstrations
from sdn_drake.diagrams.pendulum import record_demonstrations
from sdn_drake.systems import PendulumEnergyTeacher


def _demos():
    return record_demonstrations(PendulumEnergyTeacher(action_noise=0.05), 120, seed=3,
                                 episode_steps=40, metadata={"seed": 3})


def test_recording_is_reproducible_and_round_trips(tmp_path):
    a, b = _demos(), _demos()
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.actions, b.actions)
    assert len(a) == 120 and a.episode.max() == 2 and a.num_episodes == 3
    np.testing.assert_allclose(a.time[:3], [0.0, 0.05, 0.1])
    path = tmp_path / "d.npz"
    a.save(path)
    c = Demonstrations.load(path)
    np.testing.assert_array_equal(c.states, a.states)
    np.testing.assert_array_equal(c.teacher_mode, a.teacher_mode)
    assert c.images is None and c.metadata == {"seed": 3}


def test_images_round_trip_and_select(tmp_path):
    rng = np.random.default_rng(0)
    images = rng.integers(0, 255, (6, 4, 4, 3), dtype=np.uint8)
    d = Demonstrations.from_arrays(rng.normal(size=(6, 2)), rng.normal(size=6), 0.1,
                                   episode=[0, 0, 0, 1, 1, 1], images=images)
    np.testing.assert_allclose(d.time, [0, 0.1, 0.2, 0, 0.1, 0.2])
    d.save(tmp_path / "i.npz")
    e = Demonstrations.load(tmp_path / "i.npz")
    np.testing.assert_array_equal(e.images, images)
    second = e.select(slice(3, None))
    assert len(second) == 3 and second.images.shape == (3, 4, 4, 3)


def test_noise_makes_actions_differ_from_the_noise_free_law():
    d = _demos()
    quiet = record_demonstrations(PendulumEnergyTeacher(), 40, seed=3, episode_steps=40)
    assert not np.allclose(d.actions[:40, 0], quiet.actions[:, 0])


def test_nan_and_corrupt_files_are_rejected(tmp_path):
    d = _demos()
    states = d.states.copy()
    states[7, 1] = np.nan
    with pytest.raises(DemonstrationError, match="row 7"):
        Demonstrations(states, d.actions, d.time, d.episode)
    path = tmp_path / "d.npz"
    d.save(path)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(DemonstrationError, match="corrupt"):
        Demonstrations.load(path)
    with pytest.raises(DemonstrationError, match="no such"):
        Demonstrations.load(tmp_path / "missing.npz")


def test_extras_are_selected_concatenated_saved_and_checked(tmp_path):
    def part(episode, lid):
        return Demonstrations(np.zeros((3, 2)), np.zeros((3, 1)), [0.0, 0.1, 0.2],
                              [episode] * 3, teacher_mode=[0, 0, 1],
                              extras={"lid_angle": np.array(lid, dtype=float)})
    joined = Demonstrations.concatenate([part(0, [1, 2, 3]), part(1, [4, 5, 6])])
    np.testing.assert_array_equal(joined.extras["lid_angle"], [1, 2, 3, 4, 5, 6])
    np.testing.assert_array_equal(joined.episode, [0, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(joined.select(joined.episode == 1).extras["lid_angle"],
                                  [4, 5, 6])
    joined.save(tmp_path / "d.npz")
    loaded = Demonstrations.load(tmp_path / "d.npz")
    np.testing.assert_array_equal(loaded.extras["lid_angle"], joined.extras["lid_angle"])
    with pytest.raises(DemonstrationError, match=r"extras\['lid_angle'\] has shape"):
        Demonstrations(np.zeros((3, 2)), np.zeros((3, 1)), [0, 1, 2], [0, 0, 0],
                       extras={"lid_angle": np.zeros(2)})
    with pytest.raises(DemonstrationError, match="different extras"):
        Demonstrations.concatenate([part(0, [1, 2, 3]), _demos()])
    with pytest.raises(DemonstrationError, match="images is present in some parts only"):
        Demonstrations.concatenate([
            Demonstrations(np.zeros((1, 2)), np.zeros((1, 1)), [0], [0],
                           images=np.zeros((1, 2, 2, 3), np.uint8)),
            Demonstrations(np.zeros((1, 2)), np.zeros((1, 1)), [0], [1])])
