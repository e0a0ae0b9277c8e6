"""Meshcat replays saved as standalone HTML files (the viewer inlined: no server, no network).

Each writer starts a Meshcat server on an ephemeral localhost port only while it records
(``Meshcat.StartRecording`` ... ``PublishRecording``), takes ``Meshcat.StaticHtml()`` and releases
the server before it returns, so nothing stays open and it works headless. The file opens in any
browser from the file system; the animation plays on load and loops (Meshcat's "Animations"
panel, top right, pauses and scrubs it).

- :func:`write_pendulum_replay`: several pendulum episodes side by side (teacher and SDN from the
  same start, say), the rod coloured by the active mode at each time, a torque bar under each
  pendulum, and live labels over the pendulums (name, mode, torque) that follow the clock.
- :func:`write_arm_replay`: the PR2-style inspection arm and its table replaying a joint
  trajectory with Drake's ``MeshcatVisualizer``, the active goal (the tool position of the active
  goal configuration) as a marker, and the head camera's viewing frustum.
- :func:`write_plant_replay`: episodes of any plant model (the acrobot, the cart-pole) side by
  side, drawn by ``MeshcatVisualizer``, with the active mode shown by a coloured sphere.
"""

from __future__ import annotations

import gc
import html
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.colors import to_hex, to_rgb
from pydrake.geometry import (Box, Cylinder, Meshcat, MeshcatParams, MeshcatVisualizer,
                              MeshcatVisualizerParams, Rgba, Role, Sphere)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder

from sdn_drake.diagrams.inspection import (DEFAULT_INSPECTION, JOINT_NAMES, InspectionSpec,
                                           ToolKinematics, add_arm_and_table, camera_pose)
from sdn_drake.diagrams.pendulum import Rollout
from sdn_drake.drake_log import drake_info_held_back
from sdn_drake.pendulum import GYM_PENDULUM
from sdn_drake.viz._checks import check_mode_legend, check_modes, check_path, check_times
from sdn_drake.viz.figures import option_names

PENDULUM_SPACING = 2.6      # m between neighbouring pendulums' pivots (rod 1 m: no overlap)
ROD_RADIUS = 0.035          # m
BOB_RADIUS = 0.09           # m
TORQUE_BAR_HALF_WIDTH = 1.0  # m of bar at the torque limit
TORQUE_BAR_HEIGHT = -1.45   # m, below the hanging bob


def record_static_html(draw, *args) -> str:
    """Runs ``draw(meshcat, *args)`` on a fresh Meshcat server and returns its ``StaticHtml()``.

    The server listens on an ephemeral localhost port only during the call and is released
    before this returns (even on error), so no port stays open; ``draw`` must not keep
    references to the Meshcat (or to a diagram holding it) after it returns.
    """
    params = MeshcatParams()
    params.host = "localhost"
    params.port = 0               # ephemeral: never collides with a user's Meshcat on 7000
    params.show_stats_plot = False
    with drake_info_held_back():      # "listening for connections": gone when this returns
        meshcat = Meshcat(params)
    try:
        draw(meshcat, *args)
        return meshcat.StaticHtml()
    finally:
        del meshcat
        gc.collect()              # pybind11 keep-alives can hold the last reference a while


def _rgba(colour, alpha: float = 1.0) -> Rgba:
    r, g, b = to_rgb(colour)
    return Rgba(r, g, b, alpha)


def _frame_rate(times_list) -> float:
    """Frames per second of the recording: the finest sampling among the episodes."""
    return float(1.0 / min(np.min(np.diff(t)) for t in times_list))


def _inject_overlay(page: str, overlay_html: str) -> str:
    """Adds ``overlay_html`` (a fixed-position panel and its script) before ``</body>``."""
    marker = page.rfind("</body>")
    if marker < 0:
        raise RuntimeError("Meshcat's StaticHtml has no </body>: cannot add the overlay")
    return page[:marker] + overlay_html + page[marker:]


def _write_html(path: Path, page: str) -> Path:
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(path)
    return path


