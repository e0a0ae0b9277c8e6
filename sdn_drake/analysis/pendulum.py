"""Per-mode stability of a pendulum SDN, with Drake's tools, and whether its modes compose.

For every learned mode the closed loop "PendulumPlant + this mode's PD law, held fixed" is built
from Drake primitives (``AffineSystem`` for the law, ``Saturation`` for the torque limit), so Drake
can convert it to AutoDiff (equilibria, ``Linearize``) and to symbolic form. A certificate of the
region of attraction comes from Drake's ``RegionOfAttraction`` on a polynomial (Taylor) model of
the unsaturated loop, shrunk to where that model is trusted and the law does not saturate, and
checked by simulating the true nonlinear loop from its boundary.

Angles: Drake's (theta = 0 hanging down, pi upright). The learned law acts on the wrapped error
wrap(theta - pi); wrapping makes it discontinuous at hanging (a jump of 2 pi |kp|), so each
equilibrium is analysed on one branch of the wrap, e = theta - reference with reference pi
(theta in (0, 2 pi)) or -pi (theta in (-2 pi, 0)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.examples import PendulumPlant
from tqdm import tqdm
from pydrake.symbolic import Polynomial, Variable
from pydrake.systems.analysis import RegionOfAttraction, RegionOfAttractionOptions, Simulator
from pydrake.systems.controllers import LinearQuadraticRegulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import AffineSystem, Linearize, Saturation, SymbolicVectorSystem

from sdn_drake.analysis.stability import classify, find_equilibrium, linearize_closed_loop
from sdn_drake.checkpoint import CheckpointError
from sdn_drake.diagrams.pendulum import PendulumClosedLoop, set_pendulum_parameters
from sdn_drake.laws import wrap_angle
from sdn_drake.pendulum import GYM_PENDULUM, PendulumSpec, upright_error
from sdn_drake.policy import Policy
from sdn_drake.systems.sampled_law_controller import SampledLawController

TAYLOR_DEGREE = 5
# |sin(d) - Taylor_5(d)| <= |d|^7 / 7! <= 1e-3 for |d| <= TRUSTED_ANGLE (rad): the polynomial
# model's gravity torque is within 1e-3 * m g l / 2 of the truth there.
TRUSTED_ANGLE = (5040 * 1e-3) ** (1 / 7)
# Branches of the wrapped error: (name, reference (rad), theta search interval, guess).
BRANCHES = (("upright", math.pi, (math.pi / 2, 3 * math.pi / 2), math.pi),
            ("hanging", math.pi, (0.0, math.pi / 2), 0.0),
            ("hanging", -math.pi, (-math.pi / 2, 0.0), 0.0))


def check_pendulum_checkpoint(policy: Policy):
    """Raises CheckpointError unless the checkpoint is a pendulum-family SDN."""
    family = policy.family
    problems = []
    if policy.kind != "sdn":
        problems.append(f"it is an {policy.kind!r} model, not an SDN")
    if family.num_joints != 1:
        problems.append(f"it has {family.num_joints} joints, not 1")
    if not family.wrap_error:
        problems.append("its position error is not wrapped")
    if family.has_integral:
        problems.append("its laws have an integral term")
    if "reference" in family.learned or abs(family.default("reference")[0] - math.pi) > 1e-12:
        problems.append("its reference is not fixed at upright (pi)")
    if problems:
        raise CheckpointError(f"{policy.path}: the pendulum stability analysis needs a "
                              f"single-joint PD SDN with reference fixed at upright: "
                              + "; ".join(problems))


def _configure(spec: PendulumSpec):
    """Sets the spec's parameters in a context of any scalar type (through the plant's generic
    numeric parameter vector, as a converted plant is not downcast to PendulumPlant)."""
    reference_plant = PendulumPlant()
    reference_context = reference_plant.CreateDefaultContext()
    set_pendulum_parameters(reference_plant, reference_context, spec)
    values = reference_context.get_numeric_parameter(0).CopyToVector()

    def configure(diagram, context):
        plant = diagram.GetSubsystemByName("pendulum")
        plant.GetMyMutableContextFromRoot(context).get_mutable_numeric_parameter(0).SetFromVector(
            values)
    return configure


def mode_closed_loop(kp: float, kd: float, reference: float, torque_limit: float | None):
    """Diagram: PendulumPlant <- Saturation <- AffineSystem u = kp (theta - reference) + kd theta_dot.

    Built from scalar-type generic Drake systems only (no Python LeafSystem), so it converts to
    AutoDiff and symbolic form.
    """
    builder = DiagramBuilder()
    plant = builder.AddSystem(PendulumPlant())
    plant.set_name("pendulum")
    law = builder.AddSystem(AffineSystem(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros(0),
                                         np.zeros((1, 0)), np.array([[kp, kd]]),
                                         np.array([-kp * reference])))
    law.set_name("pd_law")
    builder.Connect(plant.get_state_output_port(), law.get_input_port())
    if torque_limit is None:
        builder.Connect(law.get_output_port(), plant.get_input_port())
    else:
        saturation = builder.AddSystem(Saturation([-torque_limit], [torque_limit]))
        builder.Connect(law.get_output_port(), saturation.get_input_port())
        builder.Connect(saturation.get_output_port(), plant.get_input_port())
    return builder.Build()


def mode_equilibria(kp: float, kd: float, spec: PendulumSpec = GYM_PENDULUM) -> list[dict]:
    """Equilibria of one mode's closed loop, found and linearised by Drake, with verdicts."""
    configure = _configure(spec)
    found = []
    for name, reference, (lo, hi), guess in BRANCHES:
        diagram = mode_closed_loop(kp, kd, reference, spec.torque_limit)
        x = find_equilibrium(diagram, configure, [guess, 0.0], [lo, -1e-6], [hi, 1e-6])
        if x is None:
            continue
        # The wrap's discontinuity at hanging splits one equilibrium into two, 2 pi |kp| / 15
        # rad apart (one per branch); closer than 1e-3 rad they are reported once.
        if any(abs(wrap_angle(x[0] - f["state"][0])) < 1e-3 for f in found):
            continue
        a = linearize_closed_loop(diagram, configure, x)
        eig = np.linalg.eigvals(a)
        u = kp * (x[0] - reference) + kd * x[1]
        saturated = abs(u) >= spec.torque_limit - 1e-9
        found.append({"name": name, "state": [float(x[0]), float(x[1])],
                      "branch_reference": reference, "torque": float(np.clip(
                          u, -spec.torque_limit, spec.torque_limit)),
                      "saturated": bool(saturated), "jacobian": a.tolist(),
                      "eigenvalues": [[float(e.real), float(e.imag)] for e in eig],
                      "verdict": classify(eig), "stable": classify(eig) == "asymptotically stable"})
    return found


