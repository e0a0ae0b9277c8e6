"""Speed of the pendulum controllers in Drake closed loop, and SDN training time.

Run with ``make bench``. Prints one table and writes ``out/bench/bench.json``. Every controller
runs the same episodes from the same initial states; each figure is the best of ``--repeats``
timed runs (the least disturbed by other load on the machine).
"""

import argparse
import json
import tempfile
import time
from pathlib import Path

import torch

from sdn_drake.diagrams.pendulum import PendulumClosedLoop, record_demonstrations
from sdn_drake.models.io import save_model
from sdn_drake.models.training import BaselineConfig, SdnConfig, train_baseline, train_sdn
from sdn_drake.pendulum import GYM_PENDULUM
from sdn_drake.systems import PendulumEnergyTeacher, PolicyController, SdnController


def episodes_per_second(controller, initial_states, repeats: int) -> float:
    loop = PendulumClosedLoop(controller)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for x0 in initial_states:
            loop.rollout(x0)
        best = min(best, time.perf_counter() - start)
    return len(initial_states) / best


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("out/bench"))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    family = GYM_PENDULUM.law_family()
    demos = record_demonstrations(PendulumEnergyTeacher(action_noise=0.05), 10_000, seed=0,
                                  episode_steps=40)
    start = time.perf_counter()
    sdn, _ = train_sdn(demos, family, config=SdnConfig(), seed=0)
    sdn_training_s = time.perf_counter() - start
    fc, _ = train_baseline("regressor", demos, family, config=BaselineConfig(), seed=0)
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
              "sdn_training_seconds": sdn_training_s, "episodes": args.episodes,
              "repeats": args.repeats}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench.json").write_text(json.dumps(result, indent=2) + "\n")
    print("controller  episodes/s  us/step (whole closed loop)")
    for k in rates:
        print(f"{k:10s}  {rates[k]:10.1f}  {step_us[k]:8.1f}")
    print(f"SDN cost per step / teacher's: {result['sdn_cost_ratio_to_teacher']:.2f} "
          f"(target <= 1.5)")
    print(f"SDN training (10,000 pairs, {SdnConfig().epochs} epochs, 1 thread): "
          f"{sdn_training_s:.1f} s")
    print(f"written: {args.out / 'bench.json'}")


if __name__ == "__main__":
    main()
