import math

import numpy as np
import pytest
from pydrake.examples import PendulumPlant

from sdn_drake.diagrams import PendulumClosedLoop, set_pendulum_parameters
from sdn_drake.pendulum import GYM_PENDULUM, upright_error
from sdn_drake.systems import (BALANCE, PUMP, SPIN, EnergyTeacherGains, PendulumEnergyTeacher,
                               teacher_mode)


@pytest.mark.parametrize("theta_up,u", [(0.3, 0.0), (-2.0, 1.5), (3.0, -2.0), (0.0, 0.7)])
def test_angular_acceleration_matches_gym(theta_up, u):
    plant = PendulumPlant()
    context = plant.CreateDefaultContext()
    set_pendulum_parameters(plant, context, GYM_PENDULUM)
    context.SetContinuousState([theta_up + math.pi, 0.4])
    plant.get_input_port(0).FixValue(context, [u])
    derivatives = plant.EvalTimeDerivatives(context).CopyToVector()
    assert derivatives[0] == pytest.approx(0.4)
    assert derivatives[1] == pytest.approx(15.0 * math.sin(theta_up) + 3.0 * u, abs=1e-12)
    spec = GYM_PENDULUM
    assert spec.gravity_coefficient == pytest.approx(15.0)
    assert spec.torque_coefficient == pytest.approx(3.0)


def test_reward_is_gym_reward():
    state = np.array([math.pi + 0.5, 2.0])
    assert GYM_PENDULUM.reward(state, 1.0) == pytest.approx(-(0.25 + 0.4 + 0.001))
    assert upright_error(0.0) == pytest.approx(-math.pi)


def test_teacher_modes_follow_energy_and_balance_region():
    gains = EnergyTeacherGains()
    hanging_slow = [0.1, 0.5]
    over_the_top_fast = [math.pi, 5.0]
    near_upright = [math.pi + 0.05, -0.1]
    assert teacher_mode(hanging_slow, gains) == PUMP
    assert teacher_mode(over_the_top_fast, gains) == SPIN
    assert teacher_mode(near_upright, gains) == BALANCE


def test_rollout_actions_are_the_teacher_law_at_the_logged_states():
    loop = PendulumClosedLoop(PendulumEnergyTeacher())
    r = loop.rollout([0.3, 0.8], steps=60)
    family = GYM_PENDULUM.law_family()
    table = EnergyTeacherGains().mode_parameters(0.0)
    expected = [family.action(family.unpack(table[m]), s[:1], s[1:])[0]
                for s, m in zip(r.states, r.modes)]
    np.testing.assert_allclose(r.actions, expected, atol=1e-12)
    np.testing.assert_array_equal(r.modes, teacher_mode(r.states))


def test_teacher_swings_up_and_balances():
    loop = PendulumClosedLoop(PendulumEnergyTeacher())
    r = loop.rollout([0.0, 0.5])                     # nearly hanging at rest
    assert abs(upright_error(r.states[-1, 0])) < 0.05
    assert set(np.unique(r.modes)) >= {PUMP, BALANCE}


def test_rollout_rejects_bad_initial_state():
    loop = PendulumClosedLoop(PendulumEnergyTeacher())
    with pytest.raises(ValueError, match="initial_state"):
        loop.rollout([0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="initial_state"):
        loop.rollout([float("nan"), 0.0])
