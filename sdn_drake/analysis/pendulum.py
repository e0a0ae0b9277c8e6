"""Per-mode stability of a pendulum SDN, with Drake's tools, and whether its modes compose.

For every learned mode the closed loop "PendulumPlant + this mode's PD law, held fixed" is built
from Drake primitives (:func:`~sdn_drake.diagrams.fixed_mode.pendulum_mode_loop`), so Drake can
convert it to AutoDiff (equilibria, ``Linearize``); stable equilibria get a region-of-attraction
certificate (:mod:`sdn_drake.analysis.certificates`), and the balance certificate is held
against the SDN's own swing-ups (:mod:`sdn_drake.analysis.composition`). The controller as a
whole, with saturation in the proof, is certified by
:mod:`sdn_drake.analysis.hybrid_certificate`.

Angles: Drake's (theta = 0 hanging down, pi upright). The learned law acts on the wrapped error
wrap(theta - pi); wrapping makes it discontinuous at hanging (a jump of 2 pi |kp|), so each
equilibrium is analysed on one branch of the wrap, e = theta - reference with reference pi
(theta in (0, 2 pi)) or -pi (theta in (-2 pi, 0)).
"""

import math

import numpy as np
from pydrake.examples import PendulumPlant
from pydrake.systems.controllers import LinearQuadraticRegulator
from pydrake.systems.primitives import Linearize
from tqdm import tqdm

from sdn_drake.analysis.certificates import (TAYLOR_DEGREE, TRUSTED_ANGLE, certified_area,
                                             check_certificate, region_of_attraction)
from sdn_drake.analysis.composition import energy_effect, sequential_composition
from sdn_drake.analysis.hybrid_certificate import PendulumAnalysisConfig, certify_hybrid_pendulum
from sdn_drake.analysis.swing_up_certificate import SwitchingLaws
from sdn_drake.analysis.stability import classify, find_equilibrium, linearize_closed_loop
from sdn_drake.checkpoint import CheckpointError
from sdn_drake.diagrams.fixed_mode import pendulum_mode_loop, pendulum_parameters
from sdn_drake.diagrams.pendulum import PendulumClosedLoop, set_pendulum_parameters
from sdn_drake.drake_log import drake_info_held_back
from sdn_drake.laws import wrap_angle
from sdn_drake.pendulum import GYM_PENDULUM, PendulumSpec, state_grid
from sdn_drake.policy import Policy
from sdn_drake.systems.learned import SdnController, as_policy

# Branches of the wrapped error: (name, reference (rad), theta search interval, guess).
BRANCHES = (("upright", math.pi, (math.pi / 2, 3 * math.pi / 2), math.pi),
            ("hanging", math.pi, (0.0, math.pi / 2), 0.0),
            ("hanging", -math.pi, (-math.pi / 2, 0.0), 0.0))


def check_pendulum_checkpoint(policy: Policy):
    """Raises CheckpointError unless the checkpoint is a pendulum-family SDN."""
    family = policy.family
    problems = []
    if policy.model != "sdn":
        problems.append(f"it is an {policy.model!r} model, not an SDN")
    if policy.observation != "state":
        problems.append(f"its switch reads the {policy.observation}, not the state")
    if family.num_joints != 1:
        problems.append(f"it has {family.num_joints} joints, not 1")
    if not family.wrap_mask.all():
        problems.append("its position error is not wrapped")
    if family.has_integral:
        problems.append("its laws have an integral term")
    if "reference" in family.learned or abs(family.default("reference")[0] - math.pi) > 1e-12:
        problems.append("its reference is not fixed at upright (pi)")
    if problems:
        raise CheckpointError(f"{policy.path}: the pendulum stability analysis needs a "
                              f"single-joint PD SDN with reference fixed at upright: "
                              + "; ".join(problems))


def mode_equilibria(kp: float, kd: float, spec: PendulumSpec = GYM_PENDULUM) -> list[dict]:
    """Equilibria of one mode's closed loop, found and linearised by Drake, with verdicts."""
    configure = pendulum_parameters(spec)
    found = []
    for name, reference, (lo, hi), guess in BRANCHES:
        diagram = pendulum_mode_loop(kp, kd, reference, spec.torque_limit)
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


