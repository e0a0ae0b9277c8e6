"""The viz layer: Meshcat replays, GIFs and the HTML report (fast; the browser test opens them)."""

import base64
import logging
import math
import os
import re
import struct
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from sdn_drake.diagrams import PendulumClosedLoop, Rollout, inspection_goals
from sdn_drake.diagrams.inspection import DEFAULT_INSPECTION, ToolKinematics
from sdn_drake.systems import MODE_NAMES, PendulumEnergyTeacher, teacher_mode
from sdn_drake.viz import (ModeMap, write_arm_replay, write_camera_gif, write_html_report,
                           write_pendulum_gif, write_pendulum_replay)

COLOURS = ("#d95f02", "#7570b3", "#1b9e77")


@pytest.fixture(scope="module")
def episodes():
    loop = PendulumClosedLoop(PendulumEnergyTeacher())
    return [loop.rollout([0.05, 0.0], 60), loop.rollout([math.pi - 0.3, 0.0], 60)]


def listening_ports() -> set[int]:
    """TCP ports this process listens on (Linux /proc)."""
    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            link = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in inodes:       # 0A: LISTEN
                ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


def animation_tracks(page: str) -> str:
    """Meshcat's embedded base64 msgpack commands, decoded (track names, float64 values)."""
    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)', page)
    return " ".join(base64.b64decode(b).decode("latin-1") for b in blobs)


def test_pendulum_replay_is_standalone_and_releases_meshcat(tmp_path, episodes, caplog):
    before = listening_ports()
    with caplog.at_level(logging.INFO, logger="drake"):
        path = write_pendulum_replay(tmp_path / "replay.html", episodes, ["teacher", "upright"],
                                     MODE_NAMES, COLOURS, title="two starts")
        # The server that is gone when the page is written does not say where it listens.
        assert not [r for r in caplog.records if "listening" in r.getMessage()]
        assert logging.getLogger("drake").level == logging.INFO     # restored
    assert listening_ports() == before          # the Meshcat server is gone
    page = path.read_text()
    assert 1e6 < len(page) < 5e6                # the viewer is inlined (about 2.2 MB)
    assert not re.search(r'<script[^>]+src=["\']?https?:', page)   # nothing fetched
    assert "two starts" in page and '"labels": ["teacher", "upright"]' in page
    tracks = animation_tracks(page)
    # One rod per mode toggled visible, the torque bar scaled, the arm rotated.
    for name in (".visible", ".scale", ".quaternion", "/pendulums/1/arm/mode2"):
        assert name in tracks, name
    assert not list(tmp_path.glob(".*partial"))


def test_pendulum_replay_rejects_bad_input(tmp_path, episodes):
    e = episodes[0]
    bad_states = Rollout(e.times, e.states[:, :1], e.actions, e.modes)
    with pytest.raises(ValueError, match=r"episodes\[0\].states must have shape \(60, 2\)"):
        write_pendulum_replay(tmp_path / "r.html", [bad_states], ["a"], MODE_NAMES, COLOURS)
    bad_modes = Rollout(e.times, e.states, e.actions, e.modes + 3)
    with pytest.raises(ValueError, match=r"modes must be integers in \[0, 3\)"):
        write_pendulum_replay(tmp_path / "r.html", [bad_modes], ["a"], MODE_NAMES, COLOURS)
    with pytest.raises(ValueError, match="one label per episode"):
        write_pendulum_replay(tmp_path / "r.html", episodes, ["a"], MODE_NAMES, COLOURS)
    with pytest.raises(ValueError, match="one colour per mode name"):
        write_pendulum_replay(tmp_path / "r.html", episodes, ["a", "b"], MODE_NAMES, COLOURS[:2])
    with pytest.raises(ValueError, match=r"\.html"):
        write_pendulum_replay(tmp_path / "r.htm", episodes, ["a", "b"], MODE_NAMES, COLOURS)
    assert not list(tmp_path.iterdir())


def test_arm_replay_marks_the_active_goal(tmp_path):
    goals = inspection_goals(DEFAULT_INSPECTION)
    times = np.arange(12) * 0.05
    q = np.linspace(goals[-1], goals[0], 12)
    modes = np.array([0] * 6 + [1] * 6)
    before = listening_ports()
    path = write_arm_replay(tmp_path / "arm.html", times, q, goals, modes, title="short tour")
    assert listening_ports() == before
    page = path.read_text()
    tracks = animation_tracks(page)
    assert "short tour" in page and "camera_frustum" in tracks
    assert "/goal" in tracks and "r_forearm" in tracks.lower()      # marker and arm links
    # The marker's recorded positions are goals 0 and 1's tool points (msgpack float64s).
    tool = ToolKinematics()(goals)
    assert np.linalg.norm(tool[0] - [0.72, 0.05, 0.74]) < 0.01      # above the red box
    for k in range(len(goals)):
        recorded = all(b"\xcb" + struct.pack(">d", x) in tracks.encode("latin-1")
                       for x in tool[k])
        assert recorded == (k in (0, 1)), k
    with pytest.raises(ValueError, match=r"q must have shape \(12, 8\)"):
        write_arm_replay(tmp_path / "bad.html", times, q[:, :7], goals, modes)
    with pytest.raises(ValueError, match=r"modes must be integers in \[0, 5\)"):
        write_arm_replay(tmp_path / "bad.html", times, q, goals, modes + 5)
    with pytest.raises(ValueError, match="strictly increasing"):
        write_arm_replay(tmp_path / "bad.html", times[::-1], q, goals, modes)