_OVERLAY_STYLE = ("position:fixed;left:8px;top:8px;z-index:10;padding:6px 10px;"
                  "background:rgba(255,255,255,0.88);border-radius:4px;"
                  "font:13px/1.35 system-ui,sans-serif;color:#222;pointer-events:none")


def _pendulum_overlay(title: str, labels, legend, episodes, limit,
                      label_height: float) -> str:
    """The legend (``legend``: the modes' names and colours), the clock and one live label per
    pendulum (its name, mode and torque), as HTML + JS.

    The labels follow Meshcat's animation clock (``viewer.animator``), so they stay in step when
    the user pauses or scrubs, and are placed over each pivot by projecting the point
    (x_i, 0, ``label_height``) m with the viewer's camera, so they follow orbiting and zooming.
    """
    mode_names, colours = legend
    hexes = [to_hex(col) for col in colours]
    legend = " ".join(f'<span style="color:{h}">&#9632;</span> {html.escape(n)}'
                      for n, h in zip(mode_names, hexes))
    data = {"labels": [html.escape(x) for x in labels],
            "modeNames": [html.escape(x) for x in mode_names], "colours": hexes,
            "anchor": [[i * PENDULUM_SPACING, 0.0, label_height] for i in range(len(episodes))],
            "episodes": [{"t": np.round(e.times, 4).tolist(), "m": e.modes.astype(int).tolist(),
                          "u": np.round(e.actions, 3).tolist()} for e in episodes]}
    return f"""
<div id="sdn-overlay" style="{_OVERLAY_STYLE}">
<b>{html.escape(title)}</b> &mdash; <span id="sdn-clock">t = 0.00 s</span><br>
rod colour = active mode: {legend}<br>
bar under each pendulum = torque (half width = {limit:g} N&middot;m)</div>
<script>
(function () {{
  const data = {json.dumps(data)};
  const tags = data.labels.map(function (label) {{
    const tag = document.createElement("div");
    tag.className = "sdn-label";
    tag.style.cssText = "position:fixed;z-index:10;transform:translate(-50%,-100%);" +
      "text-align:center;white-space:nowrap;pointer-events:none;" +
      "font:14px/1.3 system-ui,sans-serif;color:#222";
    document.body.appendChild(tag);
    return tag;
  }});
  function index(times, t) {{
    let k = 0;
    while (k + 1 < times.length && times[k + 1] <= t + 1e-9) k++;
    return k;
  }}
  function apply(m, v, rows) {{   // rows of the column-major 4x4 m times [v, 1]
    return rows.map(r => m[r] * v[0] + m[4 + r] * v[1] + m[8 + r] * v[2] + m[12 + r]);
  }}
  function project(p) {{   // Drake world point (m) -> page pixels, through the viewer's camera
    const v = window.viewer, c = v.camera;
    const eye = apply(c.matrixWorldInverse.elements, apply(v.scene.matrixWorld.elements, p,
                                                            [0, 1, 2]), [0, 1, 2]);
    const x = apply(c.projectionMatrix.elements, eye, [0, 1, 3]);
    const rect = v.renderer.domElement.getBoundingClientRect();
    return [rect.left + (x[0] / x[2] + 1) / 2 * rect.width,
            rect.top + (1 - x[1] / x[2]) / 2 * rect.height];
  }}
  function update() {{
    const v = window.viewer, animator = v && v.animator;
    const t = animator && animator.actions.length ? animator.actions[0].time : 0;
    document.getElementById("sdn-clock").textContent = "t = " + t.toFixed(2) + " s";
    data.episodes.forEach(function (e, i) {{
      const k = index(e.t, t), m = e.m[k], xy = project(data.anchor[i]);
      tags[i].style.left = xy[0] + "px";
      tags[i].style.top = xy[1] + "px";
      tags[i].innerHTML = "<b>" + data.labels[i] + "</b><br><span style=\\"color:" +
        data.colours[m] + "\\">" + data.modeNames[m] + "</span>, u = " +
        (e.u[k] >= 0 ? "+" : "&minus;") + Math.abs(e.u[k]).toFixed(2) + " N&middot;m";
    }});
    requestAnimationFrame(update);
  }}
  requestAnimationFrame(update);
}})();
</script>
"""