@dataclass
class Certificate:
    """{x : V(x - x*) <= level}, a region of attraction certified for the polynomial model."""

    lyapunov: object                  # pydrake.symbolic.Expression in variables (d, w)
    variables: tuple                  # (d, w): angle and speed offsets from the equilibrium
    level: float
    equilibrium: np.ndarray
    limited_by: str

    def __post_init__(self):
        poly = Polynomial(self.lyapunov, list(self.variables))
        d, w = self.variables
        self._terms = [(float(c.Evaluate()), int(m.degree(d)), int(m.degree(w)))
                       for m, c in poly.monomial_to_coefficient_map().items()]

    def value(self, states) -> np.ndarray:
        """V at Drake states (..., 2) (the offset angle is wrapped)."""
        states = np.asarray(states, dtype=float)
        d = np.mod(states[..., 0] - self.equilibrium[0] + math.pi, 2 * math.pi) - math.pi
        w = states[..., 1] - self.equilibrium[1]
        return sum(c * d ** i * w ** j for c, i, j in self._terms)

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
    from scipy.linalg import solve_continuous_lyapunov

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
            area = _area(cert)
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
            level = float(np.min(_raw_value(cert, d0 + t * dd, w0 + t * dw)))
            if level < cert.level:
                cert.level, cert.limited_by = level, reason


def _raw_value(cert: Certificate, d, w):
    return sum(c * d ** i * w ** j for c, i, j in cert._terms)


class FixedModeController(SampledLawController):
    """One law of a checkpoint applied everywhere, sampled like the SDN (for checks)."""

    def __init__(self, policy: Policy, mode: int):
        super().__init__(policy.family, policy.mode_table[[mode]], policy.family.dt)

    def select_mode(self, context, state):
        return 0


def simulate_continuous(kp, kd, reference, x0, duration, spec=GYM_PENDULUM) -> np.ndarray:
    """Final state of the true nonlinear, saturated, continuous-time mode loop from x0."""
    diagram = mode_closed_loop(kp, kd, reference, spec.torque_limit)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    _configure(spec)(diagram, context)
    context.SetContinuousState(x0)
    simulator.get_mutable_integrator().set_target_accuracy(1e-8)
    simulator.AdvanceTo(duration)
    return context.get_continuous_state_vector().CopyToVector()


