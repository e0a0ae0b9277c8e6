"""Short GIF animations for reports: a pendulum swing-up beside its path on the mode map, and
camera frames with the identified goal and the active mode drawn over them.

Rendering uses matplotlib ``Figure`` objects on an Agg canvas (no ``pyplot``, no global backend
switch) and matplotlib's ``PillowWriter``: Pillow is already installed with matplotlib, so GIFs
need no extra dependency (imageio would be one more package, and ffmpeg a system binary, for
the same result). Long episodes are subsampled to at most ``max_frames`` frames, so a GIF takes
a few seconds to write and a few hundred KB.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.animation import PillowWriter
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.colors import ListedColormap, to_rgb
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from sdn_drake.laws import wrap_angle
from sdn_drake.pendulum import GYM_PENDULUM
from sdn_drake.viz._checks import check_mode_legend, check_modes, check_path, check_times


@dataclass(frozen=True)
class ModeMap:
    """A mode over the (θ from upright, θ̇) plane, drawn behind the pendulum's path.

    ``theta_up`` (M,) rad and ``theta_dot`` (N,) rad/s are increasing grid axes; ``modes``
    (N, M) int are the modes at ``(theta_dot[i], theta_up[j])`` (row = speed).
    """

    theta_up: np.ndarray
    theta_dot: np.ndarray
    modes: np.ndarray

    def __post_init__(self):
        theta_up = np.asarray(self.theta_up, dtype=float)
        theta_dot = np.asarray(self.theta_dot, dtype=float)
        modes = np.asarray(self.modes)
        if theta_up.ndim != 1 or theta_dot.ndim != 1 or len(theta_up) < 2 or len(theta_dot) < 2:
            raise ValueError(f"ModeMap axes must be 1-D with >= 2 points, got theta_up "
                             f"{theta_up.shape} and theta_dot {theta_dot.shape}")
        if np.any(np.diff(theta_up) <= 0) or np.any(np.diff(theta_dot) <= 0):
            raise ValueError("ModeMap axes must be strictly increasing")
        if modes.shape != (len(theta_dot), len(theta_up)):
            raise ValueError(f"ModeMap.modes must have shape (len(theta_dot), len(theta_up)) = "
                             f"({len(theta_dot)}, {len(theta_up)}), got {modes.shape}")


def _frame_indices(count: int, max_frames: int) -> np.ndarray:
    if max_frames < 2:
        raise ValueError(f"max_frames must be >= 2, got {max_frames}")
    return np.unique(np.linspace(0, count - 1, min(count, max_frames)).round().astype(int))


def _figure(width_in: float, height_in: float) -> Figure:
    fig = Figure(figsize=(width_in, height_in))
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: Path, frames, draw, fps: float, dpi: float):
    """Grabs ``draw(k)`` for every k in ``frames`` into a GIF, written atomically."""
    tmp = path.with_name(f".{path.stem}.partial.gif")
    writer = PillowWriter(fps=fps)
    with writer.saving(fig, str(tmp), dpi):
        for k in frames:
            draw(k)
            writer.grab_frame()
    tmp.replace(path)


def write_pendulum_gif(path, times, states, modes, actions, mode_names: Sequence[str],
                       mode_colours: Sequence, mode_map: ModeMap | None = None,
                       torque_limit: float = GYM_PENDULUM.torque_limit, title: str = "",
                       max_frames: int = 80, fps: float | None = None,
                       dpi: float = 80) -> Path:
    """Writes a GIF of one pendulum episode: the swinging rod (coloured by the active mode, a
    torque bar under it) beside its path over the (θ from upright, θ̇) plane.

    Args:
        path: the ``.gif`` to write (atomically; its folder is created).
        times: (T,) s, strictly increasing.
        states: (T, 2) Drake state [θ (rad, 0 = hanging down), θ̇ (rad/s)].
        modes: (T,) int in [0, len(mode_names)).
        actions: (T,) torque, N·m.
        mode_names, mode_colours: one name and one matplotlib colour per mode.
        mode_map: the mode regions drawn (faint) behind the path, e.g. the teacher's switch.
        torque_limit: N·m at full bar width.
        title: figure title; the time is appended.
        max_frames: the episode is subsampled evenly to at most this many frames.
        fps: frames per second; by default real time over the subsampled frames.
        dpi: pixels per inch of the 6.4 x 3.2 in figure (80: 512 x 256 px).

    Returns the path written.
    """
    path = check_path(path, ".gif", "animation")
    times = check_times(times)
    states = np.asarray(states, dtype=float)
    actions = np.asarray(actions, dtype=float)
    count = len(times)
    if states.shape != (count, 2):
        raise ValueError(f"states must have shape ({count}, 2) [theta, theta_dot], "
                         f"got {states.shape}")
    if actions.shape != (count,):
        raise ValueError(f"actions must have shape ({count},) N·m, got {actions.shape}")
    check_mode_legend(mode_names, mode_colours)
    modes = check_modes(modes, count, len(mode_names))
    frames = _frame_indices(count, max_frames)
    if fps is None:
        fps = (len(frames) - 1) / (times[frames[-1]] - times[frames[0]])
    colours = [to_rgb(c) for c in mode_colours]
    theta_up = wrap_angle(states[:, 0] - math.pi)

    fig = _figure(6.4, 3.2)
    ax_rod, ax_map = fig.add_axes((0.01, 0.04, 0.36, 0.8)), fig.add_axes((0.47, 0.16, 0.5, 0.7))
    heading = fig.text(0.5, 0.94, "", ha="center", va="center", fontsize=10)
    ax_rod.set_xlim(-1.25, 1.25)
    ax_rod.set_ylim(-1.6, 1.2)
    ax_rod.set_aspect("equal")
    ax_rod.axis("off")
    ax_rod.plot([-1, 1], [-1.4, -1.4], color="0.7", lw=3, solid_capstyle="butt")
    ax_rod.plot([0, 0], [-1.48, -1.32], color="0.2", lw=1)
    ax_rod.text(1.0, -1.55, f"±{torque_limit:g} N·m", ha="right", va="top", fontsize=7)
    rod, = ax_rod.plot([], [], lw=4, solid_capstyle="round")
    bob, = ax_rod.plot([], [], "o", ms=9)
    ax_rod.plot([0], [0], "o", color="0.2", ms=4)
    bar, = ax_rod.plot([], [], color="0.15", lw=6, solid_capstyle="butt")
    mode_text = ax_rod.text(0, 1.08, "", ha="center", fontsize=9)

    speed_max = max(8.0, math.ceil(float(np.max(np.abs(states[:, 1]))) * 1.05))
    if mode_map is not None:
        ax_map.imshow(np.asarray(mode_map.modes), origin="lower", aspect="auto", alpha=0.35,
                      extent=(mode_map.theta_up[0], mode_map.theta_up[-1],
                              mode_map.theta_dot[0], mode_map.theta_dot[-1]),
                      cmap=ListedColormap(colours), vmin=-0.5, vmax=len(colours) - 0.5,
                      interpolation="nearest")
        speed_max = max(speed_max, float(np.max(np.abs(mode_map.theta_dot))))
    ax_map.set_xlim(-math.pi, math.pi)
    ax_map.set_ylim(-speed_max, speed_max)
    ax_map.set_xticks([-3, -1.5, 0, 1.5, 3])       # few ticks: text is most of a frame's cost
    ax_map.yaxis.set_major_locator(MaxNLocator(5))
    ax_map.set_xlabel(r"$\theta$ from upright (rad)", fontsize=8)
    ax_map.set_ylabel(r"$\dot\theta$ (rad/s)", fontsize=8)
    ax_map.tick_params(labelsize=7)
    ax_map.legend(handles=[Patch(color=c, label=n) for n, c in zip(mode_names, colours)],
                  fontsize=7, loc="upper right", framealpha=0.8)
    # Path segments that cross the ±π seam are not drawn (they would span the whole plot).
    points = np.stack([theta_up, states[:, 1]], axis=1)
    segments = np.stack([points[:-1], points[1:]], axis=1)
    keep = np.abs(np.diff(theta_up)) < math.pi
    trail = LineCollection([], linewidths=1.5)
    ax_map.add_collection(trail)
    head, = ax_map.plot([], [], "o", ms=6, mec="k", mew=0.8)

    def draw(k: int):
        theta, mode = states[k, 0], modes[k]
        tip = (math.sin(theta), -math.cos(theta))
        rod.set_data([0, tip[0]], [0, tip[1]])
        rod.set_color(colours[mode])
        bob.set_data([tip[0]], [tip[1]])
        bob.set_color(colours[mode])
        bar.set_data([0, float(np.clip(actions[k] / torque_limit, -1, 1))], [-1.4, -1.4])
        mode_text.set_text(f"{mode_names[mode]}, u = {actions[k]:+.2f} N·m")
        mode_text.set_color(colours[mode])
        shown = np.nonzero(keep[:k])[0]
        trail.set_segments(segments[shown])
        trail.set_color([colours[m] for m in modes[shown]])
        head.set_data([theta_up[k]], [states[k, 1]])
        head.set_color(colours[mode])
        heading.set_text(f"{title}  t = {times[k]:.2f} s".strip())

    _save(fig, path, frames, draw, fps, dpi)
    return path


def write_camera_gif(path, frames, times, modes, mode_names: Sequence[str],
                     mode_colours: Sequence, goal_pixels=None, goal_label: str = "goal",
                     title: str = "", max_frames: int = 80, fps: float | None = None,
                     dpi: float = 64) -> Path:
    """Writes a GIF of camera frames with the active mode (named below the image, the image's
    frame in the mode's colour) and a goal marker (a ring in the mode's colour) over them.

    Args:
        path: the ``.gif`` to write (atomically; its folder is created).
        frames: (T, H, W, 3) uint8 RGB images.
        times: (T,) s, strictly increasing.
        modes: (T,) int in [0, len(mode_names)): the active mode in each frame.
        mode_names, mode_colours: one name and one matplotlib colour per mode.
        goal_pixels: optional (T, 2) pixel coordinates (u right, v down; NaN: none) of the
            active goal in each frame, e.g. the SDN's identified goal projected into the camera
            (:func:`sdn_drake.diagrams.inspection.project_to_image`); drawn as a ring.
        goal_label: the marker's name in the caption.
        title: figure title; the time is appended.
        max_frames: frames are subsampled evenly to at most this many.
        fps: frames per second; by default real time over the subsampled frames.
        dpi: pixels per inch of the 3.2 x 3.5 in figure (64: 205 x 224 px).

    Returns the path written.
    """
    path = check_path(path, ".gif", "animation")
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[3] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"frames must be (T, H, W, 3) uint8 RGB, got {frames.shape} "
                         f"{frames.dtype}")
    count, height, width = frames.shape[:3]
    times = check_times(times)
    if times.shape != (count,):
        raise ValueError(f"times must have shape ({count},) (one per frame), got {times.shape}")
    check_mode_legend(mode_names, mode_colours)
    modes = check_modes(modes, count, len(mode_names))
    if goal_pixels is not None:
        goal_pixels = np.asarray(goal_pixels, dtype=float)
        if goal_pixels.shape != (count, 2):
            raise ValueError(f"goal_pixels must have shape ({count}, 2) (u, v px), got "
                             f"{goal_pixels.shape}")
    shown = _frame_indices(count, max_frames)
    if fps is None:
        fps = (len(shown) - 1) / (times[shown[-1]] - times[shown[0]])
    colours = [to_rgb(c) for c in mode_colours]

    fig = _figure(3.2, 3.5)
    ax = fig.add_axes((0.07, 0.16, 0.86, 0.76))
    ax.set_xticks([])
    ax.set_yticks([])
    for spine in ax.spines.values():         # the image's frame takes the active mode's colour
        spine.set_linewidth(5)
    image = ax.imshow(frames[0], interpolation="nearest", extent=(-0.5, width - 0.5,
                                                                  height - 0.5, -0.5))
    # A ring in the mode's colour over a wider white one: visible on any background, and on
    # a component of the same colour.
    halo, = ax.plot([], [], "o", ms=13, mfc="none", mec="white", mew=4)
    ring, = ax.plot([], [], "o", ms=13, mfc="none", mew=2)
    heading = fig.text(0.5, 0.96, "", ha="center", va="center", fontsize=10)
    caption = fig.text(0.5, 0.075, "", ha="center", va="center", fontsize=10, linespacing=1.2)

    def draw(k: int):
        image.set_data(frames[k])
        colour = colours[modes[k]]
        if goal_pixels is not None and np.all(np.isfinite(goal_pixels[k])):
            xy = [goal_pixels[k, 0]], [goal_pixels[k, 1]]
        else:
            xy = [], []
        halo.set_data(*xy)
        ring.set_data(*xy)
        ring.set_color(colour)
        for spine in ax.spines.values():
            spine.set_edgecolor(colour)
        marker = f"\nring: {goal_label}" if goal_pixels is not None else ""
        caption.set_text(f"mode {modes[k]}: {mode_names[modes[k]]}{marker}")
        heading.set_text(f"{title}  t = {times[k]:.2f} s".strip())

    _save(fig, path, shown, draw, fps, dpi)
    return path