def _draw_pendulums(meshcat: Meshcat, episodes: list[Rollout], colours: list[Rgba],
                    torque_limit: float, rod_length: float, fps: float):
    """Builds the pendulum scene in ``meshcat`` and records the episodes into its animation."""
    # Look along +y at the row from far enough that it fits a window of aspect >= 1.3 with
    # Meshcat's 75 degree vertical field of view; white background, no grid.
    half_width = PENDULUM_SPACING * (len(episodes) - 1) / 2 + TORQUE_BAR_HALF_WIDTH + 0.3
    bottom, top = TORQUE_BAR_HEIGHT - 0.3, rod_length + 0.9
    tan_half = math.tan(math.radians(75.0) / 2)
    distance = max(half_width / (1.3 * tan_half), (top - bottom) / 2 / tan_half)
    centre = np.array([PENDULUM_SPACING * (len(episodes) - 1) / 2, 0.0, (top + bottom) / 2])
    meshcat.SetCameraPose(centre - [0.0, distance, 0.0], centre)
    for path in ("/Grid", "/Axes", "/Background"):
        meshcat.SetProperty(path, "visible", False)
    for i, e in enumerate(episodes):
        root = f"/pendulums/{i}"
        meshcat.SetTransform(root, RigidTransform([i * PENDULUM_SPACING, 0.0, 0.0]))
        meshcat.SetObject(f"{root}/pivot", Sphere(0.05), Rgba(0.2, 0.2, 0.2, 1))
        for k, colour in enumerate(colours):
            meshcat.SetObject(f"{root}/arm/mode{k}/rod", Cylinder(ROD_RADIUS, rod_length),
                              colour)
            meshcat.SetTransform(f"{root}/arm/mode{k}/rod",
                                 RigidTransform([0.0, 0.0, -rod_length / 2]))
            meshcat.SetObject(f"{root}/arm/mode{k}/bob", Sphere(BOB_RADIUS), colour)
            meshcat.SetTransform(f"{root}/arm/mode{k}/bob",
                                 RigidTransform([0.0, 0.0, -rod_length]))
        bar = f"{root}/torque"
        meshcat.SetTransform(bar, RigidTransform([0.0, 0.0, TORQUE_BAR_HEIGHT]))
        meshcat.SetObject(f"{bar}/track", Box(2 * TORQUE_BAR_HALF_WIDTH, 0.02, 0.03),
                          Rgba(0.6, 0.6, 0.6, 1))
        meshcat.SetObject(f"{bar}/zero", Box(0.015, 0.02, 0.16), Rgba(0.2, 0.2, 0.2, 1))
        # A unit-long box whose left end is at the bar node: scaling the node along x by
        # u / limit (negative to the left) draws the torque.
        meshcat.SetObject(f"{bar}/value/box", Box(1.0, 0.03, 0.1), Rgba(0.15, 0.15, 0.15, 1))
        meshcat.SetTransform(f"{bar}/value/box", RigidTransform([0.5, 0.0, 0.0]))

    meshcat.StartRecording(fps, False)
    for i, e in enumerate(episodes):
        root = f"/pendulums/{i}"
        for t, (theta, _), mode, u in zip(e.times, e.states, e.modes, e.actions):
            meshcat.SetTransform(f"{root}/arm",
                                 RigidTransform(RotationMatrix.MakeYRotation(theta)), t)
            for k in range(len(colours)):
                meshcat.SetProperty(f"{root}/arm/mode{k}", "visible", bool(k == mode), t)
            fraction = float(np.clip(u / torque_limit, -1.0, 1.0)) * TORQUE_BAR_HALF_WIDTH
            scale = math.copysign(max(abs(fraction), 1e-3), fraction)
            meshcat.SetProperty(f"{root}/torque/value", "scale", [scale, 1.0, 1.0], t)
    meshcat.StopRecording()
    meshcat.PublishRecording()


