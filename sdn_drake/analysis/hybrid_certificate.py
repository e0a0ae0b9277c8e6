"""The learned pendulum controller as a whole: saturated balance certificate + swing-up
certificate + do they compose (do the switches into balance land inside the certified region)?

Everything is taken as plain numbers and callables, so this runs on any checkpoint::

    policy = sdn_drake.load(path)
    laws = [(float(policy.parameters(k)["kp"][0]), float(policy.parameters(k)["kd"][0]))
            for k in range(policy.num_modes)]
    rollout = PendulumClosedLoop(SdnController(policy)).rollout
    verdict = certify_hybrid_pendulum(SwitchingLaws(policy.mode, laws, balance_mode), rollout)
    json.dumps(verdict.to_dict())
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from sdn_drake.checks import Checked, at_least, check_seed
from sdn_drake.analysis.saturated_certificate import (
    CertificationFailed, SaturatedCertificateOptions, certify_saturated_balance,
    check_boundary_convergence, true_region_of_attraction, validate_decrease)
from sdn_drake.analysis.swing_up_certificate import SwitchingLaws, certify_swing_up
from sdn_drake.pendulum import GYM_PENDULUM, PendulumSpec


@dataclass
class HybridVerdict:
    """Per part: 'certified', 'checked by simulation only' or 'failed', with the reason and the
    numbers (fractions in [0, 1], areas in rad^2/s, times in s)."""

    balance: dict
    swing_up: dict
    composition: dict
    seconds: float
    parts: dict = field(default_factory=dict)   # part -> {"verdict", "reason"}

    def to_dict(self) -> dict:
        return {"parts": self.parts, "balance": self.balance, "swing_up": self.swing_up,
                "composition": self.composition, "seconds": self.seconds}


def switching_surface(mode_of: Callable, balance_mode: int, resolution: int = 401,
                      speed_limit: float = 8.0) -> np.ndarray:
    """Balance-side Drake states of a resolution^2 grid of the strip that have a non-balance
    4-neighbour: a dense sample of the switching surface into balance."""
    e = np.linspace(-math.pi, math.pi, resolution)
    w = np.linspace(-speed_limit, speed_limit, resolution)
    ee, ww = np.meshgrid(e, w)
    states = np.stack([ee.ravel() + math.pi, ww.ravel()], axis=1)
    balance = (np.asarray(mode_of(states)).reshape(resolution, resolution) == balance_mode)
    edge = np.zeros_like(balance)
    edge[1:, :] |= balance[1:, :] & ~balance[:-1, :]
    edge[:-1, :] |= balance[:-1, :] & ~balance[1:, :]
    edge[:, 1:] |= balance[:, 1:] & ~balance[:, :-1]
    edge[:, :-1] |= balance[:, :-1] & ~balance[:, 1:]
    return states[edge.ravel()]


@dataclass
class PendulumAnalysisConfig(Checked):
    """How much of the pendulum analysis runs (the same settings give the same numbers).

    ``grid_resolution``: the R x R grid of theta_up in [-pi, pi] rad, theta_dot in [-8, 8] rad/s
    over which the modes are mapped; ``boundary_samples``: certificate boundary states simulated
    (continuous and at the zero-order hold); ``swing_up_episodes``: SDN swing-ups from
    ``spec.sample_initial_states(swing_up_episodes, seed + 20_000)`` for the composition checks;
    ``certificate``: the sums-of-squares search of the saturated balance loop.
    """

    grid_resolution: int = 201
    boundary_samples: int = 32
    swing_up_episodes: int = 100
    seed: int = 0
    certificate: SaturatedCertificateOptions = field(default_factory=SaturatedCertificateOptions)

    def validate(self):
        check_seed(self)
        at_least(self, 2, "grid_resolution")
        at_least(self, 1, "boundary_samples", "swing_up_episodes")


def certify_hybrid_pendulum(controller: SwitchingLaws, rollout: Callable | None = None,
                            spec: PendulumSpec = GYM_PENDULUM,
                            config: PendulumAnalysisConfig | None = None) -> HybridVerdict:
    """The three parts of ``controller`` (its mode map, laws and balance mode) and their
    verdicts.

    Args:
        rollout: x0 -> object with ``states`` (T, 2) and ``modes`` (T,) at the control rate (e.g.
            ``PendulumClosedLoop(SdnController(policy)).rollout``); None skips the swing-ups.
        config: the grid, the boundary samples, the swing-ups and the SOS search (default:
            ``PendulumAnalysisConfig()``).
    """
    config = PendulumAnalysisConfig() if config is None else config
    mode_of, laws, balance_mode = controller
    episodes, seed = config.swing_up_episodes, config.seed
    grid_resolution, boundary_samples = config.grid_resolution, config.boundary_samples
    options = config.certificate
    start = time.perf_counter()
    laws = [tuple(float(g) for g in law) for law in laws]
    kp, kd = laws[balance_mode]
    e = np.linspace(-math.pi, math.pi, grid_resolution)
    w = np.linspace(-8.0, 8.0, grid_resolution)
    ee, ww = np.meshgrid(e, w)
    grid = np.stack([ee.ravel() + math.pi, ww.ravel()], axis=1)
    picks_balance = np.asarray(mode_of(grid)) == balance_mode
    parts = {}
    # --- the saturated balance loop
    try:
        cert = certify_saturated_balance(kp, kd, spec, grid[picks_balance]
                                         if picks_balance.any() else None, options)
    except CertificationFailed as failure:
        cert, balance = None, {"error": str(failure)}
        parts["balance"] = {"verdict": "failed", "reason": str(failure)}
    if cert is not None:
        check = check_boundary_convergence(cert, spec, boundary_samples)
        decrease = validate_decrease(cert, spec)
        true_roa = true_region_of_attraction(kp, kd, grid[picks_balance], spec)
        balance = {"certificate": cert.to_dict(), "boundary": cert.boundary(120).tolist(),
                   "boundary_check": check.to_dict(),
                   "dense_v_dot_check": decrease,
                   "balance_grid_states": int(picks_balance.sum()),
                   "balance_grid_inside_certificate": float(
                       np.mean(cert.contains(grid[picks_balance]))),
                   "balance_grid_inside_true_roa_continuous": float(np.mean(true_roa))}
        if check.all_converged and decrease["all_decreasing"]:
            parts["balance"] = {"verdict": "certified", "reason": (
                f"SOS proof ({cert.solver}: {cert.statuses}) for the continuous-time saturated "
                f"loop; {boundary_samples} boundary states converge in Drake simulation, "
                f"continuous and at the {spec.control_period} s zero-order hold (the sampled "
                f"loop is checked by simulation only)")}
        else:
            parts["balance"] = {"verdict": "failed", "reason": (
                f"boundary simulations or the dense V_dot check disagree with the SOS proof: "
                f"{check.to_dict()}, {decrease}")}
    # --- swing-up
    swing = certify_swing_up(SwitchingLaws(mode_of, laws, balance_mode), spec)
    parts["swing_up"] = {"verdict": "failed" if swing.verdict == "failed" else (
        "certified" if "certified" in swing.verdict else "checked by simulation only"),
        "reason": swing.reason}
    # --- composition
    composition = {}
    if cert is not None:
        surface = switching_surface(mode_of, balance_mode)
        composition["switching_surface_states"] = int(len(surface))
        composition["switching_surface_inside_fraction"] = float(
            np.mean(cert.contains(surface))) if len(surface) else None
        if rollout is not None:
            entries, inside, balanced = 0, 0, 0
            for x0 in spec.sample_initial_states(episodes, seed + 20_000):
                r = rollout(x0)
                in_balance = np.asarray(r.modes) == balance_mode
                switch_in = np.flatnonzero(in_balance[1:] & ~in_balance[:-1]) + 1
                entries += len(switch_in)
                inside += int(np.sum(cert.contains(np.asarray(r.states)[switch_in])))
                end = np.asarray(r.states)[-1]
                balanced += int(abs((end[0] % (2 * math.pi)) - math.pi) < 0.05
                                and abs(end[1]) < 0.1)
            composition.update({"episodes": episodes, "entries_into_balance": entries,
                                "entries_inside_fraction": inside / entries if entries else None,
                                "episodes_ending_balanced_fraction": balanced / episodes})
        fraction = composition.get("entries_inside_fraction")
        if parts["balance"]["verdict"] != "certified":
            parts["composition"] = {"verdict": "failed", "reason": "no balance certificate"}
        elif fraction == 1.0 and composition["switching_surface_inside_fraction"] == 1.0:
            parts["composition"] = {"verdict": "certified", "reason": (
                "every sampled switch into balance (swing-ups and the dense switching surface) "
                "lies in the certified region; the surface between grid samples is not bounded")}
        else:
            parts["composition"] = {"verdict": "checked by simulation only", "reason": (
                f"{fraction if fraction is not None else float('nan'):.1%} of the swing-ups' "
                f"switches and {composition['switching_surface_inside_fraction']:.1%} of the "
                f"switching-surface samples lie in the certified region; the others converge "
                f"in simulation only")}
    else:
        parts["composition"] = {"verdict": "failed", "reason": "no balance certificate"}
    return HybridVerdict(balance=balance, swing_up=swing.to_dict(), composition=composition,
                         seconds=time.perf_counter() - start, parts=parts)
