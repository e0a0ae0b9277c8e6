"""The speed figures of sdn-drake in one run: SDN training beside the mixture of linear experts
fitted by EM (and beside the SDN's earlier 300-epoch settings), the controllers' step in Drake
closed loop, and the camera recordings of the inspection and suitcase tasks end to end.

Run with ``make bench``. Prints one table and writes ``out/bench/bench.json``. Every controller
runs the same episodes from the same initial states; each closed-loop figure is the best of
``--repeats`` timed runs (the least disturbed by other load on the machine). The SDN and the
mixture of experts fit ``--restarts`` restarts each on the pendulum pipeline's demonstrations
with the pipeline's settings, alternately in this one process (so that load on the machine
falls on both alike). A recording's rate is its frames over the wall time of the whole
recording (physics, rendering and storing every frame, the first frame's set-up included).
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from sdn_drake.diagrams.pendulum import PendulumClosedLoop, record_demonstrations
from sdn_drake.evaluation import best_mode_matching, gain_relative_errors, mode_agreement
from sdn_drake.diagrams.inspection import DEFAULT_INSPECTION
from sdn_drake.diagrams.suitcase import DEFAULT_SUITCASE
from sdn_drake.models.experts import MixtureOfExpertsConfig, fit_mixture_of_experts
from sdn_drake.models.io import save_model
from sdn_drake.models.training import SdnConfig, train_baseline, train_sdn
from sdn_drake.pendulum import GYM_PENDULUM
from sdn_drake.systems import PendulumEnergyTeacher, PolicyController, SdnController
from sdn_drake.tasks.inspection import record_tour
from sdn_drake.tasks.pendulum import PendulumPipelineConfig
from sdn_drake.tasks.suitcase import SuitcasePipelineConfig, record_stage


def episodes_per_second(controller, initial_states, repeats: int) -> float:
    loop = PendulumClosedLoop(controller)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for x0 in initial_states:
            loop.rollout(x0)
        best = min(best, time.perf_counter() - start)
    return len(initial_states) / best


def identification_race(demos, family, sdn_config: SdnConfig,
                        moe_config: MixtureOfExpertsConfig, restarts: int, teacher_table):
    """Fits SDN and mixture-of-experts restarts (seeds 0, 1, ...) alternately. Returns the
    seed-0 SDN and, per model, the mean wall seconds per restart (start included), and the mode
    agreement and largest gain error against the teacher of the restart with the lowest
    marginal NLL (the teacher's labels score, never choose)."""
    fits = {"sdn": lambda seed: train_sdn(demos, family, config=sdn_config, seed=seed),
            "moe": lambda seed: fit_mixture_of_experts(demos, family, moe_config, seed)}
    runs = {name: [] for name in fits}
    for seed in range(restarts):
        for name, fit in fits.items():
            start = time.perf_counter()
            model, history = fit(seed)
            runs[name].append((time.perf_counter() - start, history["final_nll"], model))
    result = {}
    for name, rows in runs.items():
        model = min(rows, key=lambda row: row[1])[2]
        with torch.no_grad():
            modes = model.logits(torch.as_tensor(demos.states)).argmax(-1).numpy()
        k = model.num_modes
        matching = best_mode_matching(modes, demos.teacher_mode, k, 3)
        errors = gain_relative_errors(family, model.mode_table().numpy(), teacher_table,
                                      matching)
        result[name] = {"seconds_per_restart": float(np.mean([row[0] for row in rows])),
                        "mode_agreement": mode_agreement(modes, demos.teacher_mode, k, 3),
                        "gain_rel_error": max(errors.values()), "restarts": restarts}
    result["sdn_fits_at_least_as_fast"] = (result["sdn"]["seconds_per_restart"]
                                           <= result["moe"]["seconds_per_restart"])
    result["sdn_agrees_at_least_as_well"] = (result["sdn"]["mode_agreement"]
                                             >= result["moe"]["mode_agreement"])
    return runs["sdn"][0][2], result


def recording_rates() -> dict:
    """Frames per second of the inspection tour's and the suitcase's camera recordings, end to
    end, with the pipelines' default settings."""
    rates = {}
    start = time.perf_counter()
    demos, _ = record_tour(DEFAULT_INSPECTION, DEFAULT_INSPECTION.tours, {})
    rates["inspection"] = {"frames": len(demos), "seconds": time.perf_counter() - start}
    config = SuitcasePipelineConfig()
    start = time.perf_counter()
    demos = record_stage(DEFAULT_SUITCASE, config, progress=False)
    rates["suitcase"] = {"frames": len(demos), "seconds": time.perf_counter() - start}
    for row in rates.values():
        row["frames_per_second"] = row["frames"] / row["seconds"]
    return rates


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--restarts", type=int, default=3,
                        help="SDN and mixture-of-experts restarts to fit (each)")
    parser.add_argument("--out", type=Path, default=Path("out/bench"))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    family = GYM_PENDULUM.law_family()
    pipeline = PendulumPipelineConfig()
    demos = record_demonstrations(
        PendulumEnergyTeacher(pipeline.teacher, action_noise=pipeline.action_noise),
        pipeline.num_samples, pipeline.seed, start_speed_range=pipeline.demo_start_speed,
        episode_steps=pipeline.demo_episode_steps)
    teacher_table = pipeline.teacher.mode_parameters(pipeline.action_noise)
    sdn, identification = identification_race(demos, family, pipeline.sdn, pipeline.moe,
                                              args.restarts, teacher_table)
    sdn_training_s = identification["sdn"]["seconds_per_restart"]
    start = time.perf_counter()
    train_sdn(demos, family, config=SdnConfig(), seed=0)
    earlier_training_s = time.perf_counter() - start
    fc, _ = train_baseline("regressor", demos, family, config=pipeline.baseline, seed=0)
    initial = GYM_PENDULUM.sample_initial_states(args.episodes, seed=1)
    with tempfile.TemporaryDirectory() as tmp:
        save_model(sdn, Path(tmp) / "sdn.npz")
        save_model(fc, Path(tmp) / "fc.npz")
        rates = {"teacher": episodes_per_second(PendulumEnergyTeacher(), initial, args.repeats),
                 "sdn": episodes_per_second(SdnController(Path(tmp) / "sdn.npz"), initial,
                                            args.repeats),
                 "fc": episodes_per_second(PolicyController(Path(tmp) / "fc.npz"), initial,
                                           args.repeats)}
    step_us = {k: 1e6 / (v * GYM_PENDULUM.episode_steps) for k, v in rates.items()}
    result = {"episodes_per_second": rates, "microseconds_per_step": step_us,
              "sdn_cost_ratio_to_teacher": step_us["sdn"] / step_us["teacher"],
              "sdn_training_seconds": sdn_training_s,
              "sdn_training_seconds_earlier_settings": earlier_training_s,
              "identification": identification, "recordings": recording_rates(),
              "episodes": args.episodes, "repeats": args.repeats}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench.json").write_text(json.dumps(result, indent=2) + "\n")
    print("controller  episodes/s  us/step (whole closed loop)")
    for k in rates:
        print(f"{k:10s}  {rates[k]:10.1f}  {step_us[k]:8.1f}")
    print(f"SDN cost per step / teacher's: {result['sdn_cost_ratio_to_teacher']:.2f} "
          f"(target <= 1.0)")
    print(f"SDN training ({pipeline.num_samples:,} pairs, 1 thread): {sdn_training_s:.1f} s per "
          f"restart ({pipeline.sdn.epochs} epochs of batch {pipeline.sdn.batch_size}; target <= "
          f"5 s); the earlier {SdnConfig().epochs} epochs of batch {SdnConfig().batch_size}: "
          f"{earlier_training_s:.1f} s")
    print(f"identification, {args.restarts} restart(s) each (s per restart, start included; "
          "agreement and largest gain error of the restart chosen by likelihood):")
    for name, label in (("sdn", "SDN"), ("moe", "mixture of experts (EM)")):
        row = identification[name]
        print(f"  {label:24s} {row['seconds_per_restart']:6.1f} s  agreement "
              f"{row['mode_agreement']:.4f}  gain error {row['gain_rel_error']:.4f}")
    print("SDN fits at least as fast as the mixture of experts: "
          f"{'yes' if identification['sdn_fits_at_least_as_fast'] else 'NO'}; agrees at least "
          f"as well: {'yes' if identification['sdn_agrees_at_least_as_well'] else 'NO'}")
    for task, row in result["recordings"].items():
        print(f"{task} camera recording, end to end: {row['frames']} frames in "
              f"{row['seconds']:.1f} s = {row['frames_per_second']:.0f} frames/s (target >= 500)")
    print(f"written: {args.out / 'bench.json'}")


if __name__ == "__main__":
    main()