def check_certificate(policy: Policy, mode: int, cert: Certificate, reference: float,
                      samples: int = 32, duration: float = 10.0, spec=GYM_PENDULUM) -> dict:
    """Simulates the true nonlinear loop from ``samples`` boundary states: continuous time and
    sampled at the controller's rate, for ``duration`` s or 8 time constants of the slowest
    linearised mode if longer. Converged: within 1e-2 (rad, rad/s) of x* at the end."""
    law = policy.parameters(mode)
    kp, kd = float(law["kp"][0]), float(law["kd"][0])
    # long enough to settle: at least 8 time constants of the slowest linearised mode
    a_matrix = linearize_closed_loop(mode_closed_loop(kp, kd, reference, spec.torque_limit),
                                     _configure(spec), cert.equilibrium)
    slowest = float(np.min(-np.real(np.linalg.eigvals(a_matrix))))
    duration = max(duration, 8.0 / slowest)
    boundary = cert.boundary(samples)
    sampled = PendulumClosedLoop(FixedModeController(policy, mode), spec)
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


def lqr_comparison(learned: tuple[float, float] | None, teacher: tuple[float, float] | None,
                   spec: PendulumSpec = GYM_PENDULUM) -> dict:
    """Closed-loop eigenvalues at upright: LQR (gymnasium's reward weights), teacher, learned.

    LQR uses Drake's LinearQuadraticRegulator on Drake's Linearize of the plant at upright with
    Q = diag(1, 0.1), R = 0.001 (the reward's weights on theta, theta_dot and u).
    """
    plant = PendulumPlant()
    context = plant.CreateDefaultContext()
    set_pendulum_parameters(plant, context, spec)
    context.SetContinuousState([math.pi, 0.0])
    plant.get_input_port(0).FixValue(context, [0.0])
    linear = Linearize(plant, context)
    a, b = linear.A(), linear.B()
    q = np.diag([1.0, spec.reward_speed_weight])
    r = np.array([[spec.reward_torque_weight]])
    k_lqr, _ = LinearQuadraticRegulator(a, b, q, r)
    rows = {"lqr": {"gains": (-k_lqr[0]).tolist(),
                    "eigenvalues": _pairs(np.linalg.eigvals(a - b @ k_lqr))}}
    for name, gains in (("teacher", teacher), ("learned", learned)):
        if gains is not None:
            rows[name] = {"gains": list(gains), "eigenvalues": _pairs(
                np.linalg.eigvals(a + b @ np.array([gains])))}
    rows["note"] = ("gains as [kp, kd] of u = kp (theta - pi) + kd theta_dot; Q = diag(1, 0.1), "
                    "R = 0.001 from the reward")
    return rows


def _pairs(eigenvalues):
    return [[float(e.real), float(e.imag)] for e in eigenvalues]


def energy_effect(policy: Policy, mode: int, grid_states, spec=GYM_PENDULUM) -> dict:
    """Sign of dE/dt = theta_dot * u over the states where the SDN picks ``mode``."""
    in_mode = policy.mode(grid_states) == mode
    if not np.any(in_mode):
        return {"states": 0, "effect": "unused"}
    states = grid_states[in_mode]
    law = policy.parameters(mode)
    u = policy.family.action(law, states[:, :1], states[:, 1:])[:, 0]
    power = states[:, 1] * u
    moving = np.abs(states[:, 1]) > 1e-9
    positive = float(np.mean(power[moving] > 0))
    negative = float(np.mean(power[moving] < 0))
    effect = "injects" if positive >= 0.9 else "removes" if negative >= 0.9 else "holds"
    return {"states": int(in_mode.sum()), "fraction_injecting": positive,
            "fraction_removing": negative, "effect": effect}


def sequential_composition(policy: Policy, balance_mode: int, cert: Certificate, grid_states,
                           initial_states, spec=GYM_PENDULUM, progress: str | None = None) -> dict:
    """Do the learned modes compose (Burridge et al. 1999)?

    - On the grid: the fraction of states where the SDN picks the balance mode that lie inside
      the balance mode's certified region.
    - Along swing-ups: SDN closed loops (SdnController, 20 Hz) from ``initial_states``; at every
      switch into the balance mode, is the state inside the certificate, and does the trajectory
      reach the certificate before it leaves the balance mode? Do the episodes end balanced
      (within 0.05 rad and 0.1 rad/s of upright)?
    """
    from sdn_drake.systems.learned import SdnController

    picks_balance = policy.mode(grid_states) == balance_mode
    inside = cert.contains(grid_states)
    loop = PendulumClosedLoop(SdnController(policy), spec)
    entries, entries_inside, entries_reaching, balanced = 0, 0, 0, 0
    for x0 in tqdm(initial_states, desc=progress, disable=progress is None, leave=False):
        r = loop.rollout(x0)
        is_balance = r.modes == balance_mode
        inside_now = cert.contains(r.states)
        switch_in = np.flatnonzero(is_balance[1:] & ~is_balance[:-1]) + 1
        entries += len(switch_in)
        entries_inside += int(np.sum(inside_now[switch_in]))
        for start in switch_in:
            leaves = np.flatnonzero(~is_balance[start:])
            stop = start + (leaves[0] if len(leaves) else len(is_balance) - start)
            entries_reaching += int(inside_now[start:stop].any())
        end = r.states[-1]
        balanced += int(abs(upright_error(end[0])) < 0.05 and abs(end[1]) < 0.1)
    return {"balance_inside_certificate_fraction": float(np.mean(inside[picks_balance]))
            if picks_balance.any() else None,
            "certificate_chosen_as_balance_fraction": float(np.mean(picks_balance[inside]))
            if inside.any() else None,
            "swing_up_episodes": len(initial_states),
            "entries_into_balance": entries,
            "entries_inside_certificate_fraction": entries_inside / entries if entries else None,
            "entries_reaching_certificate_before_leaving_balance_fraction":
                entries_reaching / entries if entries else None,
            "episodes_ending_balanced_fraction": balanced / len(initial_states)}


