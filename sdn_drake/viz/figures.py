"""Every figure the pipelines write, drawn on matplotlib ``Figure`` objects.

Nothing here uses ``pyplot`` or changes matplotlib's backend, so importing sdn-drake never
touches a notebook's or a script's own plotting set-up; ``Figure.savefig`` renders with Agg.
"""

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
from matplotlib import colormaps
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from sdn_drake.diagrams.inspection import ToolKinematics, project_to_image
from sdn_drake.laws import wrap_angle
from sdn_drake.pendulum import state_grid
from sdn_drake.systems.teacher import MODE_COLOURS as PENDULUM_MODE_COLOURS
from sdn_drake.systems.teacher import MODE_NAMES

MODE_COLOURS = ListedColormap(PENDULUM_MODE_COLOURS)   # pump, spin, balance
DPI = 110


def _save(fig: Figure, path: Path):
    fig.savefig(path, dpi=DPI)


class ControllerResponse(NamedTuple):
    """One controller over a (θ from upright, θ̇) grid (:func:`sdn_drake.pendulum.state_grid`):
    its torque (N·m) and its mode (as the teacher's index) at every grid state, row by row."""

    torque: np.ndarray
    modes: np.ndarray


def _mode_map_panel(ax, grid, values, title, scale: dict):
    """``values`` over the (θ from upright, θ̇) ``grid`` (two axes, rad and rad/s), coloured by
    ``scale`` (pcolormesh's cmap, vmin, vmax)."""
    theta_up, theta_dot = grid
    image = ax.pcolormesh(theta_up, theta_dot, values.reshape(len(theta_dot), len(theta_up)),
                          shading="auto", **scale)
    ax.set_title(title)
    ax.set_xlabel(r"$\theta$ from upright (rad)")
    return image


# ------------------------------------------------------------------------------ pendulum
def controller_response_figure(path, grid, teacher: ControllerResponse,
                               sdn: ControllerResponse, torque_limit: float):
    """The paper's Figure 1: teacher torque, teacher and SDN mode regions, SDN torque, over the
    (θ from upright, θ̇) ``grid``; ``torque_limit`` in N·m.

    The SDN's modes are to be given as the teacher's indices (by the best matching), so that
    colours correspond.
    """
    fig = Figure(figsize=(17, 4), constrained_layout=True)
    axes = fig.subplots(1, 4)
    torque = dict(cmap="coolwarm", vmin=-torque_limit, vmax=torque_limit)
    modes = dict(cmap=MODE_COLOURS, vmin=-0.5, vmax=2.5)
    im = _mode_map_panel(axes[0], grid, teacher.torque, "(a) teacher torque (N·m)", torque)
    _mode_map_panel(axes[1], grid, teacher.modes, "(b) teacher modes", modes)
    _mode_map_panel(axes[2], grid, sdn.modes, "(c) SDN modes (matched)", modes)
    _mode_map_panel(axes[3], grid, sdn.torque, "(d) SDN torque (N·m)", torque)
    axes[0].set_ylabel(r"$\dot\theta$ (rad/s)")
    fig.colorbar(im, ax=[axes[0], axes[3]], shrink=0.8)
    handles = [Rectangle((0, 0), 1, 1, color=MODE_COLOURS(i)) for i in range(3)]
    axes[2].legend(handles, MODE_NAMES, loc="upper right", fontsize=8)
    _save(fig, path)


def training_curves_figure(path, histories: dict[int, dict], chosen_seed: int):
    """NLL, regulariser and temperature per epoch; the chosen seed bold, the others faint."""
    fig = Figure(figsize=(14, 3.6), constrained_layout=True)
    axes = fig.subplots(1, 3)
    for seed, h in histories.items():
        style = dict(lw=2.0, color="k", label=f"seed {seed} (chosen)") if seed == chosen_seed \
            else dict(lw=0.8, alpha=0.5, label=f"seed {seed}")
        axes[0].plot(h["nll"], **style)
        axes[1].plot(h["regulariser"], **style)
    axes[2].plot(histories[chosen_seed]["temperature"], color="k")
    axes[0].set_title("training NLL per sample (nats)")
    axes[1].set_title("batch cross-entropy regulariser (nats)")
    axes[2].set_title("Gumbel-softmax temperature")
    axes[0].legend(fontsize=7, ncol=2)
    for ax in axes:
        ax.set_xlabel("epoch")
    _save(fig, path)


