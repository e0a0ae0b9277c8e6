"""Per-mode analysis of an identified controller on the user's plant (from its model file).

Every mode's law is held fixed around the MultibodyPlant in continuous time
(:func:`~sdn_drake.diagrams.fixed_mode.mode_closed_loop`, which converts to AutoDiff): its
equilibria near the law's reference (a PID law's setpoint, offset by gravity for a torque law
without gravity compensation; a linear family's reference state, its energy reference and the
state at rest at zero), Drake's ``Linearize`` there, the eigenvalues and a verdict, whether the
switch would keep that mode active at its own equilibrium (a mode of a tour hands over before
arriving), and, for a stable mode the switch keeps, a region of attraction certified by sums
of squares (Drake's MathematicalProgram) for a cubic model of the loop and checked by
simulating the true loop from its boundary (:func:`region_of_attraction`). Underactuated plants are analysed the
same way.
"""

import itertools
import math

import numpy as np
from pydrake.solvers import CsdpSolver, MathematicalProgram
from pydrake.symbolic import Polynomial, Variables
from pydrake.systems.analysis import Simulator
from pydrake.systems.primitives import Linearize
from scipy.linalg import solve_continuous_lyapunov

from sdn_drake.analysis.stability import classify, find_equilibrium, linearize_closed_loop
from sdn_drake.diagrams.fixed_mode import mode_closed_loop
from sdn_drake.drake_log import drake_info_held_back
from sdn_drake.linear_laws import LinearLawFamily
from sdn_drake.policy import Policy

SPEED_BOUND = 1e-6        # rad/s: an equilibrium is at rest
MODEL_BOX = 0.5
"""Half-width of the box about an equilibrium (rad or m; rad/s or m/s) over which the cubic
model of the loop is fitted and trusted."""
MAX_ROA_STATES = 6
"""Regions of attraction are certified for plants of at most this many states."""
CHECK_SECONDS = 10.0
CONVERGED = 1e-2          # |x - x*| (max over the state) at the end of a check


def _no_parameters(diagram, context):
    """The plant's own parameters (from the model file) are used as they are."""


def _guesses(policy: Policy, mode: int) -> list[np.ndarray]:
    """Where to look for the mode's equilibria: a PID law's reference at rest; a linear
    family's reference state, energy reference and rest at zero."""
    family = policy.family
    n = family.num_joints
    if isinstance(family, LinearLawFamily):
        found = [family.reference_state, np.asarray(family.energy_reference or
                                                    family.reference_state, float),
                 np.zeros(2 * n)]
    else:
        reference = np.asarray(policy.parameters(mode)["reference"], float)
        found = [np.concatenate([reference, np.zeros(n)])]
    unique = []
    for guess in found:
        if not any(np.allclose(guess, other) for other in unique):
            unique.append(np.concatenate([guess[:n], np.zeros(n)]))
    return unique


def _equilibria(diagram, guesses, num_joints: int) -> list[np.ndarray]:
    found = []
    for guess in guesses:
        lower = np.concatenate([guess[:num_joints] - math.pi, np.full(num_joints, -SPEED_BOUND)])
        upper = np.concatenate([guess[:num_joints] + math.pi, np.full(num_joints, SPEED_BOUND)])
        equilibrium = find_equilibrium(diagram, _no_parameters, guess, lower, upper)
        if equilibrium is not None and not any(np.allclose(equilibrium, other, atol=1e-6)
                                               for other in found):
            found.append(equilibrium)
    return found