def _episodes_and_labels(episodes, labels, mode_names, mode_colours):
    """(episodes, labels) as lists, checked: at least one episode, one label each, and a mode
    legend of one name and one colour per mode."""
    episodes, labels = list(episodes), [str(label) for label in labels]
    if not episodes:
        raise ValueError("episodes is empty: nothing to replay")
    if len(labels) != len(episodes):
        raise ValueError(f"need one label per episode: {len(labels)} labels, "
                         f"{len(episodes)} episodes")
    check_mode_legend(mode_names, mode_colours)
    return episodes, labels


def write_pendulum_replay(path, episodes: Sequence[Rollout], labels: Sequence[str],
                          mode_names: Sequence[str], mode_colours: Sequence,
                          torque_limit: float = GYM_PENDULUM.torque_limit,
                          rod_length: float = GYM_PENDULUM.rod_length,
                          title: str = "pendulum replay") -> Path:
    """Writes a standalone HTML Meshcat replay of pendulum episodes side by side.

    Each pendulum's rod and bob take the active mode's colour; a bar under it shows the torque
    (to the right for u > 0); a label over it, kept in step with the animation clock, gives its
    name, mode and torque; the panel top left gives the title, the time and the mode legend.

    Args:
        path: the ``.html`` file to write (its folder is created; written atomically).
        episodes: one :class:`~sdn_drake.diagrams.Rollout` per pendulum: ``times`` (T,) s,
            strictly increasing; ``states`` (T, 2) Drake state [θ (rad, 0 = hanging down),
            θ̇ (rad/s)]; ``modes`` (T,) int in [0, len(mode_names)); ``actions`` (T,) N·m.
            Episode i is drawn with its pivot at x = i * 2.6 m; episodes may differ in length.
        labels: one name per episode (legend and readout).
        mode_names, mode_colours: one name and one matplotlib colour (``"#d95f02"``,
            ``(r, g, b)`` in [0, 1]) per mode.
        torque_limit: N·m at which the torque bar reaches its full half-width (1 m).
        rod_length: m, pivot to bob (drawn size only).
        title: shown in the overlay's first line.

    Returns the path written. The replay's clock is the episodes' time (s), recorded at the
    finest sampling rate among them.
    """
    path = check_path(path, ".html", "replay")
    episodes, labels = _episodes_and_labels(episodes, labels, mode_names, mode_colours)
    if not torque_limit > 0 or not rod_length > 0:
        raise ValueError(f"torque_limit (N·m) and rod_length (m) must be > 0, got "
                         f"{torque_limit}, {rod_length}")
    checked = []
    for i, e in enumerate(episodes):
        times = check_times(e.times, f"episodes[{i}].times")
        states = np.asarray(e.states, dtype=float)
        actions = np.asarray(e.actions, dtype=float)
        if states.shape != (len(times), 2):
            raise ValueError(f"episodes[{i}].states must have shape ({len(times)}, 2) "
                             f"[theta, theta_dot], got {states.shape}")
        if actions.shape != (len(times),):
            raise ValueError(f"episodes[{i}].actions must have shape ({len(times)},) N·m, "
                             f"got {actions.shape}")
        if not (np.all(np.isfinite(states)) and np.all(np.isfinite(actions))):
            raise ValueError(f"episodes[{i}] has non-finite states or actions")
        modes = check_modes(e.modes, len(times), len(mode_names), f"episodes[{i}].modes")
        checked.append(Rollout(times, states, actions, modes))
    colours = [_rgba(c) for c in mode_colours]
    fps = _frame_rate([e.times for e in checked])

    page = record_static_html(_draw_pendulums, checked, colours, torque_limit, rod_length, fps)
    page = _inject_overlay(page, _pendulum_overlay(title, labels, (mode_names, mode_colours),
                                                   checked, torque_limit, rod_length + 0.35))
    return _write_html(path, page)