def mode_usage_figure(path, mode_usage, mode_labels, colour_index):
    """Fraction of demonstration states assigned (argmax) to each learned mode, per epoch;
    ``colour_index[k]`` is the teacher mode matched to learned mode k (colours as Figure 1)."""
    usage = np.asarray(mode_usage)
    fig = Figure(figsize=(6, 3.6), constrained_layout=True)
    ax = fig.subplots()
    ax.stackplot(np.arange(len(usage)), usage.T, labels=mode_labels,
                 colors=[MODE_COLOURS(c % 3) for c in colour_index], alpha=0.85)
    ax.set_xlabel("epoch")
    ax.set_ylabel("fraction of demonstration states")
    ax.set_ylim(0, 1)
    ax.set_title("mode usage per epoch (chosen SDN)")
    ax.legend(loc="upper right", fontsize=8)
    _save(fig, path)


def mode_roles(result: dict) -> dict[int, int]:
    """Learned mode -> the pendulum's role (PUMP, SPIN, BALANCE index), found without labels:
    the certified upright mode balances, one that injects energy pumps, one that removes it
    spins; so that the stability figures use Figure 1's colours."""
    roles = {}
    for m in result["modes"]:
        c = m["certificate"]
        if c is not None and c["equilibrium"] == "upright":
            roles[m["mode"]] = MODE_NAMES.index("balance")
        elif m["energy"]["effect"] == "injects":
            roles[m["mode"]] = MODE_NAMES.index("pump")
        elif m["energy"]["effect"] == "removes":
            roles[m["mode"]] = MODE_NAMES.index("spin")
    return roles


def _wrapped_curve(boundary):
    boundary = np.asarray(boundary)
    boundary = np.vstack([boundary, boundary[:1]])
    theta = np.mod(boundary[:, 0], 2 * math.pi) - math.pi
    speed = boundary[:, 1].copy()
    jumps = np.flatnonzero(np.abs(np.diff(theta)) > math.pi) + 1   # the curve wraps at +-pi
    return np.insert(theta, jumps, np.nan), np.insert(speed, jumps, np.nan)


def certified_regions_figure(path, result: dict, policy):
    """Every certificate's boundary over the SDN's mode map (modes in Figure 1's colours): the
    per-mode ones of the unsaturated Taylor model, and the saturated balance certificate."""
    roles = mode_roles(result)
    theta_up, theta_dot, grid = state_grid(301)
    learned = policy.mode(grid)
    modes = np.vectorize(lambda k: roles.get(int(k), int(k) % 3))(learned)
    fig = Figure(figsize=(7, 5), constrained_layout=True)
    ax = fig.subplots()
    ax.pcolormesh(theta_up, theta_dot, modes.reshape(len(theta_dot), len(theta_up)),
                  cmap=MODE_COLOURS, vmin=-0.5, vmax=2.5, shading="auto", alpha=0.55)
    styles = iter([("k", "-"), ("#444444", ":"), ("#888888", "-.")])
    for m in result["modes"]:
        c = m["certificate"]
        if c is None:
            continue
        colour, line = next(styles)
        ax.plot(*_wrapped_curve(c["boundary"]), color=colour, ls=line, lw=2,
                label=f"mode {m['mode']} ({c['equilibrium']}): unsaturated Taylor model")
    whole = result.get("whole_controller")
    if whole is not None and "boundary" in whole["balance"]:
        ax.plot(*_wrapped_curve(whole["balance"]["boundary"]), color="#c2185b", ls="--", lw=2,
                label="balance, saturated loop (SOS, exact saturation)")
    ax.set_xlabel(r"$\theta$ from upright (rad)")
    ax.set_ylabel(r"$\dot\theta$ (rad/s)")
    ax.set_title("certified regions of attraction over the SDN's mode map")
    handles, labels = ax.get_legend_handles_labels()
    for k in range(policy.num_modes):
        role = roles.get(k)
        handles.append(Rectangle((0, 0), 1, 1, color=MODE_COLOURS(role if role is not None
                                                                  else k % 3), alpha=0.55))
        labels.append(f"SDN picks mode {k}" + (f" ({MODE_NAMES[role]})" if role is not None
                                               else ""))
    ax.legend(handles, labels, loc="upper right", fontsize=7)
    _save(fig, path)