def analyse_mode(model, policy: Policy, mode: int, certify: bool = True) -> dict:
    """Mode ``mode``'s equilibria (the first is the row's), Linearize's eigenvalues (1/s) and
    verdict there, whether the switch keeps the mode there, and (``certify``, stable and kept)
    a region of attraction; JSON-ready."""
    family = policy.family
    params = policy.parameters(mode)
    n = family.num_joints
    diagram = mode_closed_loop(model, policy, mode)
    guesses = _guesses(policy, mode)
    reference = guesses[0][:n]
    row = {"mode": mode, "reference": reference.tolist()}
    if not isinstance(family, LinearLawFamily):
        row["gains"] = {"kp": np.asarray(params["kp"]).tolist(),
                        "kd": np.asarray(params["kd"]).tolist()}
    row.update({"equilibrium": None, "offset_from_reference": None, "eigenvalues": None,
                "max_real_eigenvalue": None, "region_of_attraction": None,
                "other_equilibria": [],
                "verdict": "no equilibrium found within pi of the reference"})
    equilibria = _equilibria(diagram, guesses, n)
    if not equilibria:
        return row
    rows = [_equilibrium_row(diagram, policy, mode, x) for x in equilibria]
    first = rows[0]
    row.update(first)
    row["offset_from_reference"] = (np.asarray(first["equilibrium"][:n]) - reference).tolist()
    row["other_equilibria"] = rows[1:]
    if certify and first["verdict"] == "asymptotically stable" \
            and first.get("mode_active_at_equilibrium") is not False \
            and 2 * n <= MAX_ROA_STATES:
        row["region_of_attraction"] = region_of_attraction(model, policy, mode,
                                                           np.asarray(first["equilibrium"]))
    return row


def _equilibrium_row(diagram, policy: Policy, mode: int, equilibrium) -> dict:
    a = linearize_closed_loop(diagram, _no_parameters, equilibrium)
    eig = np.linalg.eigvals(a)
    active = policy.mode(equilibrium) if policy.observation == "state" else None
    return {"equilibrium": equilibrium.tolist(),
            "eigenvalues": [[float(e.real), float(e.imag)] for e in eig],
            "max_real_eigenvalue": float(np.max(eig.real)), "verdict": classify(eig),
            "mode_active_at_equilibrium": None if active is None else bool(active == mode),
            "switch_mode_at_equilibrium": None if active is None else int(active)}


def analyse_plant_modes(model, policy: Policy, certify: bool = True) -> dict:
    """Every mode of an SDN on the plant of ``model``: the content of ``stability.json``."""
    return {"plant": str(model), "actuation": policy.family.actuation,
            "joints": policy.num_joints, "actuators": policy.family.num_actions,
            "modes": [analyse_mode(model, policy, k, certify) for k in range(policy.num_modes)],
            "notes": "Each mode's law held fixed around the plant in continuous time "
                     "(ContinuousLawController, which converts to AutoDiff; InverseDynamics "
                     "for acceleration laws); equilibria by MathematicalProgram near the "
                     "reference; eigenvalues of Drake's Linearize there (1/s). A region of "
                     "attraction {V <= level} (V a quadratic form in the offsets from the "
                     "equilibrium) is certified by sums of squares for a cubic model of the "
                     f"unsaturated loop fitted over the box |offset| <= {MODEL_BOX}, shrunk "
                     "into that box and to where the law does not saturate, and checked by "
                     "simulating the true loop (saturated, the switch choosing the mode) from "
                     "its boundary."}


# --------------------------------------------------------------------------- regions
def _monomials(size: int):
    """Exponent tuples of the quadratic and cubic monomials in ``size`` variables."""
    return [combo for degree in (2, 3)
            for combo in itertools.combinations_with_replacement(range(size), degree)]


