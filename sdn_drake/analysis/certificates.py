"""Regions of attraction of one pendulum law, certified with Drake, and checked by simulation.

A certificate comes from Drake's ``RegionOfAttraction`` on a polynomial (Taylor) model of the
unsaturated loop about a stable equilibrium, shrunk to where that model is trusted and the law
does not saturate, and is then checked by simulating the true nonlinear loop (Drake Simulator,
continuous time and at the controller's rate) from its boundary.

Angles are Drake's (theta = 0 hanging down, pi upright); d and w are the offsets of theta and
theta_dot from the equilibrium (rad, rad/s).
"""

import math
from dataclasses import dataclass

import numpy as np
from pydrake.symbolic import Polynomial, Variable
from pydrake.systems.analysis import RegionOfAttraction, RegionOfAttractionOptions, Simulator
from pydrake.systems.primitives import Linearize, SymbolicVectorSystem
from scipy.linalg import solve_continuous_lyapunov

from sdn_drake.analysis.stability import linearize_closed_loop
from sdn_drake.diagrams.fixed_mode import pendulum_mode_loop, pendulum_parameters
from sdn_drake.diagrams.pendulum import PendulumClosedLoop
from sdn_drake.laws import PidLawFamily
from sdn_drake.pendulum import GYM_PENDULUM, PendulumSpec, upright_error
from sdn_drake.systems.sampled_law_controller import FixedLawController

TAYLOR_DEGREE = 5
# |sin(d) - Taylor_5(d)| <= |d|^7 / 7! <= 1e-3 for |d| <= TRUSTED_ANGLE (rad): the polynomial
# model's gravity torque is within 1e-3 * m g l / 2 of the truth there.
TRUSTED_ANGLE = (5040 * 1e-3) ** (1 / 7)


@dataclass
class Certificate:
    """{x : V(x - x*) <= level}, a region of attraction certified for the polynomial model."""

    lyapunov: object                  # pydrake.symbolic.Expression in variables (d, w)
    variables: tuple                  # (d, w): angle and speed offsets from the equilibrium
    level: float
    equilibrium: np.ndarray
    limited_by: str

    def __post_init__(self):
        self._polynomial = Polynomial(self.lyapunov, list(self.variables))

    def offset_value(self, d, w) -> np.ndarray:
        """V at offsets d (rad) and w (rad/s) from the equilibrium (arrays of one shape)."""
        d, w = np.broadcast_arrays(np.asarray(d, dtype=float), np.asarray(w, dtype=float))
        values = self._polynomial.EvaluateIndeterminates(
            list(self.variables), np.vstack([d.ravel(), w.ravel()]))
        return np.asarray(values).reshape(d.shape)

    def value(self, states) -> np.ndarray:
        """V at Drake states (..., 2) (the offset angle is wrapped)."""
        states = np.asarray(states, dtype=float)
        d = np.mod(states[..., 0] - self.equilibrium[0] + math.pi, 2 * math.pi) - math.pi
        return self.offset_value(d, states[..., 1] - self.equilibrium[1])

    def contains(self, states) -> np.ndarray:
        return self.value(states) <= self.level

    def boundary(self, count: int) -> np.ndarray:
        """``count`` states on {V = level}, along rays from x* (bisection), Drake coordinates."""
        points = []
        for angle in np.linspace(0, 2 * math.pi, count, endpoint=False):
            direction = np.array([math.cos(angle), math.sin(angle) * 4.0])
            lo, hi = 0.0, 1.0
            while self.value(self.equilibrium + hi * direction) < self.level and hi < 1e3:
                hi *= 2
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                inside = self.value(self.equilibrium + mid * direction) < self.level
                lo, hi = (mid, hi) if inside else (lo, mid)
            points.append(self.equilibrium + lo * direction)
        return np.array(points)

    def polynomial_text(self) -> str:
        return str(self.lyapunov)


