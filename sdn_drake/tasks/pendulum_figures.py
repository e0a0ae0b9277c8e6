"""Figures of the pendulum pipeline (matplotlib, headless)."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

from sdn_drake.systems.teacher import MODE_NAMES  # noqa: E402

MODE_COLOURS = ListedColormap(["#d95f02", "#7570b3", "#1b9e77"])   # pump, spin, balance


def state_grid(resolution: int = 201, max_speed: float = 8.0):
    """(theta_up axis, theta_dot axis, Drake states (R*R, 2)) covering the plane."""
    theta_up = np.linspace(-math.pi, math.pi, resolution)
    theta_dot = np.linspace(-max_speed, max_speed, resolution)
    tu, td = np.meshgrid(theta_up, theta_dot)
    states = np.stack([tu.ravel() + math.pi, td.ravel()], axis=1)
    return theta_up, theta_dot, states


def _panel(ax, theta_up, theta_dot, values, title, cmap, vmin, vmax):
    image = ax.pcolormesh(theta_up, theta_dot, values.reshape(len(theta_dot), len(theta_up)),
                          cmap=cmap, vmin=vmin, vmax=vmax, shading="auto")
    ax.set_title(title)
    ax.set_xlabel(r"$\theta$ from upright (rad)")
    return image


def controller_response_figure(path, theta_up, theta_dot, teacher_torque, teacher_modes,
                               sdn_torque, sdn_modes_as_teacher, torque_limit):
    """The paper's Figure 1: (a) teacher torque, (b) mode regions teacher | SDN, (c) SDN torque.

    ``sdn_modes_as_teacher`` are the SDN's modes mapped to the teacher's indices by the best
    matching, so that colours correspond.
    """
    fig, axes = plt.subplots(1, 4, figsize=(17, 4), constrained_layout=True)
    im = _panel(axes[0], theta_up, theta_dot, teacher_torque, "(a) teacher torque (N·m)",
                "coolwarm", -torque_limit, torque_limit)
    _panel(axes[1], theta_up, theta_dot, teacher_modes, "(b) teacher modes", MODE_COLOURS,
           -0.5, 2.5)
    _panel(axes[2], theta_up, theta_dot, sdn_modes_as_teacher, "(b) SDN modes (matched)",
           MODE_COLOURS, -0.5, 2.5)
    _panel(axes[3], theta_up, theta_dot, sdn_torque, "(c) SDN torque (N·m)", "coolwarm",
           -torque_limit, torque_limit)
    axes[0].set_ylabel(r"$\dot\theta$ (rad/s)")
    fig.colorbar(im, ax=[axes[0], axes[3]], shrink=0.8)
    handles = [plt.Rectangle((0, 0), 1, 1, color=MODE_COLOURS(i)) for i in range(3)]
    axes[2].legend(handles, MODE_NAMES, loc="upper right", fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def training_curves_figure(path, histories: dict[int, dict], chosen_seed: int):
    """NLL, regulariser and temperature per epoch; the chosen seed bold, the others faint."""
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.6), constrained_layout=True)
    for seed, h in histories.items():
        style = dict(lw=2.0, color="k", label=f"seed {seed} (chosen)") if seed == chosen_seed \
            else dict(lw=0.8, alpha=0.5)
        axes[0].plot(h["nll"], **style)
        axes[1].plot(h["regulariser"], **style)
    axes[2].plot(histories[chosen_seed]["temperature"], color="k")
    axes[0].set_title("training NLL per sample (nats)")
    axes[1].set_title("batch cross-entropy regulariser (nats)")
    axes[2].set_title("Gumbel-softmax temperature")
    axes[0].legend(fontsize=8)
    for ax in axes:
        ax.set_xlabel("epoch")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def mode_usage_figure(path, mode_usage, mode_labels, colour_index):
    """Fraction of demonstration states assigned (argmax) to each learned mode, per epoch;
    ``colour_index[k]`` is the teacher mode matched to learned mode k (colours as Figure 1)."""
    usage = np.asarray(mode_usage)
    fig, ax = plt.subplots(figsize=(6, 3.6), constrained_layout=True)
    ax.stackplot(np.arange(len(usage)), usage.T, labels=mode_labels,
                 colors=[MODE_COLOURS(c % 3) for c in colour_index], alpha=0.85)
    ax.set_xlabel("epoch")
    ax.set_ylabel("fraction of demonstration states")
    ax.set_ylim(0, 1)
    ax.set_title("mode usage per epoch (chosen SDN)")
    ax.legend(loc="upper right", fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)
