"""Identification of the test systems (sdn_drake.testing.systems) with identify's defaults.

For each system: 10,000 demonstration pairs recorded in Drake (seed 0); ``identify`` with
``modes="auto"`` and identify's default settings (``IdentifyConfig()``: 5 final restarts, the
one of lowest marginal NLL kept), timed, with the plant model given (so the modes are analysed
on it); then ``--restarts`` - 5 more final fits at the chosen K (seeds 5, 6, ...), so that the
accuracy is counted over ``--restarts`` (default 10) restarts. Measured against the truth
(evaluation only): the chosen K, mode agreement of the chosen restart and of every restart,
the largest gain error (relative) and reference error (deg), the restarts whose laws all meet
the accuracy the table states, and in closed loop:

- PID systems: the position error (RMS, deg) of the identified SdnController against the
  noise-free demonstrator from the same 10 new initial states;
- underactuated systems (acrobot, cart-pole): swing-up and balance (within 0.05 rad of upright
  for the last 2 s of a 20 s episode, and of a 60 s one) from 10 new starts near hanging, and
  in 20 s from 10 new random starts (the demonstrations' box), for the identified
  SdnController and for the demonstrator, both sampled as the data (and the demonstrator from
  the near-hanging starts moved by 1e-9 rad on the first joint: how chaotic the swing-up is);
  and Drake's ``Linearize``
  of the learned balance mode's continuous loop at upright against the true LQR loop's
  eigenvalues.

    .venv/bin/python benchmarks/identify_systems.py --out out/identify_bench [--systems ...]
    [--pendulum] [--inspection] [--samples N] [--epochs N]

``--epochs`` changes every fit's epochs from identify's default (how much a longer fit
changes the laws and the switch). ``--pendulum`` adds the shipped pendulum teacher (K = 3, its
10,000 pairs); ``--inspection`` the inspection tour (K = 5) from camera images with the image
encoder, with reduced settings.
Writes ``results.json`` (the rows, with the command, the machine and the versions that made
them) and ``results.md`` (:func:`table`) into ``--out`` after every system, and prints the
table. ``docs/results/identify_systems.json`` is such a file; the README's identify table is
``table`` of its rows (``tests/test_docs_tables.py`` checks that they agree).
"""

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from sdn_drake.testing import systems as testing_systems
from sdn_drake.diagrams.fixed_mode import mode_closed_loop
from sdn_drake.diagrams.inspection import DEFAULT_INSPECTION, inspection_goals
from sdn_drake.diagrams.pendulum import record_demonstrations
from sdn_drake.evaluation import best_mode_matching, gain_relative_errors
from sdn_drake.features import ImageEncoderSpec
from sdn_drake.linear_laws import LinearLawFamily
from sdn_drake.models.selection import ModeSelectionConfig
from sdn_drake.pendulum import GYM_PENDULUM
from sdn_drake.policy import Policy
from sdn_drake.systems import PendulumEnergyTeacher, SdnController
from sdn_drake.systems.teacher import EnergyTeacherGains
from sdn_drake.tasks.execution import ExecutionConfig
from sdn_drake.files import atomic_write
from sdn_drake.tasks.common import provenance
from sdn_drake.models.selection import FitProblem
from sdn_drake.tasks.identify import IdentifyConfig, fit_stage, prepare_stage, run_identify
from sdn_drake.tasks.inspection import (goals_recovered, inspection_sdn_config,
                                        per_frame_rmse_deg, record_tour)

GAIN_TOLERANCE = 0.02           # a PID restart's gains within 2 %
REFERENCE_TOLERANCE_DEG = 0.5   # and its setpoints within 0.5 deg
WEIGHT_TOLERANCE = 0.05         # a linear restart's terms within 5 %


DEFAULT_RESTARTS = IdentifyConfig().restarts


def config(args) -> IdentifyConfig:
    """identify's defaults, with ``--epochs`` (the fits' epochs; default identify's) and
    ``--workers``."""
    defaults = IdentifyConfig()
    sdn = defaults.sdn if args.epochs is None else dataclasses.replace(defaults.sdn,
                                                                       epochs=args.epochs)
    return IdentifyConfig(seed=0, sdn=sdn, execution=ExecutionConfig(workers=args.workers))


def extra_restarts(system, demos, result, args, out: Path) -> list:
    """``args.restarts`` - identify's default restarts more final fits at the chosen K, seeds
    following identify's, their checkpoints beside identify's (not timed)."""
    count = args.restarts - DEFAULT_RESTARTS
    if count <= 0:
        return []
    demos, family, _ = prepare_stage(demos, system.family, system.model)
    settings = dataclasses.replace(config(args), seed=DEFAULT_RESTARTS, restarts=count)
    return fit_stage(FitProblem(demos, family, settings.encoder), settings, result.num_modes,
                     out / "extra_checkpoints")


