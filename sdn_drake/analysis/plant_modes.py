"""Per-mode analysis of an identified controller on the user's plant (from its model file).

Every mode's law is held fixed around the MultibodyPlant
(:func:`~sdn_drake.diagrams.fixed_mode.plant_mode_loop`, Drake primitives only, so it converts
to AutoDiff): where the arm settles under that law (the equilibrium near the law's reference:
for a torque law without gravity compensation, offset from the reference by gravity), Drake's
``Linearize`` there, the eigenvalues and a verdict, and whether the switch would keep that mode
active at its own equilibrium (a mode of a tour hands over before arriving).
"""

import math

import numpy as np

from sdn_drake.analysis.stability import classify, find_equilibrium, linearize_closed_loop
from sdn_drake.diagrams.fixed_mode import plant_mode_loop
from sdn_drake.policy import Policy

SPEED_BOUND = 1e-6        # rad/s: an equilibrium is at rest


def _no_parameters(diagram, context):
    """The plant's own parameters (from the model file) are used as they are."""


def analyse_mode(model, policy: Policy, mode: int) -> dict:
    """The equilibrium of mode ``mode``'s law near its reference, Linearize's eigenvalues
    (1/s) and verdict there; JSON-ready."""
    family = policy.family
    params = policy.parameters(mode)
    n = family.num_joints
    reference = np.asarray(params["reference"], float)
    diagram = plant_mode_loop(model, family, params)
    guess = np.concatenate([reference, np.zeros(n)])
    lower = np.concatenate([reference - math.pi, np.full(n, -SPEED_BOUND)])
    upper = np.concatenate([reference + math.pi, np.full(n, SPEED_BOUND)])
    equilibrium = find_equilibrium(diagram, _no_parameters, guess, lower, upper)
    row = {"mode": mode, "reference": reference.tolist(),
           "gains": {"kp": np.asarray(params["kp"]).tolist(),
                     "kd": np.asarray(params["kd"]).tolist()},
           "equilibrium": None, "offset_from_reference": None, "eigenvalues": None,
           "max_real_eigenvalue": None, "verdict": "no equilibrium found within pi of the "
                                                   "reference"}
    if equilibrium is None:
        return row
    a = linearize_closed_loop(diagram, _no_parameters, equilibrium)
    eig = np.linalg.eigvals(a)
    active = policy.mode(equilibrium) if policy.observation == "state" else None
    row.update({"equilibrium": equilibrium.tolist(),
                "offset_from_reference": (equilibrium[:n] - reference).tolist(),
                "eigenvalues": [[float(e.real), float(e.imag)] for e in eig],
                "max_real_eigenvalue": float(np.max(eig.real)), "verdict": classify(eig),
                "mode_active_at_equilibrium": None if active is None else bool(active == mode),
                "switch_mode_at_equilibrium": None if active is None else int(active)})
    return row


def analyse_plant_modes(model, policy: Policy) -> dict:
    """Every mode of an SDN on the plant of ``model``: the content of ``stability.json``."""
    return {"plant": str(model), "actuation": policy.family.actuation,
            "joints": policy.num_joints,
            "modes": [analyse_mode(model, policy, k) for k in range(policy.num_modes)],
            "notes": "Each mode's law held fixed around the plant (Drake primitives: "
                     "AffineSystem law, Saturation, InverseDynamics for acceleration laws); "
                     "equilibrium by MathematicalProgram near the reference; eigenvalues of "
                     "Drake's Linearize there (1/s). The error is not wrapped in this loop."}