def eigenvalue_figure(path, result: dict):
    """Closed-loop eigenvalues of each mode at each of its equilibria (colour: the mode's role,
    marker: the equilibrium)."""
    roles = mode_roles(result)
    fig = Figure(figsize=(6.5, 4.5), constrained_layout=True)
    ax = fig.subplots()
    markers = iter("osD^v<>p")
    for m in result["modes"]:
        role = roles.get(m["mode"])
        colour = MODE_COLOURS(role if role is not None else m["mode"] % 3)
        for eq in m["equilibria"]:
            e = np.array(eq["eigenvalues"])
            name = f" ({MODE_NAMES[role]})" if role is not None else ""
            ax.scatter(e[:, 0], e[:, 1], marker=next(markers), s=60, color=colour,
                       edgecolors="k", alpha=0.8,
                       label=f"mode {m['mode']}{name} at {eq['name']}, "
                             f"θ* = {eq['state'][0]:+.2f} rad")
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("real part (1/s)")
    ax.set_ylabel("imaginary part (1/s)")
    ax.set_title("closed-loop eigenvalues of each mode at its equilibria")
    ax.legend(fontsize=7)
    _save(fig, path)


# ------------------------------------------------------------------------------ inspection
def switching_sequence_figure(path, sdn, mdn, frames, period: float, goals):
    """The paper's Figure 5: SDN switch probabilities and MDN mixture weights along the
    ``frames`` (Demonstrations with images; time in s at ``period`` s per frame), with the
    teacher's goal (their ``teacher_mode``); ``goals``: (names, colours) of the goals, the
    colours those of their components."""
    test_images, teacher_modes = frames.images, frames.teacher_mode
    goal_names, goal_colours = goals
    fig = Figure(figsize=(10, 6.5), constrained_layout=True)
    axes = fig.subplots(3, 1, sharex=True)
    times = np.arange(len(test_images)) * period
    colours = [goal_colours[k % len(goal_colours)] for k in range(len(goal_names))]
    for ax, policy, title in ((axes[0], sdn, "SDN switch probabilities (mode k)"),
                              (axes[1], mdn, "MDN mixture weights (component k)")):
        p = policy.switch_probabilities(test_images)
        extra = [colormaps["tab10"](k) for k in range(p.shape[1] - len(colours))]
        ax.stackplot(times, p.T, colors=(colours + extra)[:p.shape[1]],
                     labels=[f"{k}" for k in range(p.shape[1])])
        ax.set_ylabel("weight")
        ax.set_title(title)
        ax.legend(loc="upper right", fontsize=7, ncol=p.shape[1], title="k")
    axes[2].step(times, teacher_modes, where="post", color="k")
    axes[2].set_yticks(range(len(goal_names)), goal_names, fontsize=7)
    axes[2].set_ylabel("teacher goal")
    axes[2].set_xlabel("time in the test half (s)")
    _save(fig, path)


def goals_in_image_figure(path, image, true_goals, learned_goals, spec):
    """The paper's Figure 4: true and learned goals (tool point) in the head camera."""
    fk = ToolKinematics()
    fig = Figure(figsize=(5, 5), constrained_layout=True)
    ax = fig.subplots()
    ax.imshow(image)
    true_px = project_to_image(fk(true_goals), spec)
    learned_px = project_to_image(fk(learned_goals), spec)
    ax.scatter(true_px[:, 0], true_px[:, 1], s=120, facecolors="none", edgecolors="w",
               linewidths=2, label="true goals")
    ax.scatter(learned_px[:, 0], learned_px[:, 1], s=25, c="k", label="SDN goals")
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title("identified goals (tool point) in the head camera")
    ax.axis("off")
    _save(fig, path)