def _frustum_segments(spec: InspectionSpec, depth: float = 1.2):
    """(3, 8) start and end points of the head camera's frustum edges, ``depth`` m deep."""
    X_WC = camera_pose(spec)
    half = math.tan(spec.camera_fov_y / 2) * depth     # square image: same half-angle in x
    corners_c = np.array([[sx * half, sy * half, depth] for sx, sy in
                          ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    corners = np.array([X_WC.multiply(c) for c in corners_c])
    apex = X_WC.translation()
    start = np.vstack([np.tile(apex, (4, 1)), corners]).T
    end = np.vstack([corners, np.roll(corners, -1, axis=0)]).T
    return start, end


def _draw_arm(meshcat: Meshcat, track, goal_points, spec: InspectionSpec, goal_colour,
              show_camera: bool):
    """Builds the arm scene in ``meshcat`` and records ``track`` (times, joint positions and
    active goal per time) into its animation."""
    times, q, modes = track
    builder = DiagramBuilder()
    plant, scene_graph = add_arm_and_table(builder, spec)
    vis_params = MeshcatVisualizerParams()
    vis_params.role = Role.kIllustration
    vis_params.publish_period = float(np.min(np.diff(times)))
    visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, vis_params)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    vis_context = visualizer.GetMyContextFromRoot(context)
    meshcat.SetObject("/goal", Sphere(0.04), _rgba(goal_colour, 0.9))
    if show_camera:
        start, end = _frustum_segments(spec)
        meshcat.SetLineSegments("/camera_frustum", start, end, 2.0, Rgba(0.1, 0.1, 0.1, 1))
    table = np.array([*spec.table_centre, spec.table_height])
    meshcat.SetCameraPose(table + np.array([0.5, -1.25, 0.65]), table + [-0.2, 0.0, 0.1])
    visualizer.StartRecording(False)
    for t, qt, mode in zip(times, q, modes):
        context.SetTime(t)
        plant.SetPositions(plant_context, qt)
        visualizer.ForcedPublish(vis_context)
        meshcat.SetTransform("/goal", RigidTransform(goal_points[mode]), t)
    visualizer.StopRecording()
    visualizer.PublishRecording()


def write_arm_replay(path, times, q, goals, modes, spec: InspectionSpec = DEFAULT_INSPECTION,
                     title: str = "inspection arm replay",
                     goal_colour="#ff7f00", show_camera: bool = True) -> Path:
    """Writes a standalone HTML Meshcat replay of the inspection arm following ``q``.

    Args:
        path: the ``.html`` file to write (its folder is created; written atomically).
        times: (T,) s, strictly increasing.
        q: (T, 8) joint positions in ``JOINT_NAMES`` order (torso lift in m, the rest in rad).
        goals: (K, 8) goal configurations (the teacher's, or the SDN's learned references).
        modes: (T,) int in [0, K): the active goal at each time; the marker sits at the tool
            position of ``goals[modes[t]]`` (forward kinematics of the arm model).
        spec: the scene (table, components, head camera).
        title: shown in the overlay.
        goal_colour: matplotlib colour of the goal marker.
        show_camera: draws the head camera's viewing frustum (1.2 m deep) as lines.

    Returns the path written. The arm, table and components are drawn by Drake's
    ``MeshcatVisualizer`` from a ``MultibodyPlant`` + ``SceneGraph`` (illustration geometry).
    """
    path = check_path(path, ".html", "replay")
    times = check_times(times, "times")
    q = np.asarray(q, dtype=float)
    n = len(JOINT_NAMES)
    if q.shape != (len(times), n):
        raise ValueError(f"q must have shape ({len(times)}, {n}) (joints {', '.join(JOINT_NAMES)})"
                         f", got {q.shape}")
    goals = np.asarray(goals, dtype=float)
    if goals.ndim != 2 or goals.shape[1] != n or len(goals) < 1:
        raise ValueError(f"goals must have shape (K, {n}), got {goals.shape}")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(goals))):
        raise ValueError("q and goals must be finite")
    modes = check_modes(modes, len(times), len(goals), "modes")
    goal_points = ToolKinematics()(goals)               # (K, 3) m, world frame

    page = record_static_html(_draw_arm, (times, q, modes), goal_points, spec, goal_colour,
                              show_camera)
    overlay = (f'<div id="sdn-overlay" style="{_OVERLAY_STYLE}"><b>{html.escape(title)}</b> '
               f'&mdash; {len(times)} frames, {times[-1] - times[0]:.1f} s; '
               f'<span style="color:{to_hex(goal_colour)}">&#9679;</span> active goal '
               f'({len(goals)} goals)' + ("; lines: head camera's view" if show_camera else "")
               + "</div>\n")
    return _write_html(path, _inject_overlay(page, overlay))


