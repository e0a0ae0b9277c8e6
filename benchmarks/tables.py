"""Writes the generated result tables into README.md and the docs from the stored results.

A generated table sits between ``<!-- NAME table: generated, do not edit -->`` and
``<!-- end of NAME table -->``; its numbers come from ``docs/results/NAME.json`` and nowhere
else. Two kinds of stored result:

- a benchmark's ``results.json`` (``identify_systems``: its rows, and the command, machine and
  versions that made them), formatted by the benchmark's own ``table``;
- a task's ``metrics.json`` (``pendulum``, ``inspection``, ``suitcase``, and the ``options``
  table's ``options_pendulum`` and ``options_inspection``) with the command and machine that
  made it, stored by ``tables.py store NAME RUN/metrics.json --command "..."``.

After a run, store it and rewrite the tables:

    .venv/bin/python benchmarks/tables.py store pendulum out/pendulum/metrics.json --command "make demo"
    .venv/bin/python benchmarks/tables.py

``tests/test_docs_tables.py`` checks that every table in the files equals what this writes.
"""

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import identify_systems  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
FILES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

PAPER_TABLE_1 = {"teacher": "−0.812 ± 0.514", "sdn": "−0.857 ± 0.621", "fc": "−0.850 ± 0.538"}
"""Burke et al. (2019), Table 1: mean per-step reward ± standard deviation (the paper's)."""
PAPER_TABLE_2 = {"sdn": "0.8°", "cnn": "1.47°", "mdn": "3.95°"}
"""Burke et al. (2019), Table 2: goal RMSE of the inspection task (the paper's)."""


def _minus(text: str) -> str:
    return text.replace("-", "−")


def pendulum_table(metrics: dict) -> str:
    """Table 1 beside the paper's: each controller's mean per-step reward over the evaluation
    episodes (± standard deviation over episodes)."""
    names = {"teacher": "hybrid teacher", "sdn": "SDN (restart chosen by likelihood)",
             "fc": "fully connected", "mdn": "mixture density network",
             "moe": "mixture of linear experts, EM (chosen by likelihood)"}
    lines = ["| controller | this project | paper (Table 1) |", "|---|---|---|"]
    for key, label in names.items():
        row = metrics["controllers"][key]
        mean = _minus(f"{row['mean_reward']:.3f}")
        lines.append(f"| {label} | {mean} ± {row['std_reward']:.3f} | "
                     f"{PAPER_TABLE_1.get(key, '–')} |")
    t = metrics["targets"]
    lines += ["", f"{metrics['config']['eval_episodes']} evaluation episodes; "
              f"{t['seeds_meeting_all']} of {t['seeds_total']} SDN restarts meet every target."]
    return "\n".join(lines) + "\n"


def inspection_table(metrics: dict) -> str:
    """Table 2 beside the paper's: goal RMSE per test frame, and the closed loop's tour."""
    names = {"sdn": "SDN (restart chosen by likelihood)", "cnn": "CNN (same encoder and loss)",
             "mdn": f"MDN (same encoder and loss, K = {metrics['num_goals']})"}
    lines = ["| model | goal RMSE, this project | paper (Table 2) |", "|---|---|---|"]
    for key, label in names.items():
        lines.append(f"| {label} | {metrics['rmse_deg'][key]:.3f}° | {PAPER_TABLE_2[key]} |")
    loop = metrics["closed_loop"]
    lines += ["", f"Goals recovered by the chosen SDN: {metrics['goals_recovered']} of "
              f"{metrics['num_goals']}; restarts recovering every goal: "
              f"{metrics['seeds_recovering_all_goals']} of {len(metrics['sdn_seeds'])}. Closed "
              f"loop from the camera: {loop['goals_reached_in_order']} goals reached in the "
              f"tour's order over {loop['tours_simulated']:g} tours."]
    return "\n".join(lines) + "\n"


def suitcase_table(metrics: dict) -> str:
    """Lid opened past the threshold from the camera image, per model, and the chosen K."""
    names = {"sdn": "SDN (chosen restart)", "cnn": "CNN (goal regressor)",
             "mdn": "MDN (most probable component applied)",
             "oracle": "oracle: the hand-picked goals with a perfect, latching switch"}
    threshold = metrics["opened_angle_deg"]
    lines = [f"| model | lid past {threshold:.0f}° from images | final lid angle (deg) |",
             "|---|---|---|"]
    for key, label in names.items():
        row = metrics["closed_loop"][key]
        final = row["final_lid_deg"]
        lines.append(f"| {label} | {row['successes']} / {row['trials']} | "
                     f"{min(final):.1f}–{max(final):.1f} |")
    under, above = metrics["goal_error_deg"]
    lines += ["", f"K = {metrics['num_modes']} (chosen by {metrics['modes_chosen_by']}); the "
              f"matched goals {under:.2f}° / {above:.2f}° from the hand-picked ones (under the "
              f"lip / above the case)."]
    return "\n".join(lines) + "\n"


