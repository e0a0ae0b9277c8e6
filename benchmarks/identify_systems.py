"""Identification of the test systems (sdn_drake.testing_systems) with modes="auto".

For each system: 10,000 demonstration pairs recorded in Drake; ``identify`` with K chosen by
held-out episodes (K = 1 .. 6); ``--restarts`` final fits, the one of lowest marginal NLL
kept. Measured against the truth (evaluation only): the chosen K, mode agreement of the
chosen restart and of every restart, the largest gain error (relative) and reference error
(deg), and the closed-loop position error (RMS, deg) of the identified SdnController against
the noise-free demonstrator from the same 10 new initial states.

    .venv/bin/python benchmarks/identify_systems.py --out out/identify_bench [--systems ...]
    [--pendulum]

``--pendulum`` adds the shipped pendulum teacher (K = 3, its 10,000 pairs); ``--inspection``
the inspection tour (K = 5) from camera images with the image encoder, with reduced settings
(``--inspection-epochs``, one restart per K, two final restarts). Writes
``results.json`` and ``results.md`` into ``--out`` and prints the table.
"""

import argparse
import json
import time
from pathlib import Path


from sdn_drake import testing_systems
from sdn_drake.diagrams.inspection import DEFAULT_INSPECTION, inspection_goals
from sdn_drake.diagrams.pendulum import record_demonstrations
from sdn_drake.evaluation import best_mode_matching, gain_relative_errors
from sdn_drake.features import ImageEncoderSpec
from sdn_drake.models.selection import ModeSelectionConfig
from sdn_drake.models.training import SdnConfig
from sdn_drake.pendulum import GYM_PENDULUM
from sdn_drake.systems import PendulumEnergyTeacher, SdnController
from sdn_drake.systems.teacher import EnergyTeacherGains
from sdn_drake.tasks.execution import ExecutionConfig
from sdn_drake.tasks.identify import IdentifyConfig, run_identify
from sdn_drake.tasks.inspection import (goals_recovered, inspection_sdn_config,
                                        per_frame_rmse_deg, record_tour)


def config(args) -> IdentifyConfig:
    return IdentifyConfig(seed=0, restarts=args.restarts,
                          execution=ExecutionConfig(workers=args.workers),
                          sdn=SdnConfig(epochs=args.epochs),
                          selection=ModeSelectionConfig(max_modes=6, restarts=args.search_restarts,
                                                        epochs=args.search_epochs))


def bench_system(name: str, args, out: Path) -> dict:
    system = testing_systems.SYSTEMS[name]()
    t0 = time.perf_counter()
    demos = testing_systems.demonstrations(system, args.samples, seed=0)
    result = run_identify(demos, system.family, out / name, config(args), plant=system.model,
                          progress=False, force=True)
    policy = result.policy
    errors = testing_systems.law_errors(system, policy, policy.mode(demos.states),
                                        demos.teacher_mode)
    closed = testing_systems.closed_loop_error(system, SdnController(policy),
                                               system.initial_states(10, seed=1000))
    agreements = [r.mode_agreement for r in result.restarts]
    return {"system": name, "joints": system.family.num_joints, "true_K": system.num_modes,
            "chosen_K": result.num_modes, "samples": len(demos),
            "agreement_chosen": result.mode_agreement,
            "restarts_at_95": int(sum(a >= 0.95 for a in agreements)),
            "restarts": len(agreements), "agreements": agreements, **errors,
            "closed_loop": closed, "curve": result.selection["curve"],
            "seconds": time.perf_counter() - t0}


