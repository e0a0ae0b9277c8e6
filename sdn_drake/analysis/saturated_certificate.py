"""A region of attraction of the *saturated* balance loop of the pendulum, proved by sums of squares.

The loop certified here is the true continuous-time closed loop of the balance mode, with the
torque limit in the proof::

    e_dot = w,    w_dot = a sin(e) + b (sat(kp e + kd w) - c w),    sat(z) = clip(z, -L, L)

with e = wrap(theta - pi) the upright error (rad), w = theta_dot (rad/s), a = 3 g / (2 l) (1/s^2),
b = 1 / I (1/(kg m^2)), c the joint damping (N m s/rad) and L the torque limit (N m), all taken
from a :class:`~sdn_drake.pendulum.PendulumSpec`.

How the two non-polynomial parts enter the proof (nothing is truncated and trusted):

- **Saturation, exactly.** The state plane is split into the three pieces of ``sat``: the slab
  ``L^2 - z^2 >= 0`` where u = z = kp e + kd w, the half-plane ``z - L >= 0`` where u = +L and
  ``-z - L >= 0`` where u = -L. Each piece gets its own S-procedure condition. V is even and the
  loop is odd (f(-x) = -f(x)), so the condition on the ``u = -L`` piece is the mirror image of the
  ``u = +L`` one and is implied by it; it is not solved twice.
- **Gravity, with a rigorous remainder.** sin(e) = T(e) + r with T the Taylor polynomial of
  order 3 (or 5) and, by Lagrange's remainder, |r| <= |e|^5 / 5! (or |e|^7 / 7!) <= kappa |e| for
  |e| <= E, kappa = E^4 / 5! (or E^6 / 7!). r is an extra indeterminate constrained by
  ``kappa^2 e^2 - r^2 >= 0`` and ``E^2 - e^2 >= 0``: the certificate holds for *every* r in that
  sector, hence for sin itself. The region is confined to |e| < E by requiring V >= level on the
  lines e = +-E (another SOS condition), so the remainder bound is valid wherever it is used.

The certificate, for each piece i with constraints g_i >= 0 (Positivstellensatz form of
"V_dot >= 0 implies V >= level" on the piece)::

    (e^2 + w^2)^d (V - level) - lambda_i V_dot_i - sum_j sigma_ij g_ij   is SOS,
    lambda_i, sigma_ij SOS,   V - eps (e^2 + w^2) SOS,   V(E, w) - level SOS in w.

It follows that V_dot < 0 on {|e| <= E, V <= level} minus the origin, that this set is compact and
forward invariant, and hence a region of attraction of upright (Lyapunov / LaSalle).

V (degree 4 to 8, even polynomial) is found by bilinear alternation: (1) V fixed, the multipliers
and the largest level per constraint family (one SDP each, linear in level); (2) the multipliers
fixed (from a feasibility SDP at 0.97 of that level), a new V certified at that level that pushes
given target states inside (a hinge objective on V at the targets; the targets shape V, they do
not enter the proof). The reported proof is a final set of feasibility SDPs for the best V at
0.99 of its largest level (backed off again until the solver reports 'Solved' for all).

Solver: Clarabel (interior point, in the Drake wheel), for every SDP. Measured on these programs
(degree-6 V, 2 cores): CSDP solved the step-(1) programs faster (0.2-0.6 s against 0.7-2 s) but
step (2) has free variables (V's coefficients), which Drake's CSDP interface removes by a
null-space computation: 83 s, then a solver error. SCS took 40 s on step (2) and its 1e-4
accuracy left the next step (1) infeasible. As every SDP solver, Clarabel returns the Gram
matrices up to its tolerance (1e-8); the reported level is backed off (x0.99) until every proof
SDP reports 'Solved', and ``validate_decrease`` evaluates the true V_dot (exact sin, exact saturation) on a dense sample of the region as an independent check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.examples import PendulumPlant
from pydrake.math import RealContinuousLyapunovEquation
from pydrake.solvers import ClarabelSolver, MathematicalProgram, SolverOptions
from pydrake.symbolic import Expression, MonomialBasis, Polynomial, Variable, Variables
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import AffineSystem, Linearize

from sdn_drake.analysis.stability import rk4_step
from sdn_drake.checks import Checked, at_least, one_of, positive, require
from sdn_drake.diagrams.pendulum import set_pendulum_parameters
from sdn_drake.pendulum import GYM_PENDULUM, PendulumSpec

SPEED_SCALE = 4.0            # rad/s: the SDPs use s = w / SPEED_SCALE
PROOF_BACKOFF = 0.99         # the proved level is this fraction of the largest one (and again)
BACKOFF = 0.97               # step (2) works at this fraction of the certified level
CONVERGED_TOLERANCE = 1e-2   # rad and rad/s: a simulated state counts as converged to upright


class CertificationFailed(RuntimeError):
    """No region of attraction could be certified; the message says why."""


@dataclass(frozen=True)
class SaturatedCertificateOptions(Checked):
    """Settings of the SOS search.

    Attributes:
        lyapunov_degree: degree of V (even, 4 to 8).
        angle_bound: E (rad), the region is confined to |e| < E; the remainder sector constant
            kappa grows like E^4 (order 3) or E^6 (order 5).
        taylor_order: 3 or 5, the order of the polynomial part of sin(e).
        iterations: at most this many V/multiplier alternations.
        tolerance: stop when the target hinge objective improves by less than this fraction.
        positivity: eps in V - eps (e^2 + w^2) SOS (1/(rad^2) units of V).
        target_samples: how many default target states (the unsaturated slab) when none are given.
        multiplier_degree: at most this degree for the S-procedure multipliers sigma (even).
    """

    lyapunov_degree: int = 6
    angle_bound: float = 1.2
    taylor_order: int = 3
    iterations: int = 12
    tolerance: float = 1e-3
    positivity: float = 1e-4
    target_samples: int = 400
    multiplier_degree: int = 4

    def validate(self):
        one_of(self, "lyapunov_degree", (4, 6, 8))
        one_of(self, "taylor_order", (3, 5))
        require(self, 0.0 < self.angle_bound < math.pi, "angle_bound", "in (0, pi) rad")
        at_least(self, 1, "iterations", "target_samples")
        positive(self, "tolerance", "positivity")
        require(self, self.multiplier_degree >= 0 and self.multiplier_degree % 2 == 0,
                "multiplier_degree", "even and >= 0")

    @property
    def sector(self) -> float:
        """kappa: |sin(e) - T(e)| <= kappa |e| for |e| <= angle_bound (Lagrange remainder)."""
        n = self.taylor_order + 2
        return self.angle_bound ** (n - 1) / math.factorial(n)


@dataclass
class SaturatedBalanceCertificate:
    """{x : |e| < angle_bound and V(e, w) <= level}: a proved region of attraction of upright for
    the saturated continuous-time balance loop (e = wrap(theta - pi) in rad, w = theta_dot in
    rad/s; states are Drake's [theta, theta_dot] with theta = 0 hanging).

    Attributes:
        lyapunov: V as a ``pydrake.symbolic.Polynomial`` in ``variables`` = (e, w).
        level: the certified level of V (dimensionless; V is normalised by the search).
        angle_bound: E (rad).
        limited_by: which condition sets the level: 'unsaturated piece', 'saturated piece' or
            'angle bound (Taylor remainder)'.
        levels: the largest level each condition family allows.
        area: area of the region in the (theta, theta_dot) plane (rad^2/s).
        kp, kd: the balance law (N m/rad, N m s/rad); torque_limit (N m).
        solver: name of the SDP solver; statuses: its status on each SDP of the proof;
            history: per iteration levels and target objective.
    """

    lyapunov: Polynomial
    variables: tuple
    level: float
    angle_bound: float
    limited_by: str
    levels: dict
    area: float
    kp: float
    kd: float
    torque_limit: float
    taylor_order: int
    sector: float
    solver: str
    statuses: dict = field(default_factory=dict)
    history: list = field(default_factory=list)

    def _offsets(self, states) -> tuple[np.ndarray, np.ndarray, tuple]:
        states = np.asarray(states, dtype=float)
        if states.shape[-1:] != (2,):
            raise ValueError(f"states must have shape (..., 2) [theta, theta_dot], got "
                             f"{states.shape}")
        flat = states.reshape(-1, 2)
        e = np.mod(flat[:, 0], 2 * math.pi) - math.pi              # wrap(theta - pi) in [-pi, pi)
        return e, flat[:, 1], states.shape[:-1]

    def value_at_offsets(self, e, w) -> np.ndarray:
        """V at upright errors e (rad) and speeds w (rad/s), arrays of one shape."""
        e, w = np.broadcast_arrays(np.asarray(e, float), np.asarray(w, float))
        values = self.lyapunov.EvaluateIndeterminates(
            list(self.variables), np.asfortranarray(np.vstack([e.ravel(), w.ravel()])))
        return np.asarray(values).reshape(e.shape)

    def value(self, states) -> np.ndarray:
        """V at Drake states (..., 2) (the angle is wrapped about upright)."""
        e, w, shape = self._offsets(states)
        return self.value_at_offsets(e, w).reshape(shape)

    def contains(self, states) -> np.ndarray:
        """Whether each Drake state (..., 2) lies in the certified region (vectorised)."""
        e, w, shape = self._offsets(states)
        inside = (np.abs(e) < self.angle_bound) & (self.value_at_offsets(e, w) <= self.level)
        return inside.reshape(shape)

    def boundary(self, count: int) -> np.ndarray:
        """``count`` Drake states on the region's boundary {V = level}, on rays from upright
        (all rays bisected at once, 60 halvings)."""
        if count < 1:
            raise ValueError(f"count must be >= 1, got {count}")
        angles = np.linspace(0.0, 2 * math.pi, count, endpoint=False)
        de, dw = np.cos(angles), 5.0 * np.sin(angles)
        lo, hi = np.zeros(count), np.full(count, self.angle_bound)
        # hi: first point outside along each ray (the region is inside |e| < E and bounded)
        for _ in range(40):
            out = ~self._inside_offsets(hi * de, hi * dw)
            if out.all():
                break
            hi = np.where(out, hi, 2.0 * hi)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            inside = self._inside_offsets(mid * de, mid * dw)
            lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
        return np.stack([lo * de + math.pi, lo * dw], axis=1)

    def _inside_offsets(self, e, w):
        return (np.abs(e) < self.angle_bound) & (self.value_at_offsets(e, w) <= self.level)

    def to_dict(self) -> dict:
        """JSON-ready summary (the polynomial as text in e = wrap(theta - pi), w = theta_dot)."""
        return {"polynomial": str(self.lyapunov.ToExpression()),
                "variables": ["e = wrap(theta - pi) (rad)", "w = theta_dot (rad/s)"],
                "level": self.level, "angle_bound_rad": self.angle_bound,
                "limited_by": self.limited_by, "levels": self.levels,
                "area_rad2_per_s": self.area, "kp": self.kp, "kd": self.kd,
                "torque_limit": self.torque_limit,
                "sin_model": f"Taylor order {self.taylor_order} + remainder |r| <= "
                             f"{self.sector:.3g} |e| on |e| <= {self.angle_bound}",
                "saturation": "exact: S-procedure over the slab |kp e + kd w| <= L and the two "
                              "saturated half-planes",
                "solver": self.solver, "solver_statuses": self.statuses,
                "iterations": len(self.history)}


# ---------------------------------------------------------------------------------------- model
class _Model:
    """Indeterminates and the piecewise polynomial dynamics with the remainder indeterminate.

    The search runs in the scaled speed s = w / SPEED_SCALE (better conditioned SDPs); the
    reported polynomial is in (e, w).
    """

    def __init__(self, kp: float, kd: float, spec: PendulumSpec,
                 options: SaturatedCertificateOptions):
        self.e, self.w, self.r = Variable("e"), Variable("s"), Variable("r")
        self.x = Variables([self.e, self.w])
        self.xr = Variables([self.e, self.w, self.r])
        self.options = options
        e, s, r = (Polynomial(v) for v in (self.e, self.w, self.r))
        self.a, self.b = spec.gravity_coefficient, spec.torque_coefficient
        self.limit = spec.torque_limit
        sin_poly = e - e * e * e * (1.0 / 6.0)
        if options.taylor_order == 5:
            sin_poly = sin_poly + e * e * e * e * e * (1.0 / 120.0)
        z = kp * e + (kd * SPEED_SCALE) * s
        drift = self.a * (sin_poly + r) - (self.b * spec.damping * SPEED_SCALE) * s
        kappa, big_e = options.sector, options.angle_bound
        common = [kappa ** 2 * e * e - r * r, big_e ** 2 - e * e]
        # pieces: (name, s_dot, constraints g >= 0)
        self.pieces = [("unsaturated piece", (drift + self.b * z) * (1.0 / SPEED_SCALE),
                        common + [self.limit ** 2 - z * z]),
                       ("saturated piece", (drift + self.b * self.limit) * (1.0 / SPEED_SCALE),
                        common + [z - self.limit])]
        self.e_poly, self.s_poly = e, s
        self.norm = e * e + s * s
        self.d = (options.taylor_order + 1) // 2

    def vdot(self, v: Polynomial, s_dot: Polynomial) -> Polynomial:
        return (v.Differentiate(self.e) * (SPEED_SCALE * self.s_poly)
                + v.Differentiate(self.w) * s_dot)

    def scaled(self, states_e_w: np.ndarray) -> np.ndarray:
        """(N, 2) [e, w] -> (2, N) [e, s] Fortran-ordered, for EvaluateIndeterminates."""
        return np.asfortranarray(np.vstack([states_e_w[:, 0], states_e_w[:, 1] / SPEED_SCALE]))

    def to_speed(self, v: Polynomial, w: Variable) -> Polynomial:
        """V(e, s) -> V(e, w) with s = w / SPEED_SCALE."""
        return Polynomial(v.ToExpression().Substitute(self.w, w / SPEED_SCALE),
                          Variables([self.e, w]))


def _solver_options() -> SolverOptions:
    options = SolverOptions()
    options.SetOption(ClarabelSolver().solver_id(), "max_iter", 300)
    return options


def _solve(prog: MathematicalProgram):
    return ClarabelSolver().Solve(prog, None, _solver_options())


def _status(result) -> str:
    return str(result.get_solver_details().status)


def _add_piece(prog, model: _Model, v: Polynomial, level, lam: Polynomial | None, piece):
    """Adds the SOS condition of ``piece`` (its w_dot polynomial and its region's constraints);
    multipliers are new SOS polynomials (lam new if None)."""
    w_dot, constraints = piece
    total = model.options.lyapunov_degree + 2 * model.d
    if lam is None:
        lam, _ = prog.NewSosPolynomial(model.x, 2)
    expr = model.norm ** model.d * (v - level) - lam * model.vdot(v, w_dot)
    for g in constraints:
        g_degree = int(g.TotalDegree())
        sigma_degree = min(total - g_degree, model.options.multiplier_degree)
        sigma_degree -= sigma_degree % 2
        sigma, _ = prog.NewSosPolynomial(model.x, sigma_degree)
        expr = expr - sigma * g
    prog.AddSosConstraint(expr)
    return lam


MAX_LEVEL = 1e6   # a condition family that allows a level this high is reported as not limiting


def _max_levels(model: _Model, v: Polynomial) -> dict:
    """Step (1): V fixed; for each condition family the largest certified level (one SDP each,
    linear in the level). Level -inf where the SDP fails."""
    levels = {}
    for name, w_dot, constraints in model.pieces:
        prog = MathematicalProgram()
        prog.AddIndeterminates(model.xr)
        level = prog.NewContinuousVariables(1, "level")[0]
        _add_piece(prog, model, v, level, None, (w_dot, constraints))
        prog.AddLinearCost(-level)
        prog.AddBoundingBoxConstraint(0.0, MAX_LEVEL, level)
        result = _solve(prog)
        levels[name] = float(result.GetSolution(level)) if result.is_success() else -math.inf
    # the lines e = +-E (V even: e = +E suffices): V(E, w) - level SOS in w
    prog = MathematicalProgram()
    prog.AddIndeterminates(Variables([model.w]))
    level = prog.NewContinuousVariables(1, "level")[0]
    prog.AddSosConstraint(v.EvaluatePartial(model.e, model.options.angle_bound) - level)
    prog.AddLinearCost(-level)
    prog.AddBoundingBoxConstraint(0.0, 1e6, level)
    result = _solve(prog)
    levels["angle bound (Taylor remainder)"] = (float(result.GetSolution(level))
                                                if result.is_success() else -math.inf)
    return levels


def _multipliers(model: _Model, v: Polynomial, level: float,
                 statuses: dict | None = None) -> dict | None:
    """Step (1b): V and a level below the certified one fixed: multipliers lambda of each piece
    from a feasibility SDP (an interior point, so that step (2) has room to move V). With
    ``statuses``, also the line condition, and the solver status of every SDP is recorded."""
    multipliers = {}
    for name, w_dot, constraints in model.pieces:
        prog = MathematicalProgram()
        prog.AddIndeterminates(model.xr)
        lam = _add_piece(prog, model, v, level, None, (w_dot, constraints))
        result = _solve(prog)
        if statuses is not None:
            statuses[name] = _status(result)
        if not result.is_success():
            return None
        multipliers[name] = result.GetSolution(lam)
    if statuses is not None:
        prog = MathematicalProgram()
        prog.AddIndeterminates(Variables([model.w]))
        prog.AddSosConstraint(v.EvaluatePartial(model.e, model.options.angle_bound) - level)
        result = _solve(prog)
        statuses["angle bound (Taylor remainder)"] = _status(result)
        if not result.is_success():
            return None
    return multipliers


def _prove(model: _Model, v: Polynomial, level: float) -> tuple[float, dict]:
    """The proof that is reported: feasibility SDPs of every condition at a fixed level, backed
    off from the largest one until the solver reports 'Solved' for all (at most 6 tries)."""
    for _ in range(6):
        level *= PROOF_BACKOFF
        statuses = {}
        if (_multipliers(model, v, level, statuses) is not None
                and all(s == "Solved" for s in statuses.values())):
            return level, statuses
    raise CertificationFailed(f"the final SOS feasibility programs were not solved to "
                              f"tolerance (statuses {statuses})")


def _even_basis(model: _Model, degree: int) -> list:
    return [m for m in MonomialBasis(model.x, degree)
            if m.total_degree() >= 2 and m.total_degree() % 2 == 0]


def _improve(model: _Model, multipliers: dict, level: float,
             targets: np.ndarray) -> tuple[Polynomial, float]:
    """Step (2): multipliers fixed: a new even V certified at ``level`` that minimises the mean of
    max(V(target) / level - 1, 0)."""
    prog = MathematicalProgram()
    prog.AddIndeterminates(model.xr)
    basis = _even_basis(model, model.options.lyapunov_degree)
    coeffs = prog.NewContinuousVariables(len(basis), "c")
    v = Polynomial({m: Expression(c) for m, c in zip(basis, coeffs)})
    for name, w_dot, constraints in model.pieces:
        _add_piece(prog, model, v, level, multipliers[name], (w_dot, constraints))
    prog.AddSosConstraint(v - model.options.positivity * model.norm)
    prog.AddSosConstraint(v.EvaluatePartial(model.e, model.options.angle_bound) - level)
    values = model.scaled(targets)
    design = np.column_stack([Polynomial(m).EvaluateIndeterminates([model.e, model.w], values)
                              for m in basis])
    slack = prog.NewContinuousVariables(len(targets), "s")
    n = len(targets)
    # s_k >= V(x_k) - 1, s_k >= 0
    prog.AddLinearConstraint(np.hstack([design / level, -np.eye(n)]), np.full(n, -np.inf),
                             np.ones(n),
                             np.concatenate([coeffs, slack]))
    prog.AddBoundingBoxConstraint(0.0, np.inf, slack)
    prog.AddLinearCost(np.ones(n) / n, 0.0, slack)
    result = _solve(prog)
    if not result.is_success():
        return None, math.inf
    return result.GetSolution(v), float(np.mean(result.GetSolution(slack)))


def _hinge(model, v: Polynomial, level: float, targets) -> float:
    values = v.EvaluateIndeterminates([model.e, model.w], model.scaled(targets))
    return float(np.mean(np.maximum(np.asarray(values) / level - 1.0, 0.0)))


def linearized_balance_matrix(kp: float, kd: float, spec: PendulumSpec = GYM_PENDULUM):
    """A of Drake's ``Linearize`` at upright of PendulumPlant + the unsaturated law (1/s units)."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(PendulumPlant())
    law = builder.AddSystem(AffineSystem(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros(0),
                                         np.zeros((1, 0)), np.array([[kp, kd]]),
                                         np.array([-kp * math.pi])))
    builder.Connect(plant.get_state_output_port(), law.get_input_port())
    builder.Connect(law.get_output_port(), plant.get_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    set_pendulum_parameters(plant, plant.GetMyMutableContextFromRoot(context), spec)
    context.SetContinuousState([math.pi, 0.0])
    return Linearize(diagram, context).A()



def _default_targets(kp, kd, spec, options) -> np.ndarray:
    """States of the unsaturated slab |kp e + kd w| <= L with |e| < E (a shape target only)."""
    rng = np.random.default_rng(0)
    e = rng.uniform(-options.angle_bound, options.angle_bound, options.target_samples)
    z = rng.uniform(-spec.torque_limit, spec.torque_limit, options.target_samples)
    return np.stack([e, (z - kp * e) / kd], axis=1)


def certify_saturated_balance(kp: float, kd: float, spec: PendulumSpec = GYM_PENDULUM,
                              target_states=None,
                              options: SaturatedCertificateOptions = SaturatedCertificateOptions(),
                              ) -> SaturatedBalanceCertificate:
    """Proves a region of attraction of upright for the saturated balance loop (see module doc).

    Args:
        kp, kd: the balance law u = sat(kp e + kd theta_dot) (N m/rad, N m s/rad), e =
            wrap(theta - pi).
        spec: the pendulum (gravity and torque coefficients, damping, torque limit).
        target_states: optional Drake states (N, 2) the search tries to bring inside (for example
            the states where an SDN picks balance); they shape V and are not part of the proof.
            Default: samples of the unsaturated slab.
        options: degrees, angle bound, iterations.

    Returns:
        the certificate of the last alternation's step (1).

    Raises:
        ValueError: bad gains or states; CertificationFailed: the law does not stabilise upright
        locally, or no level could be certified.
    """
    if not (math.isfinite(kp) and math.isfinite(kd)):
        raise ValueError(f"kp and kd must be finite numbers, got kp={kp}, kd={kd}")
    if spec.torque_limit is None or not spec.torque_limit > 0:
        raise ValueError(f"spec.torque_limit must be > 0 N m, got {spec.torque_limit}")
    if abs(kd) < 1e-9:
        raise ValueError("kd must be non-zero: the saturation pieces are slabs in (e, w)")
    a_matrix = linearized_balance_matrix(kp, kd, spec)
    eigenvalues = np.linalg.eigvals(a_matrix)
    if np.max(eigenvalues.real) >= -1e-9:
        raise CertificationFailed(f"the balance law kp={kp}, kd={kd} does not stabilise upright "
                                  f"even without saturation: eigenvalues {eigenvalues}")
    if target_states is None:
        targets = _default_targets(kp, kd, spec, options)
    else:
        states = np.asarray(target_states, dtype=float)
        if states.ndim != 2 or states.shape[1] != 2 or not np.all(np.isfinite(states)):
            raise ValueError(f"target_states must be finite Drake states (N, 2), got shape "
                             f"{states.shape}")
        targets = np.stack([np.mod(states[:, 0], 2 * math.pi) - math.pi, states[:, 1]], axis=1)
        targets = targets[np.abs(targets[:, 0]) < options.angle_bound]
        if len(targets) == 0:
            raise ValueError(f"no target state lies within |e| < {options.angle_bound} rad")
    model = _Model(kp, kd, spec, options)
    p = RealContinuousLyapunovEquation(a_matrix, np.eye(2))
    e, s = model.e_poly, model.s_poly * SPEED_SCALE
    v = p[0, 0] * e * e + 2 * p[0, 1] * e * s + p[1, 1] * s * s
    history, best = [], None
    for iteration in range(options.iterations):
        levels = _max_levels(model, v)
        level = min(levels.values())
        if not level > 0:
            if best is not None:
                break
            raise CertificationFailed(f"no positive level of the Lyapunov candidate could be "
                                      f"certified for kp={kp}, kd={kd} (levels {levels})")
        objective = _hinge(model, v, level, targets)
        history.append({"iteration": iteration, "levels": levels, "target_hinge": objective})
        if best is None or objective < best[0] - 1e-12:
            improved = best is None or objective < best[0] * (1 - options.tolerance)
            best = (objective, v, level, levels)
            if not improved:
                break
        else:
            break
        # (x'x)^d (V - level) - lam Vdot(V) = level [(x'x)^d (V' - 1) - lam Vdot(V')] with
        # V' = V / level: the same lam certifies level 1 for V', so step (2) is feasible.
        multipliers = _multipliers(model, v, BACKOFF * level)
        if multipliers is None:
            break
        candidate, _ = _improve(model, multipliers, BACKOFF * level, targets)
        if candidate is None:
            break
        v = candidate
    _, v, level, levels = best
    limited_by = min(levels, key=levels.get)
    level, statuses = _prove(model, v, level)
    speed = Variable("w")
    cert = SaturatedBalanceCertificate(
        lyapunov=model.to_speed(v, speed), variables=(model.e, speed), level=level,
        angle_bound=options.angle_bound, limited_by=limited_by, levels=levels, area=0.0,
        kp=float(kp), kd=float(kd), torque_limit=float(spec.torque_limit),
        taylor_order=options.taylor_order, sector=options.sector, solver="Clarabel",
        statuses=statuses, history=history)
    cert.area = region_area(cert)
    return cert


def region_area(cert: SaturatedBalanceCertificate, resolution: int = 601) -> float:
    """Area (rad^2/s) of the certified region in the (theta, theta_dot) plane, by grid count on
    a box that contains it (from its boundary)."""
    edge = cert.boundary(180)
    w_max = 1.2 * float(np.max(np.abs(edge[:, 1]))) + 1e-6
    e = np.linspace(-cert.angle_bound, cert.angle_bound, resolution)
    w = np.linspace(-w_max, w_max, resolution)
    ee, ww = np.meshgrid(e, w)
    inside = cert._inside_offsets(ee.ravel(), ww.ravel())
    return float(inside.sum() * (e[1] - e[0]) * (w[1] - w[0]))


# ------------------------------------------------------------------------------ checks by simulation
def validate_decrease(cert: SaturatedBalanceCertificate, spec: PendulumSpec = GYM_PENDULUM,
                      resolution: int = 301, exclude_radius: float = 1e-2) -> dict:
    """Independent numeric check of the SOS proof: the true V_dot (exact sin, exact saturation)
    on a grid of the region minus the ball of ``exclude_radius`` about upright (rad, rad/s).

    Returns the largest V_dot found (1/s) and how many grid states were checked; a proof that the
    solver solved to tolerance has max < 0 here.
    """
    edge = cert.boundary(120)
    w_max = 1.05 * float(np.max(np.abs(edge[:, 1])))
    e = np.linspace(-cert.angle_bound, cert.angle_bound, resolution)
    w = np.linspace(-w_max, w_max, resolution)
    ee, ww = (g.ravel() for g in np.meshgrid(e, w))
    keep = cert._inside_offsets(ee, ww) & (np.hypot(ee, ww) > exclude_radius)
    ee, ww = ee[keep], ww[keep]
    values = np.asfortranarray(np.vstack([ee, ww]))
    de, dw = (np.asarray(cert.lyapunov.Differentiate(x).EvaluateIndeterminates(
        list(cert.variables), values)) for x in cert.variables)
    u = np.clip(cert.kp * ee + cert.kd * ww, -cert.torque_limit, cert.torque_limit)
    w_dot = spec.acceleration(ee, ww, u, upright=True)
    v_dot = de * ww + dw * w_dot
    return {"states_checked": int(keep.sum()), "max_v_dot": float(np.max(v_dot)),
            "all_decreasing": bool(np.all(v_dot < 0))}


class _WrappedPdLaw(LeafSystem):
    """u = clip(kp wrap(theta - pi) + kd theta_dot, -L, L) (N m), either evaluated continuously
    (period None, direct feedthrough) or sampled every ``period`` s and held (zero-order hold)."""

    def __init__(self, kp: float, kd: float, limit: float, period: float | None):
        super().__init__()
        self._gains, self._limit = (kp, kd), limit
        self._state = self.DeclareVectorInputPort("state", 2)
        if period is None:
            self.DeclareVectorOutputPort("u", 1, self._output)
        else:
            held = self.DeclareDiscreteState(1)
            self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
            self.DeclareInitializationDiscreteUpdateEvent(self._update)
            self.DeclareStateOutputPort("u", held)

    def _law(self, context) -> float:
        theta, theta_dot = self._state.Eval(context)
        e = (theta - math.pi + math.pi) % (2 * math.pi) - math.pi
        return float(np.clip(self._gains[0] * e + self._gains[1] * theta_dot,
                             -self._limit, self._limit))

    def _output(self, context, output: BasicVector):
        output.SetAtIndex(0, self._law(context))

    def _update(self, context, discrete_state):
        discrete_state.get_mutable_vector().SetAtIndex(0, self._law(context))


def simulate_balance(kp: float, kd: float, x0, duration: float,
                     spec: PendulumSpec = GYM_PENDULUM, period: float | None = None) -> np.ndarray:
    """Final Drake state of PendulumPlant under the saturated, wrapped balance law (Drake
    Simulator, accuracy 1e-8), continuous time (``period`` None) or sampled at ``period`` s."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(PendulumPlant())
    law = builder.AddSystem(_WrappedPdLaw(kp, kd, spec.torque_limit, period))
    builder.Connect(plant.get_state_output_port(), law.get_input_port())
    builder.Connect(law.get_output_port(), plant.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    set_pendulum_parameters(plant, plant_context, spec)
    plant_context.SetContinuousState(np.asarray(x0, dtype=float))
    simulator.get_mutable_integrator().set_target_accuracy(1e-8)
    simulator.Initialize()
    simulator.AdvanceTo(duration)
    return plant_context.get_continuous_state_vector().CopyToVector()


@dataclass
class BoundaryCheck:
    """Simulations of the true nonlinear saturated loop from certified boundary states."""

    samples: int
    duration: float                     # s
    converged_continuous: float         # fraction within CONVERGED_TOLERANCE of upright
    converged_sampled: float            # same at the controller's zero-order hold
    control_period: float               # s
    failures_continuous: list
    failures_sampled: list

    @property
    def all_converged(self) -> bool:
        return self.converged_continuous == 1.0 and self.converged_sampled == 1.0

    def to_dict(self) -> dict:
        return {"samples": self.samples, "duration_s": self.duration,
                "converged_continuous": self.converged_continuous,
                "converged_sampled": self.converged_sampled,
                "control_period_s": self.control_period,
                "failures_continuous": self.failures_continuous,
                "failures_sampled": self.failures_sampled}


def check_boundary_convergence(cert: SaturatedBalanceCertificate,
                               spec: PendulumSpec = GYM_PENDULUM, samples: int = 32,
                               duration: float = 10.0) -> BoundaryCheck:
    """Drake simulations from ``samples`` boundary states of the certificate, continuous time
    and at ``spec.control_period`` (zero-order hold), for ``duration`` s or 8 time constants of
    the slowest linearised mode if longer. Converged: |wrap(theta - pi)| and |theta_dot| below
    CONVERGED_TOLERANCE at the end."""
    a_matrix = linearized_balance_matrix(cert.kp, cert.kd, spec)
    slowest = float(np.min(-np.real(np.linalg.eigvals(a_matrix))))
    duration = max(duration, 8.0 / slowest)
    states = cert.boundary(samples)

    def converged(x):
        return bool(abs((x[0] % (2 * math.pi)) - math.pi) < CONVERGED_TOLERANCE
                    and abs(x[1]) < CONVERGED_TOLERANCE)

    bad_c, bad_s = [], []
    for x0 in states:
        if not converged(simulate_balance(cert.kp, cert.kd, x0, duration, spec)):
            bad_c.append(x0.tolist())
        if not converged(simulate_balance(cert.kp, cert.kd, x0, duration, spec,
                                          spec.control_period)):
            bad_s.append(x0.tolist())
    return BoundaryCheck(samples, duration, 1.0 - len(bad_c) / samples,
                         1.0 - len(bad_s) / samples, spec.control_period, bad_c, bad_s)


def true_region_of_attraction(kp: float, kd: float, states, spec: PendulumSpec = GYM_PENDULUM,
                              duration: float = 10.0, period: float | None = None,
                              step: float = 2e-3) -> np.ndarray:
    """Which Drake states (N, 2) converge to upright under the saturated, wrapped balance law, by
    dense simulation (vectorised fixed-step RK4 of ``step`` s in numpy, far faster than one Drake
    simulation per state; ``simulate_balance`` agrees with it on the certificate's boundary).
    ``period`` None: continuous law; else zero-order hold at that period (must be a multiple of
    ``step``). Converged: within CONVERGED_TOLERANCE of upright after ``duration`` s."""
    states = np.asarray(states, dtype=float)
    if states.ndim != 2 or states.shape[1] != 2:
        raise ValueError(f"states must have shape (N, 2), got {states.shape}")
    limit = spec.torque_limit
    hold = None if period is None else int(round(period / step))
    if hold is not None and abs(hold * step - period) > 1e-12:
        raise ValueError(f"period {period} s must be a multiple of step {step} s")

    def law(e, w):
        return np.clip(kp * (np.mod(e + math.pi, 2 * math.pi) - math.pi) + kd * w, -limit, limit)

    e, w = states[:, 0] - math.pi, states[:, 1].copy()
    u = law(e, w)
    for i in range(int(round(duration / step))):
        if hold is not None and i % hold == 0:
            u = law(e, w)

        def f(e_, w_):
            uu = law(e_, w_) if hold is None else u
            return w_, spec.acceleration(e_, w_, uu, upright=True)
        e, w = rk4_step(f, e, w, step)
    e = np.mod(e + math.pi, 2 * math.pi) - math.pi
    return (np.abs(e) < CONVERGED_TOLERANCE) & (np.abs(w) < CONVERGED_TOLERANCE)