def gif_frames(path) -> list[np.ndarray]:
    image = Image.open(path)
    frames = []
    for k in range(image.n_frames):
        image.seek(k)
        frames.append(np.asarray(image.convert("RGB")))
    return frames


def test_pendulum_gif(tmp_path, episodes):
    e = episodes[0]
    theta_up = np.linspace(-math.pi, math.pi, 41)
    theta_dot = np.linspace(-8, 8, 31)
    tu, td = np.meshgrid(theta_up, theta_dot)
    mode_map = ModeMap(theta_up, theta_dot, teacher_mode(np.stack([tu + math.pi, td], -1)))
    path = write_pendulum_gif(tmp_path / "p.gif", e.times, e.states, e.modes, e.actions,
                              MODE_NAMES, COLOURS, mode_map, title="teacher", max_frames=12)
    frames = gif_frames(path)
    assert len(frames) == 12 and frames[0].shape == (256, 512, 3)
    assert path.stat().st_size < 300_000
    assert np.mean(np.any(frames[0] != frames[-1], axis=2)) > 0.002   # it moves
    assert Image.open(path).info["duration"] == pytest.approx(
        1000 * (e.times[-1] - e.times[0]) / 11, abs=10)                # real time, ms
    with pytest.raises(ValueError, match=r"states must have shape \(60, 2\)"):
        write_pendulum_gif(tmp_path / "x.gif", e.times, e.states[:-1], e.modes, e.actions,
                           MODE_NAMES, COLOURS)
    with pytest.raises(ValueError, match=r"ModeMap.modes must have shape"):
        ModeMap(theta_up, theta_dot, np.zeros((41, 31)))
    with pytest.raises(ValueError, match=r"\.gif"):
        write_pendulum_gif(tmp_path / "x.png", e.times, e.states, e.modes, e.actions,
                           MODE_NAMES, COLOURS)


def test_camera_gif_draws_the_goal_in_the_mode_colour(tmp_path):
    frames = np.full((10, 32, 32, 3), 128, np.uint8)
    frames[:, :, :16] = 40                               # something in the picture
    times = np.arange(10) * 0.05
    modes = np.array([0] * 5 + [1] * 5)
    goal = np.tile([[8.0, 8.0]], (10, 1))
    goal[5:] = [24.0, 24.0]
    path = write_camera_gif(tmp_path / "c.gif", frames, times, modes, ["red", "blue"],
                            ["#ff0000", "#0000ff"], goal, "identified goal", max_frames=10)
    shown = gif_frames(path)
    assert len(shown) == 10

    def colour_fraction(image, rgb):
        return np.mean(np.all(np.abs(image.astype(int) - rgb) < 60, axis=2))
    assert colour_fraction(shown[0], (255, 0, 0)) > 0.01 > colour_fraction(shown[0], (0, 0, 255))
    assert colour_fraction(shown[-1], (0, 0, 255)) > 0.01 > colour_fraction(shown[-1],
                                                                            (255, 0, 0))
    with pytest.raises(ValueError, match=r"frames must be \(T, H, W, 3\) uint8"):
        write_camera_gif(tmp_path / "x.gif", frames.astype(float), times, modes, ["a", "b"],
                         ["r", "b"])
    with pytest.raises(ValueError, match=r"goal_pixels must have shape \(10, 2\)"):
        write_camera_gif(tmp_path / "x.gif", frames, times, modes, ["a", "b"], ["r", "b"],
                         goal[:, :1])


def test_html_report(tmp_path):
    (tmp_path / "figs").mkdir()
    Image.new("RGB", (20, 10), "red").save(tmp_path / "figs" / "a plot.png")
    Image.new("RGB", (20, 10), "blue").save(tmp_path / "anim.gif")
    (tmp_path / "replay.html").write_text("<html></html>")
    (tmp_path / "report.md").write_text(
        "# Run 7\n\nSome *text*.\n\n| a | b |\n|---|---|\n| 1 | 2 |\n\n![inline](anim.gif)\n"
        "![elsewhere](https://example.org/x.png)\n")
    path = write_html_report(tmp_path, figures=[("figs/a plot.png", "a <plot>")],
                             animations=[("anim.gif", "it moves")],
                             replays=[("replay.html", "the replay")])
    page = path.read_text()
    assert path == tmp_path / "report.html"
    assert "<title>Run 7</title>" in page and "<em>text</em>" in page
    assert re.search(r"<table>.*<td>1</td>\s*<td>2</td>", page, re.S)
    png = base64.b64encode((tmp_path / "figs" / "a plot.png").read_bytes()).decode()
    assert (f'<img src="data:image/png;base64,{png}" data-source="figs/a plot.png" '
            'alt="a &lt;plot&gt;">') in page
    assert '<img src="data:image/gif;base64,' in page and 'data-source="anim.gif"' in page
    assert '<a href="replay.html">the replay</a>' in page
    assert re.search(r'<img alt="inline" src="data:image/gif;base64,[^"]+" '
                     r'data-source="anim.gif"', page)             # the markdown's own image
    assert 'src="https://example.org/x.png"' in page             # left as written
    page = page.replace('src="https://example.org/x.png"', "")
    assert "http" not in page.replace('content="width', "")       # no network links
    with pytest.raises(FileNotFoundError, match="missing.png"):
        write_html_report(tmp_path, figures=[("missing.png", "x")])
    with pytest.raises(ValueError, match="relative"):
        write_html_report(tmp_path, figures=[("../outside.png", "x")])
    with pytest.raises(FileNotFoundError, match="nope.md"):
        write_html_report(tmp_path, markdown_name="nope.md")