def bench_pendulum(args, out: Path) -> dict:
    t0 = time.perf_counter()
    noise = 0.05
    demos = record_demonstrations(PendulumEnergyTeacher(action_noise=noise), args.samples, 0,
                                  episode_steps=40)
    family = GYM_PENDULUM.law_family()
    result = run_identify(demos, family, out / "pendulum_teacher", config(args),
                          progress=False, force=True)
    table = EnergyTeacherGains().mode_parameters(noise)
    predicted = result.policy.mode(demos.states)
    matching = best_mode_matching(predicted, demos.teacher_mode, result.num_modes, 3)
    errors = gain_relative_errors(family, result.policy.mode_table, table, matching)
    agreements = [r.mode_agreement for r in result.restarts]
    return {"system": "pendulum_teacher", "joints": 1, "true_K": 3,
            "chosen_K": result.num_modes, "samples": len(demos),
            "agreement_chosen": result.mode_agreement,
            "restarts_at_95": int(sum(a >= 0.95 for a in agreements)),
            "restarts": len(agreements), "agreements": agreements,
            "gain_rel_error": max(errors.values()), "reference_error_deg": None,
            "gain_error_kind": "||K - K*|| / ||K*|| per mode (pump has kp = 0)",
            "closed_loop": None, "curve": result.selection["curve"],
            "seconds": time.perf_counter() - t0}


def bench_inspection(args, out: Path) -> dict:
    t0 = time.perf_counter()
    spec = DEFAULT_INSPECTION
    demos, _ = record_tour(spec, args.inspection_tours, {"seed": 0})
    goals = inspection_goals(spec)
    epochs = args.inspection_epochs
    settings = IdentifyConfig(restarts=2, execution=ExecutionConfig(workers=args.workers),
                              sdn=inspection_sdn_config(epochs=epochs),
                              selection=ModeSelectionConfig(max_modes=7, restarts=1,
                                                            epochs=epochs))
    result = run_identify(demos, spec.law_family(), out / "inspection", settings,
                          encoder=ImageEncoderSpec(), progress=False, force=True)
    table = result.policy.mode_table
    cost = per_frame_rmse_deg(table[:, None], goals[None])
    agreements = [r.mode_agreement for r in result.restarts]
    return {"system": "inspection (images)", "joints": 8, "true_K": spec.num_goals,
            "chosen_K": result.num_modes, "samples": len(demos),
            "agreement_chosen": result.mode_agreement,
            "restarts_at_95": int(sum(a >= 0.95 for a in agreements)),
            "restarts": len(agreements), "agreements": agreements, "gain_rel_error": None,
            "reference_error_deg": float(cost.min(1).max()),
            "goals_recovered_2deg": goals_recovered(table, goals),
            "settings": f"{args.inspection_tours} tours, {epochs} epochs, 1 restart per K, "
                        "2 final restarts",
            "closed_loop": None, "curve": result.selection["curve"],
            "seconds": time.perf_counter() - t0}


def table(rows: list[dict]) -> str:
    lines = ["| system | joints | true K | chosen K | agreement (chosen) | restarts >= 95 % | "
             "gain error | reference error (deg) | closed-loop RMS (deg, median / max) | s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        gain = "–" if r["gain_rel_error"] is None else f"{100 * r['gain_rel_error']:.2f} %"
        ref = "–" if r["reference_error_deg"] is None else f"{r['reference_error_deg']:.3f}"
        c = r["closed_loop"]
        closed = "–" if c is None else f"{c['rms_deg_median']:.3f} / {c['rms_deg_max']:.3f}"
        lines.append(f"| {r['system']} | {r['joints']} | {r['true_K']} | {r['chosen_K']} | "
                     f"{r['agreement_chosen']:.4f} | {r['restarts_at_95']}/{r['restarts']} | "
                     f"{gain} | {ref} | {closed} | {r['seconds']:.0f} |")
    return "\n".join(lines) + "\n"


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
    parser.add_argument("--epochs", type=int, default=150)
    parser.add_argument("--search-restarts", type=int, default=2)
    parser.add_argument("--search-epochs", type=int, default=80)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for name in args.systems:
        rows.append(bench_system(name, args, args.out))
        print(table(rows[-1:]), flush=True)
    if args.pendulum:
        rows.append(bench_pendulum(args, args.out))
        print(table(rows[-1:]), flush=True)
    if args.inspection:
        rows.append(bench_inspection(args, args.out))
        print(table(rows[-1:]), flush=True)
    (args.out / "results.json").write_text(json.dumps(rows, indent=2))
    (args.out / "results.md").write_text(table(rows))
    print(table(rows))


if __name__ == "__main__":
    main()
