"""Saturated balance certificate, swing-up energy check and arm certificates (small, fast cases)."""

import math

import numpy as np
import pytest

from sdn_drake.analysis.arm_certificate import certify_arm_goals
from sdn_drake.analysis.saturated_certificate import (
    CertificationFailed, SaturatedCertificateOptions, certify_saturated_balance,
    check_boundary_convergence, true_region_of_attraction, validate_decrease)
from sdn_drake.analysis.swing_up_certificate import SwitchingLaws, certify_swing_up
from sdn_drake.pendulum import GYM_PENDULUM, PendulumSpec
from sdn_drake.systems.teacher import BALANCE, EnergyTeacherGains, teacher_mode

FAST = SaturatedCertificateOptions(iterations=3)
TEACHER = EnergyTeacherGains()


@pytest.fixture(scope="module")
def teacher_certificate():
    return certify_saturated_balance(TEACHER.balance_kp, TEACHER.balance_kd, GYM_PENDULUM,
                                     options=FAST)


def test_teacher_gains_are_certified_with_saturation(teacher_certificate):
    cert = teacher_certificate
    assert cert.level > 0 and set(cert.statuses.values()) == {"Solved"}
    assert validate_decrease(cert)["all_decreasing"]
    # the region reaches into saturation: some certified states have |kp e + kd w| > limit
    edge = cert.boundary(90)
    e = np.mod(edge[:, 0], 2 * math.pi) - math.pi
    assert np.max(np.abs(TEACHER.balance_kp * e + TEACHER.balance_kd * edge[:, 1])) > 2.0 + 0.1
    # every certified state the dense simulation sees converges (the proof is not vacuous)
    e, w = np.meshgrid(np.linspace(-1.2, 1.2, 41), np.linspace(-6, 6, 41))
    states = np.stack([e.ravel() + math.pi, w.ravel()], axis=1)
    inside = cert.contains(states)
    assert inside.sum() > 50
    assert true_region_of_attraction(cert.kp, cert.kd, states[inside], duration=6.0).all()


def test_boundary_states_converge_in_drake(teacher_certificate):
    check = check_boundary_convergence(teacher_certificate, samples=8)
    assert check.all_converged, check.to_dict()


def test_contains_agrees_with_v_below_level(teacher_certificate):
    cert = teacher_certificate
    rng = np.random.default_rng(1)
    states = np.stack([rng.uniform(-math.pi, 3 * math.pi, 200), rng.uniform(-8, 8, 200)], 1)
    inside = cert.contains(states)
    e_var, w_var = cert.variables
    expression = cert.lyapunov.ToExpression()
    for x, flag in zip(states, inside):
        e = (x[0] % (2 * math.pi)) - math.pi
        v = expression.Evaluate({e_var: e, w_var: x[1]})
        assert flag == (abs(e) < cert.angle_bound and v <= cert.level)
    assert cert.contains(states.reshape(10, 20, 2)).shape == (10, 20)


def test_unstable_law_fails_and_weak_law_shrinks(teacher_certificate):
    with pytest.raises(CertificationFailed):      # 15 + 3 kp > 0: upright is unstable
        certify_saturated_balance(-4.0, -2.0, options=FAST)
    # a quarter of the torque holds only |sin e| <= 0.1 against gravity: fail or shrink
    weak_actuator = PendulumSpec(torque_limit=0.5)
    try:
        weak = certify_saturated_balance(TEACHER.balance_kp, TEACHER.balance_kd, weak_actuator,
                                         options=FAST)
    except CertificationFailed:
        return
    assert weak.area < 0.3 * teacher_certificate.area


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="kd"):
        certify_saturated_balance(-10.0, 0.0)
    with pytest.raises(ValueError, match="lyapunov_degree"):
        SaturatedCertificateOptions(lyapunov_degree=5)
    with pytest.raises(ValueError, match="target_states"):
        certify_saturated_balance(-10.0, -2.0, target_states=np.zeros(3))


def test_swing_up_energy_check_on_the_teacher():
    laws = [(0.0, TEACHER.pump_kd), (0.0, -TEACHER.spin_kd),
            (TEACHER.balance_kp, TEACHER.balance_kd)]
    result = certify_swing_up(SwitchingLaws(teacher_mode, laws, BALANCE), cells=60,
                              simulation_grid=9, horizon=12.0)
    # the teacher switches pump/spin exactly at E = 0: no cell drives E the wrong way
    assert result.cells_violating == 0, result.reason
    # its pump law holds the hanging rest: an equilibrium outside the switch set, repelling
    assert any(f["repelling"] for f in result.fixed_points)
    # a pump law of the wrong sign must be caught
    wrong = certify_swing_up(SwitchingLaws(teacher_mode, [(0.0, -1.0)] + laws[1:], BALANCE),
                             cells=60, simulation_grid=5, horizon=5.0)
    assert wrong.verdict == "failed" and wrong.cells_violating > 0


def test_arm_goals_global_quadratic_certificate():
    rows = certify_arm_goals([-4.0, -9.0], [-4.0, -6.0], [[0.1, 0.2], [0.3, -0.4]])
    assert all(r.verdict.startswith("certified (global") for r in rows)
    assert certify_arm_goals([1.0], [-1.0], [[0.0]])[0].verdict == "failed"
