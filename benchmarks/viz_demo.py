"""What the viz layer costs: pendulum and arm Meshcat replays, GIFs and report.html from short
simulations of the shipped teachers, each step timed.

Run with ``.venv/bin/python benchmarks/viz_demo.py [--out out/viz_demo] [--browser]``. Writes
into ``--out``: ``pendulum_replay.html``, ``arm_replay.html``, ``pendulum.gif``, ``camera.gif``,
``phase.png``, ``report.md``, ``report.html`` and ``timings.json``; with ``--browser`` also the
headless-Chromium screenshots under ``browser/``. The total of the viz steps (not the
simulations, which the pipelines already run) is compared with ``make demo``'s time.
"""

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sdn_drake.diagrams import PendulumClosedLoop, build_inspection_diagram, run_inspection
from sdn_drake.diagrams.inspection import (DEFAULT_INSPECTION, ToolKinematics, inspection_goals,
                                           project_to_image)
from sdn_drake.laws import wrap_angle
from sdn_drake.pendulum import GYM_PENDULUM
from sdn_drake.systems import (MODE_COLOURS, MODE_NAMES, InspectionTeacher, PendulumEnergyTeacher,
                               teacher_mode)
from sdn_drake.viz import (ModeMap, write_arm_replay, write_camera_gif, write_html_report,
                           write_pendulum_gif, write_pendulum_replay)

MAKE_DEMO_SECONDS = 200.0      # `make demo` on this project's 2-core machine (issue 10)
STARTS = {"hanging, at rest": (0.05, 0.0), "sideways, falling": (math.pi / 2, -1.0),
          "fast spin": (0.0, 9.5)}


def teacher_mode_map(resolution: int = 201, max_speed: float = 8.0) -> ModeMap:
    theta_up = np.linspace(-math.pi, math.pi, resolution)
    theta_dot = np.linspace(-max_speed, max_speed, resolution)
    tu, td = np.meshgrid(theta_up, theta_dot)
    return ModeMap(theta_up, theta_dot, teacher_mode(np.stack([tu + math.pi, td], axis=-1)))