def options_table(stored: dict) -> tuple[str, dict]:
    """The options runs of both tasks (``options_pendulum``, ``options_inspection``): each
    method's mean evaluation return, and the target's verdict."""
    lines = ["| task | options scheduler | raw-action learner | zero-shot switch | planner | "
             "target (90 % of the best in a tenth of the raw learner's steps) |",
             "|---|---|---|---|---|---|"]
    made = None
    for task in ("pendulum", "inspection"):
        run = json.loads((RESULTS / f"options_{task}.json").read_text(encoding="utf-8"))
        m, made = run["metrics"], made or {**run["metrics"]["provenance"],
                                           "command": run["command"], "machine": run["machine"]}
        c = m["comparison"]

        def learner(role):
            final = np.mean([r["curve"][-1]["return"] for r in m["learners"][role]])
            first = m["learners"][role][0]
            return (f"{final:.2f} ({first['algorithm'].upper()}, {m['config'][role]['steps']} "
                    f"steps, {len(m['learners'][role])} seeds)")
        planner = m["fixed"].get("planner")
        lines.append(f"| {task} | {learner('scheduler')} | {learner('raw')} | "
                     f"{m['fixed']['zero_shot']['mean']:.2f} | "
                     f"{'–' if planner is None else format(planner['mean'], '.2f')} | "
                     f"{c['verdict']['steps']} |")
    lines += ["", "Mean return on the same evaluation episodes (the learners after training, "
              "the mean over seeds); the target read off the seed-averaged learning curves, "
              "counted in environment steps."]
    return "\n".join(lines) + "\n", made


def _task(formatter):
    def table(stored: dict):
        made = {**stored["metrics"]["provenance"], "command": stored["command"],
                "machine": stored["machine"]}
        return formatter(stored["metrics"]), made
    return table


TABLES = {"identify_systems": lambda stored: (identify_systems.table(stored["rows"]),
                                              stored["provenance"]),
          "pendulum": _task(pendulum_table), "inspection": _task(inspection_table),
          "suitcase": _task(suitcase_table), "options": options_table}
"""Each generated table's name: (its table, what made it) from the stored result."""


def block(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- {name} table: generated, do not edit -->\n)(.*?)"
                      rf"(<!-- end of {name} table -->)", re.S)


def generated(name: str) -> str:
    """The table NAME from ``docs/results/NAME.json``, with a line saying what made it."""
    if name == "options":           # two stored runs, read by the formatter
        table, made = options_table({})
    else:
        stored = json.loads((RESULTS / f"{name}.json").read_text(encoding="utf-8"))
        table, made = TABLES[name](stored)
    return (table + f"\n`{made['command']}` on {made['machine']}, sdn-drake "
            f"{made['sdn_drake']} (commit {made['commit'][:10]}), drake {made['drake']}, "
            f"torch {made['torch']}.\n")


def filled(text: str) -> str:
    """``text`` with every generated table it holds written from the stored results."""
    for name in TABLES:
        text = block(name).sub(lambda m, name=name: m[1] + generated(name) + m[3], text)
    return text


def store(name: str, metrics_path: Path, command: str):
    """Stores a task run's metrics.json as ``docs/results/NAME.json`` with its command and
    this machine."""
    metrics = json.loads(Path(metrics_path).read_text(encoding="utf-8"))
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps(
        {"command": command, "machine": identify_systems.machine(), "metrics": metrics},
        indent=2), encoding="utf-8")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="action")
    s = sub.add_parser("store", help="store a task run's metrics.json under docs/results")
    s.add_argument("name", choices=[n for n in TABLES if n not in ("identify_systems",
                                                                    "options")]
                   + ["options_pendulum", "options_inspection"])
    s.add_argument("metrics", type=Path)
    s.add_argument("--command", required=True, help="the command that made the run")
    args = parser.parse_args(argv)
    if args.action == "store":
        store(args.name, args.metrics, args.command)
        print(f"stored docs/results/{args.name}.json")
        return 0
    for path in FILES:
        text = path.read_text(encoding="utf-8")
        if filled(text) != text:
            path.write_text(filled(text), encoding="utf-8")
            print(f"wrote the tables of {path.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
