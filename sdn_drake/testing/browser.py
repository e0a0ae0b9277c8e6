"""Checks reports and Meshcat replays in a real browser: headless Chromium through selenium.

Needs the ``test`` extra (selenium) and Debian's ``chromium`` and ``chromium-driver`` packages
(``make install`` installs them when run as root); nothing is downloaded at run time. WebGL is
rendered on the CPU by SwiftShader. Not imported by ``sdn_drake.viz``: import it explicitly.
"""

from __future__ import annotations

import io
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image
from selenium import webdriver
from selenium.common.exceptions import WebDriverException
from selenium.webdriver.chrome.service import Service

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
WINDOW = (1100, 760)      # px


class BrowserUnavailable(RuntimeError):
    """Headless Chromium could not be started (the message says why and how to fix it)."""


def start_chromium(window=WINDOW) -> webdriver.Chrome:
    """A headless Chromium with software WebGL and the browser console log enabled.

    Raises :class:`BrowserUnavailable` naming the missing binary or the start error.
    """
    for binary, package in ((CHROMIUM, "chromium"), (CHROMEDRIVER, "chromium-driver")):
        if not Path(binary).exists():
            raise BrowserUnavailable(f"{binary} not found: install Debian's {package} "
                                     "(`apt-get install -y chromium chromium-driver`, as root)")
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    # --no-sandbox: root in a container; --disable-dev-shm-usage: small /dev/shm there.
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                f"--window-size={window[0]},{window[1]}", "--hide-scrollbars"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    try:
        return webdriver.Chrome(options=options, service=Service(CHROMEDRIVER))
    except WebDriverException as error:
        raise BrowserUnavailable(f"headless Chromium did not start: {error.msg}") from error


def console_errors(driver) -> list[str]:
    """The browser console's SEVERE entries since the last call (messages)."""
    return [entry["message"] for entry in driver.get_log("browser")
            if entry["level"] == "SEVERE"]


def wait_for(driver, script: str, timeout: float = 20.0, what: str = "condition"):
    """Polls the JS expression ``script`` (``return ...``) until it is truthy; returns it."""
    deadline = time.monotonic() + timeout
    while True:
        value = driver.execute_script(script)
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(0.1)


def screenshot_pixels(driver, element=None) -> tuple[np.ndarray, bytes]:
    """(H, W, 3) uint8 pixels and the PNG bytes of the page (or of one element)."""
    png = driver.get_screenshot_as_png() if element is None else element.screenshot_as_png
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")), png


@dataclass
class ReportCheck:
    """What the browser saw in a report page."""

    images: list[dict]            # src, naturalWidth (px), naturalHeight (px)
    console_errors: list[str]
    screenshot: Path


@dataclass
class ReplayCheck:
    """What the browser saw in a Meshcat replay, at two animation times."""

    duration: float               # s, the animation clip's length
    times: tuple[float, float]    # s, the animation times of the two screenshots (read back)
    pixel_std: tuple[float, float]  # grey-level standard deviation of each canvas screenshot
    changed_fraction: float       # fraction of canvas pixels that differ between the two
    console_errors: list[str]
    screenshots: tuple[Path, Path]
    readout: str                  # the overlay's and labels' text at the second time


def check_report(driver, report_html, out_dir) -> ReportCheck:
    """Opens ``report_html`` from the file system, waits for every image and screenshots it
    to ``out_dir/report.png`` (the full page height, up to 4000 px)."""
    report_html = Path(report_html).resolve()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    console_errors(driver)                              # drop earlier pages' entries
    driver.get(report_html.as_uri())
    wait_for(driver, "return document.readyState === 'complete' && "
             "Array.from(document.images).every(i => i.complete)", what="the report's images")
    images = driver.execute_script(
        "return Array.from(document.images).map(i => ({source: i.dataset.source || "
        "i.getAttribute('src'), embedded: i.src.startsWith('data:'), "
        "naturalWidth: i.naturalWidth, naturalHeight: i.naturalHeight}))")
    height, chrome = driver.execute_script(
        "return [document.documentElement.scrollHeight, window.outerHeight - window.innerHeight]")
    driver.set_window_size(WINDOW[0], max(WINDOW[1], min(4000, height) + chrome))
    shot = out_dir / "report.png"
    shot.write_bytes(driver.get_screenshot_as_png())
    driver.set_window_size(*WINDOW)
    errors = console_errors(driver)
    leave_page(driver)
    return ReportCheck(images, errors, shot)


def check_replay(driver, replay_html, out_dir, fractions=(0.15, 0.6)) -> ReplayCheck:
    """Opens a Meshcat replay, pauses its animation, seeks it to two fractions of its length
    and screenshots the WebGL canvas at each (``out_dir/<name>_t<seconds>.png``)."""
    replay_html = Path(replay_html).resolve()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    console_errors(driver)
    driver.get(replay_html.as_uri())
    duration = float(wait_for(
        driver, "return window.viewer && viewer.animator.actions.length > 0 && "
        "viewer.animator.actions[0].getClip().duration", what="Meshcat's animation"))
    driver.execute_script("viewer.animator.pause()")
    canvas = driver.find_element("css selector", "#meshcat-pane canvas")
    shots, stds, pixels, times = [], [], [], []
    readout = ""
    for fraction in fractions:
        target = fraction * duration
        driver.execute_script("viewer.animator.seek(arguments[0]); viewer.render();", target)
        # Two animation frames: the viewer renders, the overlay's readout follows the clock.
        driver.execute_async_script(
            "const done = arguments[0]; requestAnimationFrame(() => requestAnimationFrame(done));")
        times.append(float(driver.execute_script("return viewer.animator.actions[0].time")))
        image, png = screenshot_pixels(driver, canvas)
        path = out_dir / f"{replay_html.stem}_t{target:05.2f}s.png"
        path.write_bytes(png)
        shots.append(path)
        pixels.append(image)
        stds.append(float(image.mean(axis=2).std()))
        readout = driver.execute_script(
            "return Array.from(document.querySelectorAll('#sdn-overlay, .sdn-label'))"
            ".map(e => e.innerText).join('\\n')")
    changed = float(np.mean(np.any(np.abs(pixels[0].astype(int) - pixels[1].astype(int)) > 8,
                                   axis=2)))
    errors = console_errors(driver)
    leave_page(driver)
    return ReplayCheck(duration, tuple(times), tuple(stds), changed, errors, tuple(shots),
                       readout)


def leave_page(driver):
    """Opens a blank page: a Meshcat viewer left open keeps rendering in software (about half
    a core while it is shown), and a browser kept between checks then slows the tests beside
    it."""
    driver.get("about:blank")


def check_in_browser(report_html, replay_html, out_dir) -> tuple[ReportCheck, ReplayCheck]:
    """Starts headless Chromium, checks a report and a replay, saves the screenshots into
    ``out_dir`` (``report.png`` and two ``<replay>_t<seconds>.png``) and quits the browser.

    Raises :class:`BrowserUnavailable` when Chromium cannot start.
    """
    driver = start_chromium()
    try:
        return check_report(driver, report_html, out_dir), check_replay(driver, replay_html,
                                                                        out_dir)
    finally:
        driver.quit()
