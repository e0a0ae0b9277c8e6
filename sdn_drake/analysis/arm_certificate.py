"""Per-goal Lyapunov certificates of the inspection arm's computed-torque PD laws.

With exact inverse dynamics the closed loop towards goal g is q_ddot = Kp (q - g) + Kd v (the
law's own sign convention: Kp, Kd negative definite diagonal for a stable law), a *linear*
system. If A = [[0, I], [Kp, Kd]] is Hurwitz, V = x' P x with A' P + P A = -I (Drake's
``RealContinuousLyapunovEquation``) is a *global* quadratic Lyapunov function, so every state
converges to (g, 0). Modelling assumptions under which this holds: the inverse dynamics model is
the plant exactly (masses, inertias, gravity), no torque limits, no joint limits or contacts,
continuous time (the 20 Hz zero-order hold is not covered).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from pydrake.math import RealContinuousLyapunovEquation

ASSUMPTIONS = ("perfect model in the inverse dynamics (the loop is exactly linear), no torque "
               "limits, no joint limits or contacts, continuous time (sampling not covered)")


@dataclass
class GoalCertificate:
    """One goal's verdict: 'certified (global, quadratic)' or 'failed' with the reason."""

    mode: int
    goal: list
    verdict: str
    statement: str
    max_real_eigenvalue: float
    lyapunov_matrix: list | None      # P (2n x 2n) of V = x' P x, x = [q - g, v]
    linearization_matches_model: bool | None

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def certify_arm_goals(kp, kd, goals, linearize: Callable | None = None) -> list[GoalCertificate]:
    """Certificates for every goal.

    Args:
        kp, kd: per-joint gains (n,) of q_ddot_desired = kp (q - g) + kd v (1/s^2, 1/s).
        goals: (K, n) goal positions (rad).
        linearize: optional goal -> A (2n x 2n), Drake's Linearize of the full closed loop at
            (goal, 0), e.g. ``lambda g: linearize_closed_loop(goal_closed_loop(family, g), ...)``;
            when given, A is taken from it and compared with the ideal linear model.
    """
    kp, kd = np.atleast_1d(np.asarray(kp, float)), np.atleast_1d(np.asarray(kd, float))
    goals = np.atleast_2d(np.asarray(goals, float))
    n = len(kp)
    if kd.shape != (n,) or goals.shape[1] != n:
        raise ValueError(f"kp ({kp.shape}), kd ({kd.shape}) and goals ({goals.shape}) must have "
                         f"n = {n} joints")
    ideal = np.block([[np.zeros((n, n)), np.eye(n)], [np.diag(kp), np.diag(kd)]])
    rows = []
    for k, goal in enumerate(goals):
        matches = None
        a = ideal
        if linearize is not None:
            a = np.asarray(linearize(goal), float)
            matches = bool(np.allclose(a, ideal, atol=1e-6))
        eig = np.linalg.eigvals(a)
        worst = float(np.max(eig.real))
        if worst < -1e-9:
            p = RealContinuousLyapunovEquation(a, np.eye(2 * n))
            ok = bool(np.all(np.linalg.eigvalsh(0.5 * (p + p.T)) > 0))
        else:
            p, ok = None, False
        if ok and matches is not False:
            verdict = "certified (global, quadratic)"
            statement = (f"V = x' P x, A' P + P A = -I, x = [q - g, v]: every state converges to "
                         f"the goal, assuming {ASSUMPTIONS}")
        elif ok:
            verdict = "certified locally (linearisation differs from the ideal model)"
            statement = ("Drake's linearisation at the goal is Hurwitz but not the ideal linear "
                         "loop: V certifies a neighbourhood only")
        else:
            verdict = "failed"
            statement = f"the closed loop is not Hurwitz (max real eigenvalue {worst:.3g} 1/s)"
        rows.append(GoalCertificate(k, goal.tolist(), verdict, statement, worst,
                                    None if p is None else p.tolist(), matches))
    return rows