def phase_figure(path: Path, episodes, labels):
    """A static PNG: |θ from upright| over time of each episode."""
    fig = Figure(figsize=(6, 2.6), constrained_layout=True)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for e, label in zip(episodes, labels):
        ax.plot(e.times, np.abs(wrap_angle(e.states[:, 0] - math.pi)), label=label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("upright error (rad)")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=100)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("out/viz_demo"))
    parser.add_argument("--browser", action="store_true",
                        help="also open report.html and the pendulum replay in headless "
                             "Chromium and save screenshots under OUT/browser")
    args = parser.parse_args(argv)
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    timings, sizes = {}, {}

    def timed(name, function, *a, **kw):
        start = time.perf_counter()
        result = function(*a, **kw)
        timings[name] = time.perf_counter() - start
        if isinstance(result, Path):
            sizes[name] = result.stat().st_size
        return result

    spec = GYM_PENDULUM
    loop = PendulumClosedLoop(PendulumEnergyTeacher())
    episodes = timed("simulate pendulum (3 x 10 s)",
                     lambda: [loop.rollout(x0) for x0 in STARTS.values()])
    labels = list(STARTS)
    timed("pendulum replay", write_pendulum_replay, out / "pendulum_replay.html", episodes,
          labels, MODE_NAMES, MODE_COLOURS, spec.torque_limit,
          title="teacher from three start states")
    mode_map = teacher_mode_map()
    timed("pendulum GIF", write_pendulum_gif, out / "pendulum.gif", episodes[0].times,
          episodes[0].states, episodes[0].modes, episodes[0].actions, MODE_NAMES,
          MODE_COLOURS, mode_map, spec.torque_limit, title="teacher, from hanging")
    timed("phase PNG", phase_figure, out / "phase.png", episodes, labels)

    inspection = DEFAULT_INSPECTION
    goals = inspection_goals(inspection)
    handles = build_inspection_diagram(InspectionTeacher(inspection, goals), inspection)
    tour = timed("simulate + render inspection tour", run_inspection, handles, 400,
                 stop_after_switches=inspection.num_goals)
    timed("arm replay", write_arm_replay, out / "arm_replay.html", tour.time,
          tour.states[:, :8], goals, tour.teacher_mode, inspection,
          title="teacher's inspection tour")
    goal_pixels = project_to_image(ToolKinematics()(goals), inspection)[tour.teacher_mode]
    timed("camera GIF", write_camera_gif, out / "camera.gif", tour.images, tour.time,
          tour.teacher_mode, [c.name for c in inspection.components],
          [c.rgba[:3] for c in inspection.components], goal_pixels, "teacher's goal",
          title="head camera, 64 x 64")

    rows = ["| episode | start θ (rad), θ̇ (rad/s) | mean reward | final upright error (rad) |",
            "|---|---|---|---|"]
    for label, x0, e in zip(labels, STARTS.values(), episodes):
        rows.append(f"| {label} | {x0[0]:.2f}, {x0[1]:.2f} | "
                    f"{spec.reward(e.states, e.actions).mean():.3f} | "
                    f"{abs(wrap_angle(e.states[-1, 0] - math.pi)):.3f} |")
    def write_report():
        lines = ["# Viz demo: the shipped teachers, replayed", "",
                 "Three 10 s swing-ups of the pendulum teacher (Drake closed loop) and one "
                 f"inspection tour ({len(tour.time)} frames) of the arm teacher.", "",
                 *rows, "", "## What each step cost", "",
                 "| step | seconds | file size (KB) |", "|---|---|---|"]
        lines += [f"| {k} | {v:.2f} | {sizes[k] / 1e3:.0f} |" if k in sizes
                  else f"| {k} | {v:.2f} | |" for k, v in timings.items()]
        (out / "report.md").write_text("\n".join(lines) + "\n")
        return write_html_report(
            out, figures=[("phase.png", "Upright error of each pendulum episode")],
            animations=[("pendulum.gif", "Teacher swing-up from hanging, with its path over "
                         "the teacher's mode map"),
                        ("camera.gif", "The head camera during the tour; ring: the active "
                         "goal, frame colour: the active mode")],
            replays=[("pendulum_replay.html", "Pendulum: the teacher from three start states"),
                     ("arm_replay.html", "Arm: the teacher's inspection tour")])

    timed("report.md + report.html", write_report)
    total = sum(v for k, v in timings.items() if not k.startswith("simulate"))
    if args.browser:
        from sdn_drake.testing.browser import check_in_browser
        report, replay = timed("browser check", check_in_browser, out / "report.html",
                               out / "pendulum_replay.html", out / "browser")
        print(f"browser: {len(report.images)} images loaded, console errors "
              f"{len(report.console_errors) + len(replay.console_errors)}, replay canvas "
              f"changed {replay.changed_fraction:.1%} between t = {replay.times[0]:.2f} and "
              f"{replay.times[1]:.2f} s; screenshots in {out / 'browser'}")
    summary = {"timings_s": timings, "sizes_bytes": sizes, "viz_total_s": total,
               "fraction_of_make_demo": total / MAKE_DEMO_SECONDS}
    (out / "timings.json").write_text(json.dumps(summary, indent=2) + "\n")
    for k, v in timings.items():
        size = f"{sizes[k] / 1e3:8.0f} KB" if k in sizes else ""
        print(f"{k:36s} {v:6.2f} s {size}")
    print(f"viz total (replays, GIFs, figure, report) {total:.1f} s = "
          f"{total / MAKE_DEMO_SECONDS:.1%} of make demo ({MAKE_DEMO_SECONDS:.0f} s)")


if __name__ == "__main__":
    main()