def _cached(rollout):
    """``rollout`` remembering its episodes by start state (the composition checks share
    them)."""
    seen = {}

    def cached(x0):
        key = tuple(np.asarray(x0, dtype=float))
        if key not in seen:
            seen[key] = rollout(x0)
        return seen[key]
    return cached


def analyse_pendulum_checkpoint(checkpoint, teacher_gains: tuple[float, float] | None = None,
                                config: PendulumAnalysisConfig | None = None,
                                spec: PendulumSpec = GYM_PENDULUM,
                                progress: bool = False) -> dict:
    """The whole analysis of one pendulum SDN checkpoint, as the dict of ``stability.json``;
    ``teacher_gains``: (kp, kd) of the teacher's balance law, compared with the learned one and
    Drake's LQR; ``config``: how much runs (default ``PendulumAnalysisConfig()``)."""
    config = PendulumAnalysisConfig() if config is None else config
    with drake_info_held_back():
        return _analyse(as_policy(checkpoint), teacher_gains, config, spec, progress)


def _analyse(policy, teacher_gains, config: PendulumAnalysisConfig, spec, progress) -> dict:
    grid_resolution, boundary_samples = config.grid_resolution, config.boundary_samples
    swing_up_episodes, seed = config.swing_up_episodes, config.seed
    check_pendulum_checkpoint(policy)
    _, _, grid = state_grid(grid_resolution)
    modes, certificates = [], {}
    for k in tqdm(range(policy.num_modes), desc="stability" if progress else None,
                  disable=not progress, leave=False, unit="mode"):
        law = policy.parameters(k)
        kp, kd = float(law["kp"][0]), float(law["kd"][0])
        equilibria = mode_equilibria(kp, kd, spec)
        certificate = None
        for eq in equilibria:
            if eq["stable"] and not eq["saturated"]:
                cert = region_of_attraction(kp, kd, eq["state"], eq["branch_reference"], spec)
                area = certified_area(cert)
                certificate = {"equilibrium": eq["name"], "state": eq["state"],
                               "polynomial": cert.polynomial_text(), "variables":
                               ["d = theta - theta*", "w = theta_dot - theta_dot*"],
                               "level": cert.level, "level_limited_by": cert.limited_by,
                               "area": area, "boundary": cert.boundary(120).tolist(),
                               "approximation": f"Taylor polynomial of degree {TAYLOR_DEGREE} of "
                               f"sin about theta*, trusted for |d| <= {TRUSTED_ANGLE:.3f} rad "
                               f"(error <= 1e-3); unsaturated law",
                               "check": check_certificate(policy.family, policy.mode_table[k],
                                                          cert, eq["branch_reference"],
                                                          boundary_samples, spec=spec)}
                certificates[k] = (cert, eq)
                break
        modes.append({"mode": k, "parameters": {"kp": kp, "kd": kd,
                                                "noise": float(np.exp(law["log_noise"][0]))},
                      "equilibria": equilibria, "energy": energy_effect(policy, k, grid, spec),
                      "certificate": certificate})
    # The balance mode, identified without labels: a certified stable upright equilibrium.
    upright = [k for k, (c, eq) in certificates.items() if eq["name"] == "upright"]
    composition = whole = None
    balance = None
    if upright:
        balance = upright[0]
        initial = spec.sample_initial_states(swing_up_episodes, seed + 20_000)
        rollout = _cached(PendulumClosedLoop(SdnController(policy), spec).rollout)
        composition = sequential_composition(policy, balance, certificates[balance][0], grid,
                                             initial, spec,
                                             "composition swing-ups" if progress else None,
                                             rollout).to_dict()
        laws = [(m["parameters"]["kp"], m["parameters"]["kd"]) for m in modes]
        whole = certify_hybrid_pendulum(SwitchingLaws(policy.mode, laws, balance), rollout,
                                        spec, config).to_dict()
    learned = None
    if balance is not None:
        learned = (modes[balance]["parameters"]["kp"], modes[balance]["parameters"]["kd"])
    return {"checkpoint": str(policy.path), "modes": modes,
            "sequential_composition": composition, "whole_controller": whole,
            "lqr_comparison": lqr_comparison(learned, teacher_gains, spec)}