def restart_accuracy(system, out: Path, restarts, demos) -> list[bool]:
    """Per final restart: whether its laws meet the table's accuracy (all K modes)."""
    meets = []
    for restart in restarts:
        folder = "checkpoints" if restart.seed < DEFAULT_RESTARTS else "extra_checkpoints"
        policy = Policy(out / folder / f"sdn_seed{restart.seed}.npz")
        if policy.num_modes != system.num_modes:
            meets.append(False)
            continue
        errors = testing_systems.law_errors(system, policy, policy.mode(demos.states),
                                            demos.teacher_mode)
        if isinstance(system.family, LinearLawFamily):
            meets.append(errors["gain_rel_error"] <= WEIGHT_TOLERANCE)
        else:
            meets.append((errors["gain_rel_error"] is None
                          or errors["gain_rel_error"] <= GAIN_TOLERANCE)
                         and (errors["reference_error_deg"] is None
                              or errors["reference_error_deg"] <= REFERENCE_TOLERANCE_DEG))
    return meets


SWITCH_ACTION_TOLERANCE = 1.0
"""N·m (N for a force): a switch error counts where the two laws' actions differ by more."""


def switch_errors_changing_action(system, policy: Policy, demos, matching: dict) -> float:
    """The fraction of the demonstration samples where the learned switch's mode, matched to
    the demonstrator's (``matching``: learned -> true), is another branch than the
    demonstrator's, and the two true laws' saturated actions there differ by more than
    ``SWITCH_ACTION_TOLERANCE``: the switch errors that change what the controller does (a
    wrong mode where both laws act alike changes nothing)."""
    family, n = system.family, system.family.num_joints
    q, v = demos.states[:, :n], demos.states[:, n:]
    actions = np.stack([family.action(family.unpack(np.broadcast_to(law, (len(demos), len(law)))),
                                      q, v) for law in system.laws])          # (K, N, m)
    chosen = np.array([matching.get(int(k), -1) for k in policy.mode(demos.states)])
    rows = np.arange(len(demos))
    gap = np.abs(actions[np.where(chosen < 0, demos.teacher_mode, chosen), rows]
                 - actions[demos.teacher_mode, rows]).max(-1)
    changed = (chosen != demos.teacher_mode) & ((gap > SWITCH_ACTION_TOLERANCE) | (chosen < 0))
    return float(changed.mean())


def balance_check(system, policy: Policy, errors: dict) -> dict:
    """Drake's Linearize of the learned balance mode's continuous loop at upright against the
    true LQR loop (the plant system linearised there, u = -K (x - x*))."""
    from pydrake.systems.primitives import Linearize
    balance_true = 1
    learned = errors["weights"][str(balance_true)]["learned_mode"]
    upright = system.family.reference_state
    diagram = mode_closed_loop(system.model, policy, learned)
    context = diagram.CreateDefaultContext()
    context.SetContinuousState(upright)
    learned_eig = np.linalg.eigvals(Linearize(diagram, context).A())
    plant = system.make_plant()
    plant_context = plant.CreateDefaultContext()
    plant_context.SetContinuousState(upright)
    state_port, port = testing_systems.plant_ports(plant)
    port.FixValue(plant_context, np.zeros(system.family.num_actions))
    linear = Linearize(plant, plant_context, port.get_index(), state_port.get_index())
    weights = system.family.unpack(system.laws[balance_true])
    gain = np.stack([weights[f"e{i}"] for i in range(len(upright))], -1)      # (m, 2n)
    true_eig = np.linalg.eigvals(linear.A() + linear.B() @ gain)
    learned_eig, true_eig = (np.sort_complex(learned_eig), np.sort_complex(true_eig))
    return {"learned": [[float(e.real), float(e.imag)] for e in learned_eig],
            "true": [[float(e.real), float(e.imag)] for e in true_eig],
            "stable": bool(np.all(learned_eig.real < 0)),
            "max_relative_difference": float(np.max(np.abs(learned_eig - true_eig)
                                                    / np.abs(true_eig)))}