def cubic_model(diagram, equilibrium, box: float = MODEL_BOX, samples: int = 600,
                seed: int = 0):
    """(A, coefficients (outputs, monomials), monomials, relative fit error): the loop's
    dynamics about ``equilibrium`` as f(x* + z) = A z + sum_m c_m m(z), A from ``Linearize``
    (exact) and the quadratic and cubic coefficients by least squares on the loop's
    derivatives at ``samples`` offsets uniform in the box |z_i| <= ``box``."""
    context = diagram.CreateDefaultContext()
    context.SetContinuousState(equilibrium)
    a = Linearize(diagram, context, equilibrium_check_tolerance=1e-6).A()
    size = len(equilibrium)
    offsets = np.random.default_rng(seed).uniform(-box, box, (samples, size))
    derivatives = []
    for z in offsets:
        context.SetContinuousState(equilibrium + z)
        derivatives.append(diagram.EvalTimeDerivatives(context).CopyToVector())
    derivatives = np.array(derivatives)
    monomials = _monomials(size)
    design = np.stack([np.prod(offsets[:, list(m)], axis=1) for m in monomials], 1)
    residual = derivatives - offsets @ a.T
    coefficients, *_ = np.linalg.lstsq(design, residual, rcond=None)
    fitted = offsets @ a.T + design @ coefficients
    error = float(np.abs(fitted - derivatives).max() / max(np.abs(derivatives).max(), 1e-12))
    return a, coefficients.T, monomials, error


def region_of_attraction(model, policy: Policy, mode: int, equilibrium, seed: int = 0,
                         boundary_checks: int = 12) -> dict:
    """A region of attraction of mode ``mode`` about its stable ``equilibrium``, certified by
    sums of squares for the cubic model of the unsaturated loop (:func:`cubic_model`,
    :func:`certified_level`) with the Lyapunov function V(z) = z' P z from the linearisation
    (A' P + P A = -I), its level then lowered until the set lies in the model's box and the
    law does not saturate on it (checked on sampled boundary points). Then
    ``boundary_checks`` states on its boundary are simulated for 10 s in the true loop
    (saturated, in continuous time, the switch choosing the mode) and counted as converged
    when within 0.01 of the equilibrium. JSON-ready: ``{x: (x - x*)' P (x - x*) <= level}``,
    its half-widths along each state axis, what limits it, the model's fit error and the
    check."""
    diagram = mode_closed_loop(model, policy, mode, saturate=False)
    a, coefficients, monomials, error = cubic_model(diagram, equilibrium, seed=seed)
    size = len(equilibrium)
    p = solve_continuous_lyapunov(a.T, -np.eye(size))
    result = {"model": "cubic fitted over the box", "box": MODEL_BOX,
              "model_relative_error": error, "certified": False}
    if np.any(np.linalg.eigvalsh(0.5 * (p + p.T)) <= 0):
        result["reason"] = "the linearisation has no positive definite Lyapunov matrix"
        return result
    with drake_info_held_back():
        certified = certified_level(a, coefficients, monomials, p)
    if certified <= 0:
        result["reason"] = "no level of V could be certified for the cubic model"
        return result
    box = _box_level(p, MODEL_BOX)
    level, saturated = _unsaturated_level(policy, mode, (equilibrium, p), min(certified, box),
                                          seed)
    limited_by = "saturation" if saturated else "model box" if box < certified \
        else "sums of squares"
    directions = np.random.default_rng(seed).normal(size=(boundary_checks, size))
    starts = [equilibrium + _on_ellipse(d, p, level) for d in directions]
    converged = [_converges(model, policy, mode, x0, equilibrium) for x0 in starts]
    inverse = np.linalg.inv(p)
    result.update({
        "certified": True, "lyapunov_matrix": p.tolist(), "level": level,
        "certified_level": certified, "limited_by": limited_by,
        "half_widths": [float(math.sqrt(level * inverse[i, i])) for i in range(size)],
        "boundary_checks": len(converged), "boundary_converged": int(sum(converged))})
    return result


SOS_MARGIN = 1e-3
"""V' <= -SOS_MARGIN |z|^2 is what the certificate requires on the set."""


