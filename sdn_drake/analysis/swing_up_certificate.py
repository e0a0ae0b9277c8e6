"""Do the pump and spin modes bring every state of the strip |theta_dot| <= W to the balance
switch set? An energy argument checked by interval arithmetic, plus a simulated time bound.

The energy relative to resting upright is E = I w^2 / 2 + (m g l / 2)(cos e - 1) (J), with e =
wrap(theta - pi) (rad), w = theta_dot (rad/s); along the loop dE/dt = w (u - c w) (W) for the
applied torque u (N m) and damping c. The swing-up argument (Burridge et al. funnels, energy
shaping) is:

1. **Energy moves towards the upright level.** Wherever pump or spin is chosen, E dE/dt <= 0:
   pump raises E below the upright energy, spin lowers it above. This is checked on every cell of
   a grid of the strip by *interval arithmetic* on the law (exact interval bounds of cos, of the
   linear law, of the monotone saturation and of the products), for every mode the mode map
   returns at the cell's corners and centre. A cell is *proved* when the upper bound of
   E dE/dt is <= 0, *violating* when its lower bound is > 0 (the wrong mode or a law that pumps
   the wrong way), otherwise *inconclusive* (cells that straddle E = 0 or w = 0, where the
   sign is not decided by an interval). Limitation stated in the result: the learned mode map is a
   callable, evaluated at samples; between samples it is not bounded (no interval propagation
   through the network).
2. **The switch set is reached in bounded time.** Checked by simulation only: the hybrid loop
   (modes from ``mode_of`` every control period, zero-order hold, fixed-step RK4) from a grid of
   the strip; the largest time to the first balance sample is reported, and the start states that
   do not reach it within the horizon.
3. **Fixed points.** A pump law u = kd w (kd > 0) holds the hanging rest: it is an equilibrium
   of the pump loop that no energy argument can leave. It is found, linearised, and reported: the
   certificate then covers the strip *minus* that point (repelling when kd > 0: every other state
   leaves its neighbourhood).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, NamedTuple, Sequence

import numpy as np

from sdn_drake.analysis.stability import rk4_step
from sdn_drake.pendulum import GYM_PENDULUM, PendulumSpec


@dataclass
class SwingUpCertificate:
    """Result of :func:`certify_swing_up` (units: rad, rad/s, J, s)."""

    speed_limit: float
    cells: int
    cells_proved: int
    cells_inconclusive: int
    cells_violating: int
    violating_cells: list            # [e_lo, e_hi, w_lo, w_hi, mode] of each violating cell
    violating_summary: dict | None   # ranges of theta_up, |theta_dot|, E over violating cells
    inconclusive_area_fraction: float
    balance_cells: int
    fixed_points: list               # pump/spin equilibria outside the switch set
    simulated_starts: int
    max_time_to_switch: float        # s, over the starts that reached it
    unreached_starts: list           # Drake states that did not reach the switch set
    horizon: float
    verdict: str
    reason: str
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def _cos_interval(lo, hi):
    """Exact bounds of cos on [lo, hi] (arrays, hi - lo < 2 pi)."""
    c_lo, c_hi = np.minimum(np.cos(lo), np.cos(hi)), np.maximum(np.cos(lo), np.cos(hi))
    has_max = np.floor(hi / (2 * math.pi)) * 2 * math.pi >= lo          # a multiple of 2 pi
    has_min = np.floor((hi - math.pi) / (2 * math.pi)) * 2 * math.pi + math.pi >= lo
    return np.where(has_min, -1.0, c_lo), np.where(has_max, 1.0, c_hi)


def _product(a_lo, a_hi, b_lo, b_hi):
    p = np.stack([a_lo * b_lo, a_lo * b_hi, a_hi * b_lo, a_hi * b_hi])
    return p.min(axis=0), p.max(axis=0)


def energy_interval(e_lo, e_hi, w_lo, w_hi, spec: PendulumSpec = GYM_PENDULUM):
    """Exact bounds of E (J) over cells [e_lo, e_hi] x [w_lo, w_hi]."""
    w2_lo = np.where((w_lo <= 0) & (w_hi >= 0), 0.0, np.minimum(w_lo ** 2, w_hi ** 2))
    w2_hi = np.maximum(w_lo ** 2, w_hi ** 2)
    c_lo, c_hi = _cos_interval(e_lo, e_hi)
    mgl2 = spec.rod_mass * spec.gravity * spec.rod_length / 2.0
    return (0.5 * spec.inertia * w2_lo + mgl2 * (c_lo - 1.0),
            0.5 * spec.inertia * w2_hi + mgl2 * (c_hi - 1.0))


def power_interval(kp, kd, cells, spec: PendulumSpec = GYM_PENDULUM):
    """Bounds of dE/dt = w (sat(kp e + kd w) - c w) (W) over ``cells``: (e_lo, e_hi, w_lo,
    w_hi) arrays (rad, rad/s; |e| <= pi, no wrap inside)."""
    e_lo, e_hi, w_lo, w_hi = cells
    z = np.stack([kp * e_lo + kd * w_lo, kp * e_lo + kd * w_hi, kp * e_hi + kd * w_lo,
                  kp * e_hi + kd * w_hi])
    limit = spec.torque_limit
    u_lo, u_hi = np.clip(z.min(axis=0), -limit, limit), np.clip(z.max(axis=0), -limit, limit)
    p_lo, p_hi = _product(w_lo, w_hi, u_lo, u_hi)
    if spec.damping:
        w2_lo = np.where((w_lo <= 0) & (w_hi >= 0), 0.0, np.minimum(w_lo ** 2, w_hi ** 2))
        w2_hi = np.maximum(w_lo ** 2, w_hi ** 2)
        p_lo, p_hi = p_lo - spec.damping * w2_hi, p_hi - spec.damping * w2_lo
    return p_lo, p_hi


def _check_inputs(laws, balance_mode, speed_limit):
    laws = [tuple(float(g) for g in law) for law in laws]
    if any(len(law) != 2 or not all(map(math.isfinite, law)) for law in laws):
        raise ValueError(f"laws must be finite (kp, kd) pairs per mode, got {laws}")
    if not 0 <= balance_mode < len(laws):
        raise ValueError(f"balance_mode must be in [0, {len(laws)}), got {balance_mode}")
    if not speed_limit > 0:
        raise ValueError(f"speed_limit must be > 0 rad/s, got {speed_limit}")
    return laws


def _modes(mode_of, states) -> np.ndarray:
    modes = np.asarray(mode_of(states)).astype(int).reshape(-1)
    if modes.shape != (len(states),):
        raise ValueError(f"mode_of must return one mode per state, got shape {modes.shape} for "
                         f"{len(states)} states")
    return modes


class SwitchingLaws(NamedTuple):
    """A switching pendulum controller as plain numbers: ``mode_of``, its vectorised mode map
    (Drake states (N, 2) -> modes (N,), e.g. ``policy.mode``); ``laws``, (kp, kd) per mode
    (N m/rad, N m s/rad) on e = wrap(theta - pi) and theta_dot; ``balance_mode``, the index of
    its balance mode."""

    mode_of: Callable
    laws: Sequence
    balance_mode: int


def simulate_hybrid(controller: SwitchingLaws, states, spec: PendulumSpec = GYM_PENDULUM,
                    horizon: float = 20.0, stop_mode: int | None = None,
                    substeps: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """The hybrid loop at the control rate (modes and laws sampled every control period, held;
    RK4 with ``substeps`` steps per period), vectorised over Drake start states (N, 2).

    Returns (final states (N, 2), time of the first sample in ``stop_mode`` (s, inf if none)).
    """
    mode_of = controller.mode_of
    laws = np.asarray(controller.laws, dtype=float)
    x = np.array(states, dtype=float)
    dt = spec.control_period / substeps
    limit = spec.torque_limit
    first = np.full(len(x), math.inf)
    for k in range(int(round(horizon / spec.control_period)) + 1):
        modes = _modes(mode_of, x)
        if stop_mode is not None:
            hit = (modes == stop_mode) & ~np.isfinite(first)
            first[hit] = k * spec.control_period
        if k * spec.control_period >= horizon:
            break
        e = np.mod(x[:, 0], 2 * math.pi) - math.pi
        u = np.clip(laws[modes, 0] * e + laws[modes, 1] * x[:, 1], -limit, limit)
        theta, w = x[:, 0], x[:, 1]

        def f(th, om):
            return om, spec.acceleration(th, om, u)
        for _ in range(substeps):
            theta, w = rk4_step(f, theta, w, dt)
        x = np.stack([theta, w], axis=1)
    return x, first


def _fixed_points(mode_of, laws, balance_mode, spec) -> list:
    """Equilibria of each non-balance mode loop on theta_dot = 0 (Newton on a sin e + b kp e = 0
    from many starts), outside the balance switch set, with linearised eigenvalues."""
    a, b = spec.gravity_coefficient, spec.torque_coefficient
    found = []
    for mode, (kp, kd) in enumerate(laws):
        if mode == balance_mode:
            continue
        for guess in np.linspace(-math.pi, math.pi, 13):
            e = guess
            for _ in range(50):
                g, dg = a * math.sin(e) + b * kp * e, a * math.cos(e) + b * kp
                if abs(dg) < 1e-12:
                    break
                e -= g / dg
            if not (-math.pi <= e <= math.pi) or abs(a * math.sin(e) + b * kp * e) > 1e-9:
                continue
            if abs(kp * e) > spec.torque_limit:
                continue
            state = np.array([[e + math.pi, 0.0]])
            if int(_modes(mode_of, state)[0]) != mode:
                continue
            if any(abs(f["state"][0] - state[0, 0]) < 1e-6 and f["mode"] == mode
                   for f in found):
                continue
            jac = np.array([[0.0, 1.0], [a * math.cos(e) + b * kp, b * (kd - spec.damping)]])
            eig = np.linalg.eigvals(jac)
            found.append({"mode": mode, "state": state[0].tolist(),
                          "eigenvalues": [[float(v.real), float(v.imag)] for v in eig],
                          "repelling": bool(np.all(eig.real > 0))})
    return found


def certify_swing_up(controller: SwitchingLaws, spec: PendulumSpec = GYM_PENDULUM,
                     speed_limit: float = 8.0, cells: int = 200, simulation_grid: int = 41,
                     horizon: float = 20.0) -> SwingUpCertificate:
    """Energy certificate of the pump/spin modes of ``controller`` on the strip
    |theta_dot| <= speed_limit; the balance mode's switch set is the target.

    Args:
        spec: the pendulum; speed_limit: W (rad/s); cells: the interval grid is cells x cells;
        simulation_grid: the time bound is simulated from simulation_grid^2 starts;
        horizon: simulated time per start (s).
    """
    mode_of, balance_mode = controller.mode_of, controller.balance_mode
    laws = _check_inputs(controller.laws, balance_mode, speed_limit)
    if cells < 2 or simulation_grid < 2:
        raise ValueError("cells and simulation_grid must be >= 2")
    edges_e = np.linspace(-math.pi, math.pi, cells + 1)
    edges_w = np.linspace(-speed_limit, speed_limit, cells + 1)
    e_lo, w_lo = (g.ravel() for g in np.meshgrid(edges_e[:-1], edges_w[:-1]))
    e_hi, w_hi = (g.ravel() for g in np.meshgrid(edges_e[1:], edges_w[1:]))
    samples = [(e_lo, w_lo), (e_lo, w_hi), (e_hi, w_lo), (e_hi, w_hi),
               (0.5 * (e_lo + e_hi), 0.5 * (w_lo + w_hi))]
    seen = np.stack([_modes(mode_of, np.stack([e + math.pi, w], axis=1)) for e, w in samples])
    energy_lo, energy_hi = energy_interval(e_lo, e_hi, w_lo, w_hi, spec)
    proved = np.ones(len(e_lo), bool)
    violating = np.zeros(len(e_lo), bool)
    balance_cell = np.all(seen == balance_mode, axis=0)
    violations = []
    for mode, (kp, kd) in enumerate(laws):
        if mode == balance_mode:
            continue
        uses = np.any(seen == mode, axis=0)
        p_lo, p_hi = power_interval(kp, kd, (e_lo, e_hi, w_lo, w_hi), spec)
        ep_lo, ep_hi = _product(energy_lo, energy_hi, p_lo, p_hi)
        proved &= ~uses | (ep_hi <= 0.0)
        bad = uses & (ep_lo > 0.0)
        violating |= bad
        violations += [[float(e_lo[i]), float(e_hi[i]), float(w_lo[i]), float(w_hi[i]), mode]
                       for i in np.flatnonzero(bad)]
    non_balance = ~balance_cell
    inconclusive = non_balance & ~proved & ~violating
    # time to the switch set, by simulation
    start_e = np.linspace(-math.pi, math.pi, simulation_grid)
    start_w = np.linspace(-speed_limit, speed_limit, simulation_grid)
    ee, ww = (g.ravel() for g in np.meshgrid(start_e, start_w))
    starts = np.stack([ee + math.pi, ww], axis=1)
    _, first = simulate_hybrid(controller._replace(laws=laws), starts, spec, horizon,
                               balance_mode)
    reached = np.isfinite(first)
    fixed = _fixed_points(mode_of, laws, balance_mode, spec)
    n_violating = int(violating.sum())
    summary = None
    if n_violating:
        summary = {"theta_up_range": [float(e_lo[violating].min()), float(e_hi[violating].max())],
                   "abs_theta_dot_range": [float(np.minimum(np.abs(w_lo), np.abs(w_hi))[
                       violating].min()), float(np.maximum(np.abs(w_lo), np.abs(w_hi))[
                           violating].max())],
                   "energy_range_J": [float(energy_lo[violating].min()),
                                      float(energy_hi[violating].max())],
                   "modes": sorted({int(v[4]) for v in violations})}
        band = float(np.max(np.maximum(np.abs(energy_lo), np.abs(energy_hi))[violating]))
        outside = non_balance & ((energy_lo > band) | (energy_hi < -band))
        summary["energy_band_J"] = band
        summary["cells_outside_band_proved_fraction"] = float(
            proved[outside].mean()) if outside.any() else 0.0
        verdict = "failed"
        reason = (f"{n_violating} of {len(e_lo)} cells where a non-balance mode drives the energy "
                  f"away from the upright level (proved by interval arithmetic): "
                  f"modes {summary['modes']} at theta_up in "
                  f"[{summary['theta_up_range'][0]:.2f}, {summary['theta_up_range'][1]:.2f}] rad, "
                  f"|theta_dot| in [{summary['abs_theta_dot_range'][0]:.2f}, "
                  f"{summary['abs_theta_dot_range'][1]:.2f}] rad/s, E in "
                  f"[{summary['energy_range_J'][0]:.2f}, {summary['energy_range_J'][1]:.2f}] J "
                  f"(outside the band |E| <= {band:.2f} J, "
                  f"{summary['cells_outside_band_proved_fraction']:.1%} of the cells are proved "
                  f"to move E towards it, the rest straddle theta_dot = 0); "
                  f"simulation: {int(reached.sum())} of {len(starts)} starts reach the switch "
                  f"set, the slowest after {float(first[reached].max()) if reached.any() else math.inf:.2f} s")
    elif not reached.all():
        verdict = "failed"
        reason = (f"{int((~reached).sum())} of {len(starts)} simulated starts do not reach the "
                  f"balance switch set within {horizon} s")
    else:
        verdict = "certified (energy) + checked by simulation (time bound)"
        reason = ("E dE/dt <= 0 proved by interval arithmetic on every pump/spin cell except "
                  f"{int(inconclusive.sum())} inconclusive cells that straddle E = 0 or "
                  "theta_dot = 0; every simulated start reaches the balance switch set within "
                  f"{float(first[reached].max()):.2f} s")
    notes = ["the mode map is sampled at cell corners and centres, not bounded between samples",
             "the time bound is from simulation at the control rate, not proved"]
    if fixed:
        notes.append("pump/spin equilibria outside the switch set (never leave if started "
                     "exactly there): " + "; ".join(
                         f"mode {f['mode']} at theta={f['state'][0]:.4f} rad, "
                         f"{'repelling' if f['repelling'] else 'NOT repelling'}" for f in fixed))
        if verdict != "failed":
            verdict += ", except at the listed equilibria"
    return SwingUpCertificate(
        speed_limit=float(speed_limit), cells=int(len(e_lo)),
        cells_proved=int((non_balance & proved).sum()),
        cells_inconclusive=int(inconclusive.sum()), cells_violating=n_violating,
        violating_cells=violations[:50], violating_summary=summary,
        inconclusive_area_fraction=float(inconclusive.mean()),
        balance_cells=int(balance_cell.sum()), fixed_points=fixed,
        simulated_starts=int(len(starts)),
        max_time_to_switch=float(first[reached].max()) if reached.any() else math.inf,
        unreached_starts=starts[~reached][:50].tolist(), horizon=float(horizon),
        verdict=verdict, reason=reason, notes=notes)