def bench_system(name: str, args, out: Path) -> dict:
    system = testing_systems.SYSTEMS[name]()
    t0 = time.perf_counter()
    demos = testing_systems.demonstrations(system, args.samples, seed=0)
    recorded = time.perf_counter() - t0
    result = run_identify(demos, system.family, out / name, config(args), plant=system.model,
                          progress=False, force=True, verbose=False)
    identify_seconds = result.timings["total_s"]
    restarts = result.restarts + extra_restarts(system, demos, result, args, out / name)
    policy = result.policy
    errors = testing_systems.law_errors(system, policy, policy.mode(demos.states),
                                        demos.teacher_mode)
    agreements = [r.mode_agreement for r in restarts]
    row = {"system": name, "joints": system.family.num_joints,
           "actuators": system.family.num_actions, "true_K": system.num_modes,
           "chosen_K": result.num_modes, "samples": len(demos),
           "agreement_chosen": result.mode_agreement,
           "restarts_at_95": int(sum(a >= 0.95 for a in agreements)),
           "restarts_accurate": int(sum(restart_accuracy(system, out / name, restarts,
                                                         demos))),
           "restarts": len(agreements), "agreements": agreements, **errors,
           "doubts": [d.message for d in result.doubts], "start": result.start["strategy"],
           "curve": result.selection["curve"], "identify_seconds": identify_seconds,
           "recording_seconds": recorded, "timings": result.timings}
    if isinstance(system, testing_systems.DrakeDemonstrator):
        near_hanging = system.starts_near_hanging(10, seed=1000)
        for key, starts, seconds in (("swing_up", near_hanging, 20.0),
                                     ("swing_up_60s", near_hanging, 60.0),
                                     ("random_starts", system.initial_states(10, seed=1000),
                                      20.0)):
            learned = testing_systems.swing_up_successes(
                system, lambda: SdnController(policy), starts, seconds)
            teacher = testing_systems.swing_up_successes(system, system.teacher, starts,
                                                         seconds)
            row[key] = {"learned": learned, "demonstrator": teacher,
                        "learned_where_demonstrator": all(
                            a for a, b in zip(learned, teacher) if b)}
        # How chaotic the swing-up is: the demonstrator from the same starts moved by 1e-9.
        moved = near_hanging + np.r_[1e-9, np.zeros(near_hanging.shape[1] - 1)]
        perturbed = testing_systems.swing_up_successes(system, system.teacher, moved)
        row["swing_up"]["demonstrator_moved_1e-9"] = perturbed
        row["balance_eigenvalues"] = balance_check(system, policy, errors)
        row["switch_errors_changing_action"] = switch_errors_changing_action(
            system, policy, demos, {int(k): v for k, v in errors["matching"].items()})
        row["closed_loop"] = None
    else:
        row["closed_loop"] = testing_systems.closed_loop_error(
            system, SdnController(policy), system.initial_states(10, seed=1000))
    return row


def bench_pendulum(args, out: Path) -> dict:
    t0 = time.perf_counter()
    noise = 0.05
    demos = record_demonstrations(PendulumEnergyTeacher(action_noise=noise), args.samples, 0,
                                  episode_steps=40)
    family = GYM_PENDULUM.law_family()
    result = run_identify(demos, family, out / "pendulum_teacher", config(args),
                          progress=False, force=True, verbose=False)
    table = EnergyTeacherGains().mode_parameters(noise)
    predicted = result.policy.mode(demos.states)
    matching = best_mode_matching(predicted, demos.teacher_mode, result.num_modes, 3)
    errors = gain_relative_errors(family, result.policy.mode_table, table, matching)
    agreements = [r.mode_agreement for r in result.restarts]
    return {"system": "pendulum_teacher", "joints": 1, "actuators": 1, "true_K": 3,
            "chosen_K": result.num_modes, "samples": len(demos),
            "agreement_chosen": result.mode_agreement,
            "restarts_at_95": int(sum(a >= 0.95 for a in agreements)),
            "restarts_accurate": None, "restarts": len(agreements), "agreements": agreements,
            "gain_rel_error": max(errors.values()), "reference_error_deg": None,
            "gain_error_kind": "||K - K*|| / ||K*|| per mode (pump has kp = 0)",
            "closed_loop": None, "curve": result.selection["curve"],
            "doubts": [d.message for d in result.doubts], "start": result.start["strategy"],
            "identify_seconds": result.timings["total_s"],
            "recording_seconds": time.perf_counter() - t0 - result.timings["total_s"]}