def rollouts_in_image_figure(path, sdn, test_images, test_states, spec, steps: int = 30):
    """The paper's Figure 6: rollouts of the computed-torque PD loop (q'' = u) towards the
    goal the SDN predicts from each test frame, projected into the image (tool point)."""
    fk = ToolKinematics()
    fig = Figure(figsize=(5, 5), constrained_layout=True)
    ax = fig.subplots()
    ax.imshow(test_images[0])
    n = sdn.num_joints
    step = max(1, len(test_images) // 24)
    for i in range(0, len(test_images), step):
        q, v = test_states[i, :n].copy(), test_states[i, n:].copy()
        law = sdn.family.unpack(sdn.law_parameters(test_images[i]))
        path_q = []
        for _ in range(steps):
            u = sdn.family.action(law, q, v)
            v = v + spec.control_period * u
            q = q + spec.control_period * v
            path_q.append(q.copy())
        px = project_to_image(fk(np.array(path_q)), spec)
        line, = ax.plot(px[:, 0], px[:, 1], "-", lw=1)
        ax.plot(*px[0], "o", ms=3, color=line.get_color())
        ax.plot(*px[-1], "x", ms=5, color=line.get_color())
    ax.plot([], [], "ko", ms=3, label="start (tool point)")
    ax.plot([], [], "kx", ms=5, label="after 1.5 s")
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title("rollouts from predicted goals (tool point)")
    ax.axis("off")
    _save(fig, path)


# ------------------------------------------------------------------------------ suitcase
def lid_and_mode_figure(path, demonstration, closed_loop, sdn, opened_deg: float):
    """The suitcase's trace: lid angle (deg) and active mode over time, for one demonstration
    (the demonstrator's phase and the SDN's mode read from its frames) and for one closed loop
    (the mode SdnController applied). Both are Demonstrations of one episode with
    ``extras["lid_angle"]`` and ``teacher_mode``."""
    fig = Figure(figsize=(10, 5.5), constrained_layout=True)
    axes = fig.subplots(2, 2, sharex="col", gridspec_kw={"height_ratios": [2, 1]})
    sdn_modes = sdn.mode(demonstration.images)
    for col, (rec, title) in enumerate(((demonstration, "kinesthetic demonstration"),
                                        (closed_loop, "SDN closed loop from images"))):
        top, bottom = axes[0, col], axes[1, col]
        top.plot(rec.time, np.degrees(rec.extras["lid_angle"]), "k-", lw=2)
        top.axhline(opened_deg, color="g", ls="--", lw=1, label=f"open ({opened_deg:.0f}°)")
        top.set_title(title)
        top.set_ylabel("lid angle (deg)")
        top.legend(loc="upper left", fontsize=8)
        if col == 0:
            bottom.step(rec.time, rec.teacher_mode, where="post", color="0.6", lw=4,
                        label="demonstrator's phase")
            bottom.step(rec.time, sdn_modes, where="post", color="#d95f02", lw=1.5,
                        label="SDN mode from the image")
        else:
            bottom.step(rec.time, rec.teacher_mode, where="post", color="#d95f02", lw=1.5,
                        label="mode applied")
        bottom.set_yticks(range(max(2, sdn.num_modes)))
        bottom.set_ylim(-0.3, max(2, sdn.num_modes) - 0.7)
        bottom.set_ylabel("mode")
        bottom.set_xlabel("time (s)")
        bottom.legend(loc="center right", fontsize=8)
    _save(fig, path)


# ------------------------------------------------------------------------------ sweep
def sweep_kde_figure(path, groups: dict[str, list[dict]], kde_grid, log_kde):
    """The paper's Figure 3: density of log per-frame RMSE per setting, one panel per batch
    size (columns) and initialisation (rows)."""
    batches = sorted({results[0]["setting"]["batch_size"] for results in groups.values()})
    inits = list(dict.fromkeys(results[0]["setting"]["init"] for results in groups.values()))
    fig = Figure(figsize=(4 * len(batches), 3.2 * len(inits)), constrained_layout=True)
    axes = np.array(fig.subplots(len(inits), len(batches), sharex=True, sharey=True,
                                 squeeze=False))
    for row, init in enumerate(inits):
        for ax, batch in zip(axes[row], batches):
            for name, results in groups.items():
                setting = results[0]["setting"]
                if setting["batch_size"] != batch or setting["init"] != init:
                    continue
                values = np.log10(np.concatenate([r["rmse_deg_per_frame"] for r in results])
                                  + 1e-3)
                ax.plot(kde_grid, log_kde(values), label=name.split("_", 2)[2])
            ax.set_title(f"{init} start, batch size {batch}")
            ax.set_yscale("log")
            ax.set_ylim(1e-4, 10)
        axes[row, 0].set_ylabel("density (log scale)")
    for ax in axes[-1]:
        ax.set_xlabel("log10(per-frame RMSE in deg + 0.001)")
    axes[0, 0].legend(fontsize=7)
    _save(fig, path)


# ------------------------------------------------------------------------------ identify
def _mode_colours(num_modes: int) -> ListedColormap:
    """Distinct colours for modes 0..K-1 (tab10's, repeated beyond ten)."""
    return ListedColormap([colormaps["tab10"].colors[i % 10] for i in range(max(num_modes, 1))])


def mode_count_figure(path, curve: list[dict], chosen: int, criterion: str):
    """The K-selection curve: held-out and training NLL per sample (nats); beside it the
    closed-loop error on the held-out episodes (rad: each held-out set's best restart, pooled,
    with its standard error over the episodes, and every fit) where the search measured it,
    else BIC per sample."""
    fig = Figure(figsize=(10, 3.6), constrained_layout=True)
    axes = fig.subplots(1, 2)
    ks = [c["num_modes"] for c in curve]
    axes[0].plot(ks, [c["heldout_nll"] for c in curve], "o-", label="held-out episodes")
    axes[0].plot(ks, [c["train_nll"] for c in curve], "s--", label="training episodes")
    if all(c.get("closed_loop_error") is not None for c in curve):
        for c in curve:
            errors = c["restart_closed_loop_error"]
            axes[1].plot([c["num_modes"]] * len(errors), errors, ".", color="0.6",
                         label="every fit" if c is curve[0] else None)
        axes[1].errorbar(ks, [c["closed_loop_error"] for c in curve],
                         yerr=[c["closed_loop_standard_error"] for c in curve], fmt="o-",
                         color="k", capsize=3, label="best restart per held-out set ± s.e.")
        right = "closed-loop error on held-out episodes (rad)"
    else:
        axes[1].plot(ks, [c["bic_per_sample"] for c in curve], "o-", color="k")
        right = "BIC / N"
    for ax, title in zip(axes, ("NLL per sample (nats), best restart per held-out set", right)):
        ax.axvline(chosen, color="tab:red", lw=1, label=f"chosen K = {chosen} ({criterion})")
        ax.set_xlabel("number of modes K")
        ax.set_title(title)
        ax.set_xticks(ks)
        ax.legend(fontsize=8)
    _save(fig, path)


def phase_plane_modes_figure(path, policy, states, wrap: bool, resolution: int = 161):
    """One joint: the SDN's mode over the (q, v) plane (as the pendulum's Figure 1), with the
    demonstrations' states on top, and the law's action (family units). With ``wrap`` the
    angle is shown on [-pi, pi)."""
    if wrap:
        states = np.c_[wrap_angle(states[:, 0]), states[:, 1]]
        q_low, q_high = -math.pi, math.pi
    else:
        q_low, q_high = states[:, 0].min(), states[:, 0].max()
    v_low, v_high = states[:, 1].min(), states[:, 1].max()
    q, v = np.meshgrid(np.linspace(q_low, q_high, resolution),
                       np.linspace(v_low, v_high, resolution))
    grid = np.c_[q.ravel(), v.ravel()]
    k = policy.num_modes
    cmap = _mode_colours(k)
    fig = Figure(figsize=(11, 4), constrained_layout=True)
    axes = fig.subplots(1, 2)
    axes[0].pcolormesh(q, v, policy.mode(grid).reshape(q.shape), cmap=cmap, vmin=-0.5,
                       vmax=k - 0.5, shading="auto")
    axes[0].scatter(states[::7, 0], states[::7, 1], s=1, c="k", alpha=0.3)
    image = axes[1].pcolormesh(q, v, policy.action(grid)[:, 0].reshape(q.shape), cmap="coolwarm",
                               shading="auto")
    fig.colorbar(image, ax=axes[1], label="action")
    axes[0].set_title("identified mode (demonstrations as dots)")
    axes[1].set_title("identified controller's action")
    for ax in axes:
        ax.set_xlabel("q (rad)")
        ax.set_ylabel("v (rad/s)")
    handles = [Rectangle((0, 0), 1, 1, color=cmap(i)) for i in range(k)]
    axes[0].legend(handles, [f"mode {i}" for i in range(k)], fontsize=7, loc="upper right")
    _save(fig, path)


def mode_sequence_figure(path, modes, num_modes: int, demos, episodes: int = 4):
    """Several joints: the identified mode (``modes``, one per sample) over time in a few
    episodes (as the paper's Figure 5), with the demonstrator's modes below when known, and
    the joint positions."""
    chosen = np.unique(demos.episode)[:episodes]
    fig = Figure(figsize=(12, 2.2 * len(chosen)), constrained_layout=True)
    axes = np.atleast_1d(fig.subplots(len(chosen), 1, squeeze=False)[:, 0])
    k = num_modes
    cmap = _mode_colours(k)
    n = demos.num_joints
    for ax, e in zip(axes, chosen):
        rows = demos.episode == e
        t, x = demos.time[rows], demos.states[rows]
        for j in range(n):
            ax.plot(t, x[:, j], lw=1, label=f"q{j}")
        low, high = ax.get_ylim()
        ax.scatter(t, np.full(len(t), high), c=modes[rows], cmap=cmap, vmin=-0.5, vmax=k - 0.5,
                   marker="s", s=12)
        if demos.teacher_mode is not None:
            ranks = np.unique(demos.teacher_mode, return_inverse=True)[1]  # any integers
            ax.scatter(t, np.full(len(t), low), c=ranks[rows], cmap="Greys",
                       vmin=-1, vmax=int(ranks.max()) + 1, marker="s", s=12)
        ax.set_title(f"episode {e}: identified mode (top strip)"
                     + (", demonstrator's mode (bottom strip, grey)"
                        if demos.teacher_mode is not None else ""), fontsize=9)
        ax.set_ylabel("q (rad or m)")
    axes[0].legend(fontsize=7, ncol=n)
    axes[-1].set_xlabel("time in episode (s)")
    _save(fig, path)


def mode_projections_figure(path, policy, states):
    """Several joints: the demonstrations' states projected on pairs of coordinates
    (positions, and each joint's (q, v)), coloured by identified mode. A joint the family
    wraps is drawn on one turn about the family's reference (a linear family's reference
    state, else 0)."""
    n = states.shape[1] // 2
    modes = policy.mode(states)
    family = policy.family
    centre = np.asarray(getattr(family, "reference_state", np.zeros(2 * n)))[:n]
    wrap = np.asarray(family.wrap_mask, dtype=bool)
    states = np.array(states, dtype=float)
    states[:, :n] = np.where(wrap, centre + wrap_angle(states[:, :n] - centre),
                             states[:, :n])
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)][:3]
    pairs += [(j, n + j) for j in range(n)][:3]
    names = [f"q{j}" for j in range(n)] + [f"v{j}" for j in range(n)]
    k = policy.num_modes
    fig = Figure(figsize=(4 * len(pairs), 3.6), constrained_layout=True)
    axes = np.atleast_1d(fig.subplots(1, len(pairs), squeeze=False)[0])
    for ax, (a, b) in zip(axes, pairs):
        ax.scatter(states[:, a], states[:, b], c=modes, cmap=_mode_colours(k), vmin=-0.5,
                   vmax=k - 0.5, s=2)
        ax.set_xlabel(names[a])
        ax.set_ylabel(names[b])
    axes[0].set_title("states coloured by identified mode", fontsize=9)
    _save(fig, path)


