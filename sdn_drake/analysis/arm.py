"""Per-goal stability of the inspection arm's learned laws (Drake Linearize at each goal)."""

import numpy as np

from sdn_drake.analysis.arm_certificate import certify_arm_goals
from sdn_drake.analysis.stability import classify, linearize_closed_loop
from sdn_drake.diagrams.fixed_mode import arm_goal_loop
from sdn_drake.laws import PidLawFamily


def goal_stability(family: PidLawFamily, goals) -> list[dict]:
    """For every learned goal: eigenvalues of Drake's linearisation of the arm's closed loop
    (with gravity and InverseDynamics, :func:`~sdn_drake.diagrams.fixed_mode.arm_goal_loop`) at
    (goal, 0), in 1/s, and a verdict."""
    rows = []
    for k, goal in enumerate(np.asarray(goals, float)):
        a = linearize_closed_loop(arm_goal_loop(family, goal), lambda d, c: None,
                                  np.concatenate([goal, np.zeros(len(goal))]))
        eig = np.linalg.eigvals(a)
        rows.append({"mode": k, "goal": goal.tolist(),
                     "max_real_eigenvalue": float(np.max(eig.real)),
                     "eigenvalues": [[float(e.real), float(e.imag)] for e in eig],
                     "verdict": classify(eig)})
    return rows


def goal_certificates(family: PidLawFamily, goals) -> list[dict]:
    """For every learned goal: a quadratic Lyapunov certificate of the computed-torque PD loop
    (:func:`~sdn_drake.analysis.arm_certificate.certify_arm_goals`), with Drake's linearisation
    of the full loop (gravity, InverseDynamics) compared with the ideal linear model."""
    def linearize(goal):
        return linearize_closed_loop(arm_goal_loop(family, goal), lambda d, c: None,
                                     np.concatenate([goal, np.zeros(len(goal))]))
    return [row.to_dict() for row in certify_arm_goals(family.default("kp"),
                                                        family.default("kd"), goals, linearize)]