def _draw_plants(meshcat: Meshcat, model, episodes, spacing, colours, fps: float):
    """One copy of the plant ``model`` per episode, drawn by Drake's ``MeshcatVisualizer``
    under ``/drake/episode<i>`` (offset ``i * spacing`` m), with a sphere above each that takes
    the active mode's colour; the episodes recorded into the animation."""
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from sdn_drake.model_files import add_model
    builder = DiagramBuilder()
    plants, visualizers = [], []
    for i in range(len(episodes)):
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        plant.set_name(f"plant{i}")
        scene_graph.set_name(f"scene_graph{i}")
        add_model(plant, model)
        plant.Finalize()
        params = MeshcatVisualizerParams()
        params.role = Role.kIllustration
        params.prefix = f"episode{i}"
        params.publish_period = 1.0 / fps
        visualizers.append(MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat,
                                                          params))
        plants.append(plant)
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    # Look along +y at the row from far enough that a reach of PLANT_REACH m around every
    # copy fits a window of aspect >= 1.3 (Meshcat's 75 degree vertical field of view).
    row = np.asarray(spacing, dtype=float) * (len(episodes) - 1)
    tan_half = math.tan(math.radians(75.0) / 2)
    half_width = abs(row[0]) / 2 + PLANT_REACH
    half_height = abs(row[2]) / 2 + PLANT_REACH + 0.5
    distance = max(half_width / (1.3 * tan_half), half_height / tan_half) + abs(row[1]) / 2
    centre = row / 2 + [0.0, 0.0, 0.25]
    meshcat.SetCameraPose(centre - [0.0, distance, 0.0], centre)
    for path in ("/Grid", "/Axes", "/Background"):
        meshcat.SetProperty(path, "visible", False)
    for i in range(len(episodes)):
        offset = RigidTransform(np.asarray(spacing, dtype=float) * i)
        meshcat.SetTransform(f"/drake/episode{i}", offset)
        for k, colour in enumerate(colours):
            meshcat.SetObject(f"/modes/{i}/mode{k}", Sphere(0.12), colour)
        meshcat.SetTransform(f"/modes/{i}", RigidTransform(
            np.asarray(spacing, dtype=float) * i + [0.0, 0.0, MODE_MARKER_HEIGHT]))
    meshcat.StartRecording(fps, False)
    for i, (e, plant, visualizer) in enumerate(zip(episodes, plants, visualizers)):
        plant_context = plant.GetMyMutableContextFromRoot(context)
        vis_context = visualizer.GetMyContextFromRoot(context)
        n = plant.num_positions()
        for t, x, mode in zip(e.times, e.states, e.modes):
            context.SetTime(t)
            plant.SetPositions(plant_context, x[:n])
            visualizer.ForcedPublish(vis_context)
            for k in range(len(colours)):
                meshcat.SetProperty(f"/modes/{i}/mode{k}", "visible", bool(k == mode), t)
    meshcat.StopRecording()
    meshcat.PublishRecording()


MODE_MARKER_HEIGHT = 3.4    # m above each plant's origin: the active mode's sphere
PLANT_REACH = 3.2           # m around each copy's origin that the camera keeps in view


