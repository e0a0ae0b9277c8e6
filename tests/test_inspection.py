import dataclasses
import math

import numpy as np
import pytest

import sdn_drake
from sdn_drake.checkpoint import CheckpointError
from sdn_drake.demonstrations import DemonstrationError, Demonstrations
from sdn_drake.diagrams.inspection import (DEFAULT_INSPECTION, ToolKinematics,
                                           build_inspection_diagram, inspection_goals,
                                           project_to_image, run_inspection)
from sdn_drake.features import ImageEncoderSpec
from sdn_drake.models.io import save_model
from sdn_drake.models.networks import SwitchingDensityNetwork
from sdn_drake.models.training import train_sdn
from sdn_drake.systems import PolicyController
from sdn_drake.systems.inspection_teacher import InspectionTeacher
from sdn_drake.systems.learned import SdnController
from sdn_drake.tasks.inspection import (goals_recovered, goals_reached_in_order,
                                        inspection_sdn_config)

SPEC = DEFAULT_INSPECTION
TWO_GOALS = dataclasses.replace(SPEC, components=SPEC.components[:2])


def test_forward_kinematics_matches_hand_computation():
    fk = ToolKinematics()
    reach = 0.1 + 0.4 + 0.321 + 0.18          # shoulder offset + upper arm + forearm + tool
    lift, pan, shoulder = 0.1, math.pi / 2, 0.3
    # pan = pi/2 turns the straight arm from +x to +y
    q = np.array([lift, pan, 0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(fk(q)[0], [-0.05, -0.188 + reach, 0.739675 + lift], atol=1e-9)
    # shoulder lift about y pitches the rest of the arm down by its angle
    q = np.array([lift, 0, shoulder, 0, 0, 0, 0, 0])
    start = np.array([-0.05 + 0.1, -0.188, 0.739675 + lift])
    arm = reach - 0.1
    np.testing.assert_allclose(fk(q)[0], start + arm * np.array([math.cos(shoulder), 0,
                                                                 -math.sin(shoulder)]),
                               atol=1e-9)


def test_goals_put_the_tool_above_the_components():
    fk = ToolKinematics()
    tips = fk(inspection_goals(SPEC))
    for tip, c in zip(tips, SPEC.components):
        np.testing.assert_allclose(tip, [*c.xy, SPEC.table_height + SPEC.hover_height],
                                   atol=2e-3)


@pytest.fixture(scope="module")
def two_goal_tour():
    goals = inspection_goals(TWO_GOALS)
    handles = build_inspection_diagram(InspectionTeacher(TWO_GOALS, goals), TWO_GOALS)
    return goals, run_inspection(handles, 1000, stop_after_switches=6)


def test_camera_sees_the_arm_where_it_is(two_goal_tour):
    goals, rec = two_goal_tour
    first = rec.images[0].astype(int)
    later = rec.images[len(rec.images) // 3].astype(int)
    assert first.std() > 10                                   # not a blank image
    changed = np.abs(first - later).sum(-1) > 30
    assert changed.sum() > 20                                 # the arm moved in the image
    rows, cols = np.nonzero(changed)
    u, v = project_to_image(ToolKinematics()(rec.states[0, :8])[0], SPEC)
    assert cols.min() - 4 <= u <= cols.max() + 4 and rows.min() - 4 <= v <= rows.max() + 4


def test_recording_follows_the_tour_and_round_trips(two_goal_tour, tmp_path):
    goals, rec = two_goal_tour
    modes = rec.teacher_mode
    assert np.all(np.diff(modes[np.r_[True, np.diff(modes) != 0]]) != 0)
    assert set(np.unique(modes)) == {0, 1}
    path = tmp_path / "d.npz"
    rec.save(path)
    data = Demonstrations.load(path)
    np.testing.assert_array_equal(data.images, rec.images)
    np.testing.assert_array_equal(data.actions, rec.actions)
    np.testing.assert_array_equal(data.teacher_mode, modes)


def test_corrupt_or_bad_dataset_raises_clear_error(two_goal_tour, tmp_path):
    goals, rec = two_goal_tour
    path = tmp_path / "d.npz"
    rec.save(path)
    path.write_bytes(path.read_bytes()[:300])
    with pytest.raises(DemonstrationError, match="corrupt"):
        Demonstrations.load(path)
    states = rec.states.copy()
    states[3, 2] = np.nan
    with pytest.raises(DemonstrationError, match="NaN"):
        dataclasses.replace(rec, states=states)
    with pytest.raises(DemonstrationError, match="uint8"):
        dataclasses.replace(rec, images=rec.images.astype(float) / 255)


@pytest.mark.slow
def test_quick_training_recovers_two_goals_and_runs_in_drake(two_goal_tour, tmp_path):
    goals, rec = two_goal_tour
    family = TWO_GOALS.law_family()
    model, _ = train_sdn(rec, family, ImageEncoderSpec(),
                         inspection_sdn_config(num_modes=2, epochs=15), seed=0)
    assert goals_recovered(model.mode_table().numpy(), goals) == 2
    path = tmp_path / "sdn.npz"
    save_model(model, path)
    policy = sdn_drake.load(path)
    # the Drake controller and the plain-Python policy agree, frame by frame
    handles = build_inspection_diagram(SdnController(path), TWO_GOALS)
    loop = run_inspection(handles, 80)
    for state, image, action in zip(loop.states, loop.images, loop.actions):
        np.testing.assert_allclose(policy.act(state, image)[0], action, atol=1e-9)


def test_goals_reached_in_order_counts_the_tour():
    goals = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    path = np.array([[0.0, 0.0], [0.5, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 0.0], [1.0, 1.0]])
    states = np.hstack([path, np.zeros_like(path)])
    count, sequence = goals_reached_in_order(states, goals, 0.01)
    assert sequence == [0, 1, 2, 0, 2] and count == 4          # 0, 1, 2, 0 follow the tour
    shifted = np.hstack([path[[3, 0, 2, 3]], np.zeros((4, 2))])
    assert goals_reached_in_order(shifted, goals, 0.01) == (4, [2, 0, 1, 2])   # starts at 2


def test_image_policy_rejects_wrong_image(tmp_path):
    family = TWO_GOALS.law_family()
    save_model(SwitchingDensityNetwork(ImageEncoderSpec(), family, 2), tmp_path / "m.npz")
    policy = sdn_drake.load(tmp_path / "m.npz")
    with pytest.raises(ValueError, match="image must be"):
        policy.law_parameters(np.zeros((32, 32, 3), np.uint8))
    for wrong in (np.zeros((64, 64, 3)), np.zeros((64, 64, 3), np.uint16)):   # float, uint16
        with pytest.raises(ValueError, match="image must be uint8"):
            policy.mode(wrong)
    with pytest.raises(ValueError, match="pass image"):
        policy.act(np.zeros(16))
    with pytest.raises(ValueError, match="image model"):
        policy.action(np.zeros(16))
    with pytest.raises(CheckpointError, match="image"):
        PolicyController(tmp_path / "m.npz")
    p = policy.switch_probabilities(np.zeros((3, 64, 64, 3), np.uint8))
    np.testing.assert_allclose(p.sum(-1), 1.0)


def test_image_training_is_reproducible(two_goal_tour):
    _, rec = two_goal_tour
    family = TWO_GOALS.law_family()
    config = inspection_sdn_config(num_modes=2, epochs=2)
    tables = [train_sdn(rec.select(slice(0, 80)), family, ImageEncoderSpec(), config,
                        seed=3)[0].mode_table().numpy() for _ in range(2)]
    np.testing.assert_array_equal(tables[0], tables[1])
