"""Seeing it move: Meshcat replays (standalone HTML), GIF animations and the HTML report.

Every function takes plain arrays, :class:`~sdn_drake.diagrams.Rollout` records and paths, and
writes one file. The headless Chromium checks of these files are test code:
:mod:`sdn_drake.testing.browser`.
"""

from sdn_drake.viz.animation import ModeMap, write_camera_gif, write_pendulum_gif
from sdn_drake.viz.html import markdown_to_html, write_html_report
from sdn_drake.viz.replay import (record_static_html, write_arm_replay, write_pendulum_replay,
                                  write_plant_replay)

__all__ = ["ModeMap", "write_camera_gif", "write_pendulum_gif", "markdown_to_html",
           "write_html_report", "record_static_html", "write_arm_replay",
           "write_pendulum_replay", "write_plant_replay"]