def write_plant_replay(path, model, episodes: Sequence[Rollout], labels: Sequence[str],
                       mode_names: Sequence[str], mode_colours: Sequence,
                       spacing=(7.0, 0.0, 0.0), title: str = "replay") -> Path:
    """Writes a standalone HTML Meshcat replay of episodes of any plant model side by side
    (the learned controller beside the demonstrator from the same start, say).

    Args:
        path: the ``.html`` file to write (its folder is created; written atomically).
        model: the plant's model file or ``package://`` URL (Drake's ``Acrobot.urdf``, say),
            drawn from its illustration geometry by Drake's ``MeshcatVisualizer``.
        episodes: one :class:`~sdn_drake.diagrams.Rollout` per copy: ``times`` (T,) s,
            strictly increasing; ``states`` (T, 2n) [q, v] in the model's units (only q is
            drawn); ``modes`` (T,) int in [0, len(mode_names)); ``actions`` are not drawn.
        labels: one name per episode (listed left to right in the overlay).
        mode_names, mode_colours: one name and one matplotlib colour per mode; a sphere
            3.4 m above each copy takes the active mode's colour.
        spacing: (3,) m between neighbouring copies, seen from -y (the acrobot and the
            cart-pole move in the x-z plane): 7 m along x clears the acrobot's 3 m reach;
            give the cart-pole, whose cart slides along x, a spacing along z.
        title: shown in the overlay's first line.

    Returns the path written.
    """
    path = check_path(path, ".html", "replay")
    episodes, labels = _episodes_and_labels(episodes, labels, mode_names, mode_colours)
    spacing = np.asarray(spacing, dtype=float)
    if spacing.shape != (3,) or not np.all(np.isfinite(spacing)):
        raise ValueError(f"spacing must be 3 finite numbers (m), got {spacing.tolist()}")
    checked = []
    for i, e in enumerate(episodes):
        times = check_times(e.times, f"episodes[{i}].times")
        states = np.asarray(e.states, dtype=float)
        if states.ndim != 2 or len(states) != len(times) or not np.all(np.isfinite(states)):
            raise ValueError(f"episodes[{i}].states must be finite, one row per time "
                             f"({len(times)}), got shape {states.shape}")
        modes = check_modes(e.modes, len(times), len(mode_names), f"episodes[{i}].modes")
        checked.append(Rollout(times, states, np.zeros(len(times)), modes))
    fps = _frame_rate([e.times for e in checked])
    page = record_static_html(_draw_plants, model, checked, spacing,
                              [_rgba(c) for c in mode_colours], fps)
    legend = " ".join(f'<span style="color:{to_hex(c)}">&#9679;</span> {html.escape(n)}'
                      for n, c in zip(mode_names, mode_colours))
    order = ", ".join(html.escape(label) for label in labels)
    overlay = (f'<div id="sdn-overlay" style="{_OVERLAY_STYLE}"><b>{html.escape(title)}</b> '
               f'&mdash; {order} (in that order, {np.linalg.norm(spacing):g} m apart); '
               f'sphere = active mode: {legend}</div>\n')
    return _write_html(path, _inject_overlay(page, overlay))


def write_options_replay(path, policy, task, episode: dict):
    """``path`` (replay.html of ``sdn-drake options``): the learned scheduler's recorded
    evaluation episode, the active option shown (the pendulum's rod coloured by it; the arm's
    marker at its goal)."""
    options = episode["options"]
    title = f"options scheduler, one evaluation episode (return {episode['return']:.1f})"
    if task.name == "pendulum":
        colours = [colormaps["tab10"](k)[:3] for k in range(policy.num_modes)]
        rollout = Rollout(episode["times"], episode["states"], episode["actuation"][:, 0],
                          options)
        write_pendulum_replay(path, [rollout], ["options scheduler"], option_names(policy),
                              colours, torque_limit=task.torque_limit, title=title)
    else:
        goals = np.array([policy.parameters(k)["reference"] for k in range(policy.num_modes)])
        write_arm_replay(path, episode["times"], episode["states"][:, :8], goals, options,
                         title=title + "; marker: the active option's goal")
