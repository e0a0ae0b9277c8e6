"""The inspection sweep on a local Ray cluster: wall time against the number of worker nodes.

Run with ``make bench-ray`` (installs the ray extra). For each count in ``--workers`` (default
1 and 2) it starts a cluster on this machine as separate processes, a head node that runs no
jobs (``--num-cpus=0``) and that many worker nodes of one CPU each (each its own ``ray start``
process and raylet), runs the same small sweep there (``--executor ray --ray-address``), stops
the cluster, and checks that every run's numbers equal those of the same sweep on the local
executor. Prints one table and writes ``out/bench_ray/bench_ray.json``. The cluster is always
stopped, also on an error or Ctrl-C.
"""

import argparse
import json
import shutil
import time
from pathlib import Path

from sdn_drake.diagrams.inspection import DEFAULT_INSPECTION
from sdn_drake.tasks.execution import ExecutionConfig
from sdn_drake.tasks.inspection import record_tour
from sdn_drake.tasks.sweep import run_inspection_sweep
from sdn_drake.testing.cluster import LocalRayCluster


def sweep_runs(out: Path, execution: ExecutionConfig, args, data: Path) -> tuple[float, dict]:
    """Seconds for a fresh sweep in ``out``, and its runs by file name."""
    shutil.rmtree(out, ignore_errors=True)
    start = time.perf_counter()
    run_inspection_sweep(out, args.repeats, execution, args.epochs, data_path=data,
                         batch_sizes=(args.batch_size,), inits=("goals",), progress=False)
    seconds = time.perf_counter() - start
    return seconds, {p.name: json.loads(p.read_text()) for p in sorted((out / "runs").iterdir())}


def same_numbers(a: dict, b: dict) -> bool:
    """Every run's RMSEs equal to 1e-9 relative (two local runs differ by ~1e-16)."""
    def close(x, y):
        return abs(x - y) <= 1e-9 * max(abs(x), abs(y), 1e-12)
    return a.keys() == b.keys() and all(
        close(a[k]["rmse_deg"], b[k]["rmse_deg"]) and a[k]["goals_recovered"] ==
        b[k]["goals_recovered"] and all(close(x, y) for x, y in zip(
            a[k]["rmse_deg_per_frame"], b[k]["rmse_deg_per_frame"], strict=True)) for k in a)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2],
                        help="worker node counts to time")
    parser.add_argument("--epochs", type=int, default=8, help="epochs per sweep run")
    parser.add_argument("--repeats", type=int, default=1, help="runs per setting")
    parser.add_argument("--batch-size", type=int, default=32,
                        help="the one batch size swept (4 settings: anneal x regulariser)")
    parser.add_argument("--out", type=Path, default=Path("out/bench_ray"))
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    data = args.out / "inspection_demonstrations.npz"
    if not data.is_file():
        record_tour(DEFAULT_INSPECTION, DEFAULT_INSPECTION.tours, {})[0].save(data)
    local_seconds, local = sweep_runs(args.out / "sweep_local", ExecutionConfig(workers=2),
                                      args, data)
    rows = [{"executor": "local (2 processes)", "workers": 2, "seconds": local_seconds,
             "cluster_start_seconds": None, "same_numbers_as_local": True}]
    for count in args.workers:
        start = time.perf_counter()
        with LocalRayCluster(worker_nodes=count, cpus_per_node=1, head_cpus=0) as cluster:
            started = time.perf_counter() - start
            seconds, runs = sweep_runs(args.out / f"sweep_ray{count}", ExecutionConfig(
                executor="ray", ray_address=cluster.address), args, data)
        rows.append({"executor": f"ray ({count} worker node{'s' * (count > 1)})",
                     "workers": count, "seconds": seconds, "cluster_start_seconds": started,
                     "same_numbers_as_local": same_numbers(local, runs)})
    result = {"runs": len(local), "epochs": args.epochs, "batch_size": args.batch_size,
              "rows": rows}
    (args.out / "bench_ray.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"inspection sweep: {len(local)} runs of {args.epochs} epochs (batch size "
          f"{args.batch_size})")
    print(f"{'executor':<24}{'workers':>8}{'sweep s':>10}{'cluster start s':>17}  same numbers")
    for row in rows:
        start = row["cluster_start_seconds"]
        print(f"{row['executor']:<24}{row['workers']:>8}{row['seconds']:>10.1f}"
              f"{'' if start is None else f'{start:.1f}':>17}  {row['same_numbers_as_local']}")
    if not all(row["same_numbers_as_local"] for row in rows):
        raise SystemExit("a Ray sweep's numbers differ from the local executor's")


if __name__ == "__main__":
    main()