def taylor_model(kp: float, kd: float, equilibrium, reference: float,
                 spec: PendulumSpec = GYM_PENDULUM):
    """The unsaturated loop about x* as a polynomial SymbolicVectorSystem in (d, w).

    sin(theta* + d) = sin(theta*) cos(d) + cos(theta*) sin(d), with cos and sin replaced by
    their Taylor polynomials of degree TAYLOR_DEGREE.
    """
    d, w = Variable("d"), Variable("w")
    theta_star = _polish_equilibrium(kp, reference, float(equilibrium[0]), spec)
    sin_d = sum((-1) ** k * d ** (2 * k + 1) / math.factorial(2 * k + 1)
                for k in range((TAYLOR_DEGREE + 1) // 2))
    cos_d = sum((-1) ** k * d ** (2 * k) / math.factorial(2 * k)
                for k in range(TAYLOR_DEGREE // 2 + 1))
    sin_theta = math.sin(theta_star) * cos_d + math.cos(theta_star) * sin_d
    u = kp * (theta_star + d - reference) + kd * w
    dynamics = [w, -spec.gravity_coefficient * sin_theta + spec.torque_coefficient * u]
    return SymbolicVectorSystem(state=[d, w], dynamics=dynamics), (d, w)


def _polish_equilibrium(kp: float, reference: float, theta: float, spec: PendulumSpec) -> float:
    """Newton steps on -a sin(theta) + b kp (theta - reference) = 0 (theta_dot = 0), so that the
    Taylor model's fixed point is exact to rounding (RegionOfAttraction checks |f(0)| <= 1e-14);
    they move the solver's equilibrium by about its residual (< 1e-6)."""
    a, b = spec.gravity_coefficient, spec.torque_coefficient
    for _ in range(8):
        f = -a * math.sin(theta) + b * kp * (theta - reference)
        theta -= f / (-a * math.cos(theta) + b * kp)
    return theta


def region_of_attraction(kp: float, kd: float, equilibrium, reference: float,
                         spec: PendulumSpec = GYM_PENDULUM) -> Certificate:
    """Drake's RegionOfAttraction on the Taylor model, restricted to where it can be trusted.

    For each of a family of quadratic Lyapunov candidates V = z' P z (P from the linearisation's
    Lyapunov equation A' P + P A = -Q, with Q varied in shape and orientation), Drake's
    RegionOfAttraction finds the largest certified level of V for the polynomial model; the level
    is then lowered until {V <= level} lies inside |d| <= TRUSTED_ANGLE (the Taylor model is
    accurate there) and inside |kp e + kd w| <= torque limit (the law does not saturate, so the
    unsaturated model is the loop). The candidate with the largest area is returned.
    """
    equilibrium = np.array([_polish_equilibrium(kp, reference, float(equilibrium[0]), spec), 0.0])
    system, variables = taylor_model(kp, kd, equilibrium, reference, spec)
    context = system.CreateDefaultContext()
    context.SetContinuousState([0.0, 0.0])
    a_matrix = Linearize(system, context).A()      # of the very model being certified
    z = np.array(variables)
    best = None
    for ratio in (0.01, 0.1, 1.0, 10.0, 100.0):
        for correlation in (-0.9, -0.6, -0.3, 0.0, 0.3, 0.6, 0.9):
            q = np.array([[1.0, correlation * math.sqrt(ratio)],
                          [correlation * math.sqrt(ratio), ratio]])
            p = solve_continuous_lyapunov(a_matrix.T, -q)
            if np.any(np.linalg.eigvalsh(p) <= 0):
                continue
            options = RegionOfAttractionOptions()
            options.state_variables = z
            options.lyapunov_candidate = sum(p[i, j] * z[i] * z[j]
                                             for i in range(2) for j in range(2))
            try:
                lyapunov = RegionOfAttraction(system, context, options)
            except (RuntimeError, SystemExit):
                # The SOS program failed numerically for this candidate (pydrake reports
                # Drake's failed assertion as SystemExit); try the next one.
                continue
            cert = Certificate(lyapunov, variables, 1.0, equilibrium, "sums of squares")
            _restrict(cert, kp, kd, reference, spec)
            area = certified_area(cert)
            if best is None or area > best[0]:
                best = (area, cert)
    if best is None:
        raise ValueError(f"no quadratic Lyapunov candidate could be certified for kp={kp}, "
                         f"kd={kd}")
    return best[1]


def _restrict(cert: Certificate, kp, kd, reference, spec: PendulumSpec):
    """Lowers the level to the Taylor trust region and the unsaturated slab (lines in (d, w);
    V's minimum on each line by dense search)."""
    u_star = kp * (cert.equilibrium[0] - reference) + kd * cert.equilibrium[1]
    t = np.linspace(-200.0, 200.0, 200_001)
    lines = {"Taylor trust region": [((s * TRUSTED_ANGLE, 0.0), (0.0, 1.0)) for s in (-1, 1)]}
    if spec.torque_limit is not None and abs(kd) > 1e-12:
        # kp d + kd w = +-limit - u*  ->  w = (+-limit - u* - kp d) / kd, parametrised by d
        lines["torque saturation"] = [((0.0, (s * spec.torque_limit - u_star) / kd),
                                       (1.0, -kp / kd)) for s in (-1, 1)]
    for reason, segments in lines.items():
        for (d0, w0), (dd, dw) in segments:
            level = float(np.min(cert.offset_value(d0 + t * dd, w0 + t * dw)))
            if level < cert.level:
                cert.level, cert.limited_by = level, reason


def certified_area(cert: Certificate, resolution: int = 801) -> float:
    """Area (rad^2/s) of {V <= level} in the (theta, theta_dot) plane, by grid count."""
    d = np.linspace(-math.pi, math.pi, resolution)
    w = np.linspace(-20.0, 20.0, resolution)
    dd, ww = np.meshgrid(d, w)
    inside = cert.offset_value(dd, ww) <= cert.level
    return float(inside.sum() * (d[1] - d[0]) * (w[1] - w[0]))


def simulate_continuous(kp, kd, reference, x0, duration, spec=GYM_PENDULUM) -> np.ndarray:
    """Final state of the true nonlinear, saturated, continuous-time mode loop from x0."""
    diagram = pendulum_mode_loop(kp, kd, reference, spec.torque_limit)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    pendulum_parameters(spec)(diagram, context)
    context.SetContinuousState(x0)
    simulator.get_mutable_integrator().set_target_accuracy(1e-8)
    simulator.AdvanceTo(duration)
    return context.get_continuous_state_vector().CopyToVector()


def check_certificate(family: PidLawFamily, parameters, cert: Certificate, reference: float,
                      samples: int = 32, duration: float = 10.0, spec=GYM_PENDULUM) -> dict:
    """Simulates the true nonlinear loop from ``samples`` boundary states: continuous time and
    sampled at the controller's rate, for ``duration`` s or 8 time constants of the slowest
    linearised mode if longer (``parameters``: the law's packed parameters). Converged: within 1e-2 (rad, rad/s) of x* at the end."""
    law = family.unpack(parameters)
    kp, kd = float(law["kp"][0]), float(law["kd"][0])
    # long enough to settle: at least 8 time constants of the slowest linearised mode
    a_matrix = linearize_closed_loop(pendulum_mode_loop(kp, kd, reference, spec.torque_limit),
                                     pendulum_parameters(spec), cert.equilibrium)
    slowest = float(np.min(-np.real(np.linalg.eigvals(a_matrix))))
    duration = max(duration, 8.0 / slowest)
    boundary = cert.boundary(samples)
    sampled = PendulumClosedLoop(FixedLawController(family, parameters, family.dt), spec)
    steps = int(round(duration / spec.control_period))

    def converged(x):
        return bool(abs(upright_error(x[0] - cert.equilibrium[0] + math.pi)) < 1e-2
                    and abs(x[1] - cert.equilibrium[1]) < 1e-2)

    continuous = [converged(simulate_continuous(kp, kd, reference, x0, duration, spec))
                  for x0 in boundary]
    at_rate = [converged(sampled.rollout(x0, steps).states[-1]) for x0 in boundary]
    return {"boundary_samples": samples, "duration_s": duration,
            "converged_continuous": float(np.mean(continuous)),
            "converged_sampled_20hz": float(np.mean(at_rate))}