def analyse_pendulum_checkpoint(checkpoint, teacher_gains: tuple[float, float] | None = None,
                                grid_resolution: int = 201, boundary_samples: int = 32,
                                swing_up_episodes: int = 100, seed: int = 0,
                                spec: PendulumSpec = GYM_PENDULUM,
                                progress: bool = False) -> dict:
    """The whole analysis of one pendulum SDN checkpoint, as the dict of ``stability.json``."""
    from sdn_drake.tasks.pendulum_figures import state_grid

    policy = checkpoint if isinstance(checkpoint, Policy) else Policy(checkpoint)
    check_pendulum_checkpoint(policy)
    _, _, grid = state_grid(grid_resolution)
    modes, certificates = [], {}
    for k in range(policy.num_modes):
        law = policy.parameters(k)
        kp, kd = float(law["kp"][0]), float(law["kd"][0])
        equilibria = mode_equilibria(kp, kd, spec)
        certificate = None
        for eq in equilibria:
            if eq["stable"] and not eq["saturated"]:
                cert = region_of_attraction(kp, kd, eq["state"], eq["branch_reference"], spec)
                area = _area(cert)
                certificate = {"equilibrium": eq["name"], "state": eq["state"],
                               "polynomial": cert.polynomial_text(), "variables":
                               ["d = theta - theta*", "w = theta_dot - theta_dot*"],
                               "level": cert.level, "level_limited_by": cert.limited_by,
                               "area": area, "boundary": cert.boundary(120).tolist(),
                               "approximation": f"Taylor polynomial of degree {TAYLOR_DEGREE} of "
                               f"sin about theta*, trusted for |d| <= {TRUSTED_ANGLE:.3f} rad "
                               f"(error <= 1e-3); unsaturated law",
                               "check": check_certificate(policy, k, cert,
                                                          eq["branch_reference"],
                                                          boundary_samples, spec=spec)}
                certificates[k] = (cert, eq)
                break
        modes.append({"mode": k, "parameters": {"kp": kp, "kd": kd,
                                                "noise": float(np.exp(law["log_noise"][0]))},
                      "equilibria": equilibria, "energy": energy_effect(policy, k, grid, spec),
                      "certificate": certificate})
    # The balance mode, identified without labels: a certified stable upright equilibrium.
    upright = [k for k, (c, eq) in certificates.items() if eq["name"] == "upright"]
    composition = None
    balance = None
    if upright:
        balance = upright[0]
        initial = spec.sample_initial_states(swing_up_episodes, seed + 20_000)
        composition = sequential_composition(policy, balance, certificates[balance][0], grid,
                                             initial, spec,
                                             "composition swing-ups" if progress else None)
        composition["balance_mode"] = balance
    learned = None
    if balance is not None:
        learned = (modes[balance]["parameters"]["kp"], modes[balance]["parameters"]["kd"])
    return {"checkpoint": str(policy.path), "modes": modes,
            "sequential_composition": composition,
            "lqr_comparison": lqr_comparison(learned, teacher_gains, spec)}


def _area(cert: Certificate, resolution: int = 801) -> float:
    """Area (rad^2/s) of {V <= level} in the (theta, theta_dot) plane, by grid count."""
    d = np.linspace(-math.pi, math.pi, resolution)
    w = np.linspace(-20.0, 20.0, resolution)
    dd, ww = np.meshgrid(d, w)
    inside = _raw_value(cert, dd, ww) <= cert.level
    return float(inside.sum() * (d[1] - d[0]) * (w[1] - w[0]))
