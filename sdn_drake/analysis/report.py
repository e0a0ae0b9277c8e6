"""Writing a stability analysis: stability.json, stability.md and its figures."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sdn_drake.analysis.pendulum import analyse_pendulum_checkpoint  # noqa: E402
from sdn_drake.policy import Policy  # noqa: E402
from sdn_drake.tasks.common import atomic_output_dir, write_json  # noqa: E402


def write_stability_report(result: dict, policy: Policy, out_dir: Path):
    """Writes stability.json, stability.md, certified_regions.png and eigenvalues.png."""
    out_dir = Path(out_dir)
    write_json(out_dir / "stability.json", result)
    (out_dir / "stability.md").write_text(stability_markdown(result))
    _certified_region_figure(result, policy, out_dir / "certified_regions.png")
    _eigenvalue_figure(result, out_dir / "eigenvalues.png")


def analyse_to_folder(checkpoint, out, **kwargs) -> dict:
    """``sdn-drake analyse``: the analysis of one checkpoint, written atomically to ``out``."""
    policy = Policy(checkpoint)
    result = analyse_pendulum_checkpoint(policy, **kwargs)
    with atomic_output_dir(Path(out)) as work:
        write_stability_report(result, policy, work)
    return result


def stability_markdown(result: dict) -> str:
    lines = ["# Per-mode stability of the learned laws (Drake)", "",
             f"Checkpoint: `{result['checkpoint']}`. Each mode's PD law is held fixed in closed "
             "loop with the pendulum (Drake primitives: AffineSystem, Saturation, PendulumPlant); "
             "equilibria are found by Drake's MathematicalProgram on the AutoDiff diagram and "
             "linearised with `Linearize`.", "",
             "| mode | kp | kd | energy | equilibrium | θ* (rad, 0 = hanging) | eigenvalues | "
             "verdict |", "|---|---|---|---|---|---|---|---|"]
    for m in result["modes"]:
        p = m["parameters"]
        for i, eq in enumerate(m["equilibria"] or [None]):
            head = (f"| {m['mode']} | {p['kp']:.3f} | {p['kd']:.3f} | {m['energy']['effect']} "
                    if i == 0 else "| | | | ")
            if eq is None:
                lines.append(head + "| none found | | | |")
                continue
            eig = ", ".join(f"{re:.3f}{im:+.3f}i" for re, im in eq["eigenvalues"])
            sat = " (torque saturated there)" if eq["saturated"] else ""
            lines.append(head + f"| {eq['name']}{sat} | {eq['state'][0]:.4f} | {eig} | "
                         f"{eq['verdict']} |")
    lines += ["", "## Region-of-attraction certificates", ""]
    for m in result["modes"]:
        c = m["certificate"]
        if c is None:
            lines.append(f"- mode {m['mode']}: no certificate (no stable, unsaturated "
                         "equilibrium).")
            continue
        chk = c["check"]
        lines.append(f"- mode {m['mode']} about {c['equilibrium']}: V(d, w) ≤ {c['level']:.4f}, "
                     f"area {c['area']:.3f} rad²/s (level limited by {c['level_limited_by']}); "
                     f"{c['approximation']}. Boundary check ({chk['boundary_samples']} states, "
                     f"{chk['duration_s']:.0f} s): {chk['converged_continuous']:.0%} converge in "
                     f"the true continuous loop, {chk['converged_sampled_20hz']:.0%} with the "
                     "20 Hz zero-order hold.")
        lines.append(f"  V = `{c['polynomial']}`")
    sc = result["sequential_composition"]
    lines += ["", "## Sequential composition", ""]
    if sc is None:
        lines.append("No mode has a certified upright equilibrium, so there is no balance funnel "
                     "to compose with.")
    else:
        lines += [f"- Balance mode (found without labels: the mode with a certified stable upright "
                  f"equilibrium): {sc['balance_mode']}.",
                  f"- Grid states where the SDN picks balance that lie inside its certificate: "
                  f"{_pct(sc['balance_inside_certificate_fraction'])}; certified states where the "
                  f"SDN picks balance: {_pct(sc['certificate_chosen_as_balance_fraction'])}.",
                  f"- Swing-ups ({sc['swing_up_episodes']} SDN closed loops): "
                  f"{sc['entries_into_balance']} switches into balance, "
                  f"{_pct(sc['entries_inside_certificate_fraction'])} of them inside the "
                  f"certificate, "
                  f"{_pct(sc['entries_reaching_certificate_before_leaving_balance_fraction'])} "
                  f"reaching it before leaving balance; "
                  f"{_pct(sc['episodes_ending_balanced_fraction'])} of episodes end balanced."]
    lq = result["lqr_comparison"]
    lines += ["", "## Balance gains beside Drake's LQR", "", f"{lq['note']}.", "",
              "| law | gains [kp, kd] | closed-loop eigenvalues at upright |", "|---|---|---|"]
    for name in ("lqr", "teacher", "learned"):
        if name in lq:
            eig = ", ".join(f"{re:.3f}{im:+.3f}i" for re, im in lq[name]["eigenvalues"])
            gains = ", ".join(f"{g:.3f}" for g in lq[name]["gains"])
            lines.append(f"| {name} | [{gains}] | {eig} |")
    return "\n".join(lines) + "\n"


def _pct(x):
    return "–" if x is None else f"{x:.1%}"


def _certified_region_figure(result: dict, policy: Policy, path: Path):
    from sdn_drake.tasks.pendulum_figures import MODE_COLOURS, state_grid

    theta_up, theta_dot, grid = state_grid(301)
    modes = policy.mode(grid).reshape(len(theta_dot), len(theta_up))
    fig, ax = plt.subplots(figsize=(7, 5), constrained_layout=True)
    ax.pcolormesh(theta_up, theta_dot, modes, cmap=MODE_COLOURS, vmin=-0.5, vmax=2.5,
                  shading="auto", alpha=0.55)
    for m in result["modes"]:
        c = m["certificate"]
        if c is None:
            continue
        boundary = np.array(c["boundary"])
        boundary = np.vstack([boundary, boundary[:1]])
        theta = np.mod(boundary[:, 0], 2 * math.pi) - math.pi
        speed = boundary[:, 1].copy()
        jumps = np.flatnonzero(np.abs(np.diff(theta)) > math.pi) + 1   # the curve wraps at +-pi
        theta, speed = np.insert(theta, jumps, np.nan), np.insert(speed, jumps, np.nan)
        ax.plot(theta, speed, "k-", lw=2, label=f"mode {m['mode']} certificate "
                                                 f"({c['equilibrium']})")
    ax.set_xlabel(r"$\theta$ from upright (rad)")
    ax.set_ylabel(r"$\dot\theta$ (rad/s)")
    ax.set_title("certified regions of attraction over the SDN's mode map")
    handles, labels = ax.get_legend_handles_labels()
    for k in range(policy.num_modes):
        handles.append(plt.Rectangle((0, 0), 1, 1, color=MODE_COLOURS(k % 3), alpha=0.55))
        labels.append(f"SDN picks mode {k}")
    ax.legend(handles, labels, loc="upper right", fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _eigenvalue_figure(result: dict, path: Path):
    fig, ax = plt.subplots(figsize=(6, 4.5), constrained_layout=True)
    markers = {"upright": "o", "hanging": "s"}
    for m in result["modes"]:
        for eq in m["equilibria"]:
            e = np.array(eq["eigenvalues"])
            ax.scatter(e[:, 0], e[:, 1], marker=markers[eq["name"]], s=50,
                       label=f"mode {m['mode']} at {eq['name']}")
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("real part (1/s)")
    ax.set_ylabel("imaginary part (1/s)")
    ax.set_title("closed-loop eigenvalues of each mode at its equilibria")
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    plt.close(fig)