def certified_level(a, coefficients, monomials, p, bisections: int = 20) -> float:
    """The largest rho (to ``bisections`` halvings) for which sums of squares prove
    V' < 0 on {0 < V(z) <= rho} for the model z' = A z + sum_m c_m m(z), V = z' P z: the
    S-procedure -V' - SOS_MARGIN |z|^2 - lambda(z) (rho - V) SOS with lambda SOS of degree 2
    (Drake's MathematicalProgram with CSDP, in coordinates where V = |w|^2). 0 when no level
    is proved."""
    size = len(p)
    # In coordinates w with z = T w and V = |w|^2 (T = L^-T, P = L L'), the program is well
    # scaled whatever the shape of P.
    transform = np.linalg.inv(np.linalg.cholesky(p)).T
    solver = CsdpSolver()

    def proved(rho: float) -> bool:
        with np.errstate(invalid="ignore"):      # Drake's symbolic arithmetic (NaN-boxed)
            return solver.Solve(program(rho)).is_success()

    def program(rho: float) -> MathematicalProgram:
        prog = MathematicalProgram()
        w = prog.NewIndeterminates(size, "w")
        z = transform @ w
        f = [sum(a[i, j] * z[j] for j in range(size))
             + sum(c * np.prod([z[k] for k in m]) for c, m in zip(coefficients[i], monomials))
             for i in range(size)]
        derivative = sum(2 * (p[i] @ z) * f[i] for i in range(size))
        multiplier, _ = prog.NewSosPolynomial(Variables(w), 2)
        prog.AddSosConstraint(Polynomial(-derivative - SOS_MARGIN * (z @ z), w)
                              - multiplier * Polynomial(rho - w @ w, w))
        return prog

    low, high = 0.0, 1.0
    while proved(high):
        low, high = high, 2 * high
        if high > 1e6:
            return low
    for _ in range(bisections):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if proved(middle) else (low, middle)
    return low


def _box_level(p, box: float) -> float:
    """The largest level with {z' P z <= level} inside |z_i| <= box: min_i box^2 / (P^-1)_ii."""
    inverse = np.linalg.inv(p)
    return float(min(box ** 2 / inverse[i, i] for i in range(len(p))))


def _on_ellipse(direction, p, level):
    direction = np.asarray(direction, float)
    return direction * math.sqrt(level / float(direction @ p @ direction))


def _unsaturated_level(policy, mode, ellipse, level, seed, points: int = 400):
    """(level, lowered): the largest level not above ``level`` at which the law does not
    saturate on sampled points of the boundary of the set {x: (x - x*)' P (x - x*) <= level}
    (``ellipse``: x*, P), halved until none does."""
    equilibrium, p = ellipse
    limits = policy.family.limit_vector
    if limits is None:
        return level, False
    law = policy.parameters(mode)
    n = policy.num_joints
    directions = np.random.default_rng(seed + 1).normal(size=(points, len(equilibrium)))
    lowered = False
    for _ in range(60):
        states = np.array([equilibrium + _on_ellipse(d, p, level) for d in directions])
        u = policy.family.action_mean(law, states[:, :n], states[:, n:])
        if np.all(np.abs(u) < limits):
            return level, lowered
        level, lowered = level / 2, True
    return level, lowered


def _converges(model, policy, mode, initial_state, equilibrium) -> bool:
    """Whether the true loop (saturated, continuous time, the switch choosing the mode; an
    image switch cannot, so there the mode is held) reaches the equilibrium within CONVERGED
    from ``initial_state`` in CHECK_SECONDS."""
    diagram = mode_closed_loop(model, policy, None if policy.observation == "state" else mode)
    simulator = Simulator(diagram)
    simulator.get_mutable_context().SetContinuousState(initial_state)
    try:
        simulator.AdvanceTo(CHECK_SECONDS)
    except RuntimeError:
        return False
    x = simulator.get_context().get_continuous_state_vector().CopyToVector()
    error = x - equilibrium
    wrap = np.concatenate([policy.family.wrap_mask, np.zeros(policy.num_joints, bool)])
    error[wrap] = (error[wrap] + math.pi) % (2 * math.pi) - math.pi
    return bool(np.abs(error).max() < CONVERGED)