def bench_inspection(args, out: Path) -> dict:
    spec = DEFAULT_INSPECTION
    demos, _ = record_tour(spec, args.inspection_tours, {"seed": 0})
    goals = inspection_goals(spec)
    epochs = args.inspection_epochs
    settings = IdentifyConfig(restarts=2, execution=ExecutionConfig(workers=args.workers),
                              sdn=inspection_sdn_config(epochs=epochs),
                              selection=ModeSelectionConfig(max_modes=7, restarts=1,
                                                            epochs=epochs))
    result = run_identify(demos, spec.law_family(), out / "inspection", settings,
                          encoder=ImageEncoderSpec(), progress=False, force=True,
                          verbose=False)
    table = result.policy.mode_table
    cost = per_frame_rmse_deg(table[:, None], goals[None])
    agreements = [r.mode_agreement for r in result.restarts]
    return {"system": "inspection (images)", "joints": 8, "actuators": 8,
            "true_K": spec.num_goals, "chosen_K": result.num_modes, "samples": len(demos),
            "agreement_chosen": result.mode_agreement,
            "restarts_at_95": int(sum(a >= 0.95 for a in agreements)),
            "restarts_accurate": None, "restarts": len(agreements), "agreements": agreements,
            "gain_rel_error": None, "reference_error_deg": float(cost.min(1).max()),
            "goals_recovered_2deg": goals_recovered(table, goals),
            "settings": f"{args.inspection_tours} tours, {epochs} epochs, 1 restart per K, "
                        "2 final restarts",
            "closed_loop": None, "curve": result.selection["curve"],
            "doubts": [d.message for d in result.doubts], "start": result.start["strategy"],
            "identify_seconds": result.timings["total_s"]}


def table(rows: list[dict]) -> str:
    """The results as a Markdown table (one row per system)."""
    lines = ["| system | joints / actuators | true K | chosen K | agreement (chosen) | "
             "restarts ≥ 95 % | restarts accurate | gain error | reference error (deg) | "
             "closed loop | identify (s) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        gain = "–" if r["gain_rel_error"] is None else f"{100 * r['gain_rel_error']:.2f} %"
        ref = "–" if r["reference_error_deg"] is None else f"{r['reference_error_deg']:.3f}"
        if r.get("swing_up"):
            s, e = r["swing_up"], r["balance_eigenvalues"]
            w, long = r["random_starts"], r["swing_up_60s"]
            closed = (f"up and held from near hanging {sum(s['learned'])}/10 in 20 s "
                      f"(demonstrator {sum(s['demonstrator'])}/10; from the starts moved by "
                      f"1e-9: {sum(s['demonstrator_moved_1e-9'])}/10), "
                      f"{sum(long['learned'])}/10 in 60 s ({sum(long['demonstrator'])}/10); "
                      f"from random starts {sum(w['learned'])}/10 in 20 s "
                      f"({sum(w['demonstrator'])}/10); balance eigenvalues within "
                      f"{100 * e['max_relative_difference']:.2f} %; the switch picks the "
                      f"other branch where the laws differ by over {SWITCH_ACTION_TOLERANCE:g} N·m (or N) on "
                      f"{100 * r['switch_errors_changing_action']:.2f} % of the samples")
        elif r["closed_loop"]:
            c = r["closed_loop"]
            closed = f"RMS {c['rms_deg_median']:.3f}° / {c['rms_deg_max']:.3f}°"
        else:
            closed = "–"
        accurate = ("–" if r["restarts_accurate"] is None
                    else f"{r['restarts_accurate']}/{r['restarts']}")
        lines.append(f"| {r['system']} | {r['joints']} / {r['actuators']} | {r['true_K']} | "
                     f"{r['chosen_K']} | {r['agreement_chosen']:.4f} | "
                     f"{r['restarts_at_95']}/{r['restarts']} | {accurate} | {gain} | "
                     f"{ref} | {closed} | {r['identify_seconds']:.0f} |")
    return "\n".join(lines) + "\n"


def machine() -> str:
    """The CPU's model name and the cores this process may use."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{model}, {len(os.sched_getaffinity(0))} cores"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("out/identify_bench"))
    parser.add_argument("--systems", nargs="*", default=list(testing_systems.SYSTEMS))
    parser.add_argument("--pendulum", action="store_true")
    parser.add_argument("--inspection", action="store_true")
    parser.add_argument("--inspection-tours", type=int, default=10)
    parser.add_argument("--inspection-epochs", type=int, default=20)
    parser.add_argument("--samples", type=int, default=10_000)
    parser.add_argument("--restarts", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--epochs", type=int, default=None,
                        help="epochs of every fit (default: identify's, "
                        f"{IdentifyConfig().sdn.epochs})")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    runs = [lambda name=name: bench_system(name, args, args.out) for name in args.systems]
    runs += [lambda: bench_pendulum(args, args.out)] if args.pendulum else []
    runs += [lambda: bench_inspection(args, args.out)] if args.inspection else []
    made = {"command": " ".join(["benchmarks/identify_systems.py", *sys.argv[1:]]),
            "machine": machine(), **provenance()}
    for run in runs:
        rows.append(run())
        print(table(rows[-1:]), flush=True)
        # Written after every system, so a stopped run keeps the rows it finished.
        results = json.dumps({"provenance": made, "rows": rows}, indent=2)
        for name, text in (("results.json", results), ("results.md", table(rows))):
            atomic_write(args.out / name, lambda tmp, text=text: tmp.write_text(text))
    print(table(rows))


if __name__ == "__main__":
    main()