def mode_usage_bar_figure(path, shares):
    """Share of the demonstrations assigned to each identified mode."""
    fig = Figure(figsize=(5, 3), constrained_layout=True)
    ax = fig.subplots()
    ax.bar(np.arange(len(shares)), shares, color=[_mode_colours(len(shares))(i)
                                                 for i in range(len(shares))])
    ax.set_xlabel("identified mode")
    ax.set_ylabel("share of demonstrations")
    _save(fig, path)


# ----------------------------------------------------------------------------- options
ROLE_NAMES = {"scheduler": "options scheduler", "raw": "raw-action learner"}
ROLE_COLOURS = {"scheduler": "#1b9e77", "raw": "#d95f02"}
FIXED_NAMES = {"zero_shot": "the checkpoint's own switch (zero-shot)",
               "planner": "planner (goal modes in the requested order)"}
FIXED_COLOURS = {"zero_shot": "#7570b3", "planner": "#444444"}


def option_names(policy) -> list[str]:
    """One name per mode: its learned law's parameters (gains, or the goal's first joints)."""
    names = []
    for k in range(policy.num_modes):
        p = policy.parameters(k)
        if "reference" in policy.family.learned and policy.num_joints > 2:
            names.append(f"mode {k}: goal [" + ", ".join(f"{x:.2f}" for x in p["reference"][:3])
                         + ", ...]")
        else:
            names.append(f"mode {k}: kp {p['kp'][0]:.2f}, kd {p['kd'][0]:.2f}")
    return names


