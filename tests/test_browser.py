"""A report and a Meshcat replay opened in a real browser (headless Chromium, software WebGL).

Fails, never skips, when the browser cannot start: the message says what is missing. The
screenshots are kept in pytest's tmp folder (the path is printed) for a person to look at.
"""

import math

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from sdn_drake.diagrams import PendulumClosedLoop
from sdn_drake.systems import BALANCE, MODE_COLOURS, MODE_NAMES, PUMP, PendulumEnergyTeacher
from sdn_drake.viz import write_html_report, write_pendulum_gif, write_pendulum_replay
from sdn_drake.testing import browser
from sdn_drake.testing.browser import BrowserUnavailable, check_report, check_replay, start_chromium

pytestmark = pytest.mark.slow     # about 10 s: a browser start and two pages

COLOURS = MODE_COLOURS
FRACTIONS = (0.15, 0.9)        # of the replay's length: pumping from hanging, then balanced


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A small run folder: a two-pendulum replay, a GIF, a PNG and report.md -> report.html."""
    out = tmp_path_factory.mktemp("browser_run")
    loop = PendulumClosedLoop(PendulumEnergyTeacher())
    episodes = [loop.rollout([0.05, 0.0], 100), loop.rollout([math.pi - 0.2, 0.0], 100)]
    write_pendulum_replay(out / "replay.html", episodes, ["from hanging", "near upright"],
                          MODE_NAMES, COLOURS, title="browser test")
    e = episodes[0]
    write_pendulum_gif(out / "swing.gif", e.times, e.states, e.modes, e.actions, MODE_NAMES,
                       COLOURS, max_frames=10)
    fig = Figure(figsize=(3, 2))
    FigureCanvasAgg(fig)
    fig.add_subplot().plot(e.times, e.states[:, 0])
    fig.savefig(out / "angle.png", dpi=60)
    (out / "report.md").write_text("# Browser test\n\n| a | b |\n|---|---|\n| 1 | 2 |\n")
    write_html_report(out, figures=[("angle.png", "angle")], animations=[("swing.gif", "gif")],
                      replays=[("replay.html", "replay")])
    return out, episodes


@pytest.fixture(scope="module")
def driver():
    try:
        browser = start_chromium()
    except BrowserUnavailable as error:
        pytest.fail(f"the browser test needs headless Chromium: {error}", pytrace=False)
    yield browser
    browser.quit()


def test_report_loads_with_its_images(run, driver, tmp_path):
    out, _ = run
    seen = check_report(driver, out / "report.html", tmp_path)
    print(f"report screenshot: {seen.screenshot}")
    assert seen.console_errors == []
    assert [i["source"] for i in seen.images] == ["angle.png", "swing.gif"]
    assert all(i["naturalWidth"] > 0 and i["naturalHeight"] > 0 for i in seen.images), \
        seen.images
    assert seen.images[1]["naturalWidth"] == 512                      # the GIF itself
    # The page holds its images: moved alone to another folder, it shows them all.
    alone = tmp_path / "alone"
    alone.mkdir()
    (alone / "report.html").write_bytes((out / "report.html").read_bytes())
    moved = check_report(driver, alone / "report.html", tmp_path / "moved")
    assert all(i["embedded"] and i["naturalWidth"] > 0 for i in moved.images), moved.images


def colour_pixels(image: np.ndarray, hex_colour: str, tolerance: int = 40) -> int:
    rgb = np.array([int(hex_colour[i:i + 2], 16) for i in (1, 3, 5)])
    return int(np.sum(np.abs(image.astype(int) - rgb).max(axis=2) < tolerance))


def test_replay_renders_and_moves(run, driver, tmp_path):
    out, episodes = run
    seen = check_replay(driver, out / "replay.html", tmp_path, FRACTIONS)
    print(f"replay screenshots: {seen.screenshots}")
    assert seen.console_errors == []
    # The clip spans the episodes (100 samples at 20 Hz) and the page reports the set times.
    assert seen.duration == pytest.approx(99 * 0.05, abs=0.06)
    assert seen.times == pytest.approx([f * seen.duration for f in FRACTIONS], abs=0.03)
    # WebGL drew something (a blank canvas has a standard deviation of 0) ...
    assert min(seen.pixel_std) > 10, seen.pixel_std
    # ... and the two animation times look different.
    assert seen.changed_fraction > 0.002, seen.changed_fraction
    # The first pendulum pumps at the first time and balances at the second; its rod takes the
    # active mode's colour (the overlay's coloured text adds a few hundred pixels at most).
    steps = [int(round(t / 0.05)) for t in seen.times]
    assert [episodes[0].modes[k] for k in steps] == [PUMP, BALANCE]
    first, second = (np.asarray(Image.open(p).convert("RGB")) for p in seen.screenshots)
    pump, balance = COLOURS[PUMP], COLOURS[BALANCE]
    assert colour_pixels(first, pump) > colour_pixels(second, pump) + 150
    assert colour_pixels(second, balance) > colour_pixels(first, balance) + 150
    # The live labels follow the clock: "from hanging" now balances, at u = the logged torque.
    label = seen.readout.split("from hanging\n")[1].splitlines()[0]
    assert label.startswith("balance, u = ") and label.endswith(" N·m"), seen.readout
    assert float(label.split("= ")[1].split(" ")[0].replace("−", "-")) == pytest.approx(
        episodes[0].actions[steps[1]], abs=0.006)
    assert f"t = {seen.times[1]:.2f} s" in seen.readout


def test_the_pipeline_report_and_replay_in_the_browser(quick_pendulum_run, driver):
    """What `sdn-drake pendulum` writes, as a person opens it; screenshots kept in the run."""
    out, _ = quick_pendulum_run
    seen = check_report(driver, out / "report.html", out / "browser")
    assert seen.console_errors == []
    names = {i["source"] for i in seen.images}
    assert {"controller_response.png", "swing_up.gif", "stability/certified_regions.png"} <= names
    assert all(i["naturalWidth"] > 0 for i in seen.images), seen.images
    replay = check_replay(driver, out / "replay.html", out / "browser", FRACTIONS)
    assert replay.console_errors == [] and min(replay.pixel_std) > 10
    assert replay.changed_fraction > 0.002
    print(f"screenshots: {seen.screenshot}, {replay.screenshots}")


def test_a_missing_browser_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(browser, "CHROMIUM", "/nonexistent/chromium")
    with pytest.raises(BrowserUnavailable, match="/nonexistent/chromium not found: install "
                       "Debian's chromium"):
        browser.start_chromium()


def test_a_plant_replay_draws_both_copies_and_the_active_mode(driver, tmp_path):
    """write_plant_replay of Drake's acrobot model, two episodes side by side: the canvas
    shows the links, the scene moves between two times, and the sphere over the first copy
    takes the colour of the mode active at each time."""
    from sdn_drake.diagrams import Rollout
    from sdn_drake.viz import write_plant_replay
    times = np.arange(60) * 0.05
    swing = np.stack([np.sin(times), 2 * np.cos(times), np.zeros(60), np.zeros(60)], 1)
    modes = (times > 1.5).astype(int)
    colours = ["#1b9e77", "#d95f02"]
    path = write_plant_replay(tmp_path / "acrobot.html",
                              "package://drake/examples/acrobot/Acrobot.urdf",
                              [Rollout(times, swing, np.zeros(60), modes),
                               Rollout(times, -swing, np.zeros(60), 1 - modes)],
                              ["first", "second"], ["swing-up", "balance"], colours)
    seen = check_replay(driver, path, tmp_path, (0.1, 0.9))
    assert seen.console_errors == []
    assert min(seen.pixel_std) > 10 and seen.changed_fraction > 0.002, seen
    first, second = (np.asarray(Image.open(p).convert("RGB")) for p in seen.screenshots)
    left = slice(0, first.shape[1] // 2)
    assert colour_pixels(first[:, left], colours[0]) > colour_pixels(second[:, left], colours[0])
    assert colour_pixels(second[:, left], colours[1]) > colour_pixels(first[:, left], colours[1])
    assert "first, second (in that order" in seen.readout
