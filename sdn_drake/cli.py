"""The ``sdn-drake`` command line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sdn-drake", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("pendulum", help="record, identify and evaluate the pendulum teacher")
    p.add_argument("--out", type=Path, required=True, help="output folder (replaced atomically)")
    p.add_argument("--seeds", type=_positive_int, default=None,
                   help="number of SDN restarts (default 10; 2 with --quick)")
    p.add_argument("--seed", type=int, default=0, help="base seed (default 0)")
    p.add_argument("--workers", type=_positive_int, default=None,
                   help="parallel processes (default: min(2, cores))")
    p.add_argument("--quick", action="store_true", help="small settings for CI and tests")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    i = sub.add_parser("inspection", help="identify the inspection tour's goals from images")
    i.add_argument("--out", type=Path, required=True, help="output folder (replaced atomically)")
    i.add_argument("--seeds", type=_positive_int, default=None,
                   help="number of SDN restarts (default 10; 1 with --quick)")
    i.add_argument("--seed", type=int, default=0)
    i.add_argument("--workers", type=_positive_int, default=None)
    i.add_argument("--quick", action="store_true", help="small settings for CI and tests")
    i.add_argument("--no-progress", action="store_true")
    w = sub.add_parser("sweep", help="ablation sweeps (resumable)")
    w.add_argument("task", choices=["inspection"])
    w.add_argument("--out", type=Path, required=True, help="sweep folder (reused to resume)")
    w.add_argument("--repeats", type=_positive_int, default=10)
    w.add_argument("--workers", type=_positive_int, default=None)
    w.add_argument("--epochs", type=_positive_int, default=60)
    w.add_argument("--no-progress", action="store_true")
    a = sub.add_parser("analyse", help="per-mode stability analysis of a pendulum SDN checkpoint")
    a.add_argument("checkpoint", type=Path)
    a.add_argument("--out", type=Path, required=True, help="output folder (replaced atomically)")
    a.add_argument("--swing-up-episodes", type=_positive_int, default=100)
    a.add_argument("--seed", type=int, default=0)
    return parser


def _pipeline_config(config_class, args):
    """A pipeline config from the shared options: --seed, --seeds, --workers, --quick."""
    overrides = {"seed": args.seed}
    if args.seeds is not None:
        overrides["num_seeds"] = args.seeds
    if args.workers is not None:
        overrides["workers"] = args.workers
    return config_class.quick(**overrides) if args.quick else config_class(**overrides)


def main(argv=None) -> int:
    import signal

    # A terminated run unwinds like an interrupted one, so that no partial output is left.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(128 + signal.SIGTERM))
    args = build_parser().parse_args(argv)
    if args.command == "pendulum":
        from sdn_drake.tasks.pendulum import PendulumPipelineConfig, run_pendulum_pipeline

        config = _pipeline_config(PendulumPipelineConfig, args)
        metrics = run_pendulum_pipeline(args.out, config, progress=not args.no_progress)
        c = metrics["controllers"]
        print("mean per-step reward: " + ", ".join(f"{k} {v['mean_reward']:.3f}"
                                                  for k, v in c.items()))
        print(f"report: {args.out / 'report.md'}")
    elif args.command == "inspection":
        from sdn_drake.tasks.inspection import InspectionPipelineConfig, run_inspection_pipeline

        config = _pipeline_config(InspectionPipelineConfig, args)
        metrics = run_inspection_pipeline(args.out, config, progress=not args.no_progress)
        print("goal RMSE (deg): " + ", ".join(f"{k} {v:.3f}"
                                             for k, v in metrics["rmse_deg"].items()))
        print(f"report: {args.out / 'report.md'}")
    elif args.command == "sweep":
        from sdn_drake.tasks.sweep import run_inspection_sweep

        run_inspection_sweep(args.out, args.repeats, args.workers, args.epochs,
                             progress=not args.no_progress)
        print(f"summary: {args.out / 'sweep.md'}")
    elif args.command == "analyse":
        from sdn_drake.analysis.report import analyse_to_folder
        from sdn_drake.checkpoint import CheckpointError

        try:
            analyse_to_folder(args.checkpoint, args.out,
                              swing_up_episodes=args.swing_up_episodes, seed=args.seed,
                              progress=True)
        except CheckpointError as err:
            print(f"sdn-drake analyse: {err}", file=sys.stderr)
            return 2
        print(f"report: {args.out / 'stability.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
