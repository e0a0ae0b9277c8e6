"""Per-goal stability of the inspection arm's learned laws (Drake Linearize at each goal)."""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import AffineSystem

from sdn_drake.analysis.stability import classify, linearize_closed_loop
from sdn_drake.diagrams.inspection import load_arm
from sdn_drake.laws import PidLawFamily


def goal_closed_loop(family: PidLawFamily, goal):
    """Arm (with gravity) + InverseDynamics + the PD law towards ``goal``, from Drake primitives
    only (AutoDiff-convertible)."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0))
    load_arm(plant)
    plant.Finalize()
    n = plant.num_positions()
    kp, kd = family.default("kp"), family.default("kd")
    law = builder.AddSystem(AffineSystem(np.zeros((0, 0)), np.zeros((0, 2 * n)), np.zeros(0),
                                         np.zeros((n, 0)), np.hstack([np.diag(kp), np.diag(kd)]),
                                         -kp * np.asarray(goal, float)))
    inverse_dynamics = builder.AddSystem(InverseDynamics(
        plant, InverseDynamics.InverseDynamicsMode.kInverseDynamics))
    builder.Connect(plant.get_state_output_port(), law.get_input_port())
    builder.Connect(plant.get_state_output_port(),
                    inverse_dynamics.get_input_port_estimated_state())
    builder.Connect(law.get_output_port(), inverse_dynamics.get_input_port_desired_acceleration())
    builder.Connect(inverse_dynamics.get_output_port_generalized_force(),
                    plant.get_applied_generalized_force_input_port())
    return builder.Build()


def goal_stability(family: PidLawFamily, goals) -> list[dict]:
    """For every learned goal: eigenvalues of Drake's linearisation at (goal, 0) and a verdict."""
    rows = []
    for k, goal in enumerate(np.asarray(goals, float)):
        diagram = goal_closed_loop(family, goal)
        a = linearize_closed_loop(diagram, lambda d, c: None,
                                  np.concatenate([goal, np.zeros(len(goal))]))
        eig = np.linalg.eigvals(a)
        rows.append({"mode": k, "goal": goal.tolist(),
                     "max_real_eigenvalue": float(np.max(eig.real)),
                     "eigenvalues": [[float(e.real), float(e.imag)] for e in eig],
                     "verdict": classify(eig)})
    return rows