def learning_curves_figure(path: Path, metrics: dict, target_fraction: float):
    """``path`` (learning_curves.png of ``sdn-drake options``, from its metrics.json): mean
    evaluation return against environment steps and against control periods, every seed
    thin, the seeds' mean thick; the fixed methods and the target level (``target_fraction``
    of the best return) as horizontal lines."""
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    comparison = metrics["comparison"]
    for ax, unit, label in zip(fig.subplots(1, 2), ("steps", "periods"),
                               ("environment steps (decisions)", "control periods (0.05 s)")):
        for role, results in metrics["learners"].items():
            colour = ROLE_COLOURS[role]
            for r in results:
                ax.plot([p[unit] for p in r["curve"]], [p["return"] for p in r["curve"]],
                        color=colour, alpha=0.35, lw=1)
            mean = comparison["mean_curves"][role]
            algorithm = results[0]["algorithm"].upper()
            ax.plot([p[unit] for p in mean], [p["return"] for p in mean], color=colour, lw=2.2,
                    label=f"{ROLE_NAMES[role]} ({algorithm}, {len(results)} seed"
                    + ("s)" if len(results) > 1 else ")"))
        for name, scores in metrics["fixed"].items():
            ax.axhline(scores["mean"], color=FIXED_COLOURS[name], ls="--", lw=1.2,
                       label=FIXED_NAMES[name])
        ax.axhline(comparison["level"], color="black", ls=":", lw=1,
                   label=f"target: {target_fraction:.0%} of the best "
                   f"({comparison['level']:.1f})")
        ax.set_xscale("log")
        ax.set_xlabel(label + " (log)")
        ax.set_ylabel("mean evaluation return")
        ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    fig.suptitle(f"{metrics['task']}: return on the {len(metrics['fixed']['zero_shot']['returns'])}"
                 " evaluation episodes while learning")
    _save(fig, path)
