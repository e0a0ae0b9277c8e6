"""Real signals to real subprocesses: every command stops within 5 s at any stage, leaves the
previous output intact and nothing partial behind, and ends its worker processes."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sdn_drake.files import MARKER, remove_stale_partials

pytestmark = pytest.mark.slow
CLI = [sys.executable, "-m", "sdn_drake"]


def _children(pid: int) -> list[int]:
    """PIDs whose parent is ``pid`` (from /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _previous_output(folder: Path) -> Path:
    folder.mkdir()
    (folder / MARKER).write_text("x")
    (folder / "report.md").write_text("the previous good run")
    return folder


def _start(*args, new_session: bool = False) -> subprocess.Popen:
    return subprocess.Popen([*CLI, *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"),
                            start_new_session=new_session)


def _wait_for(condition, timeout: float = 90.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(0.1)
    raise AssertionError("timed out waiting for the command to reach the stage")


def _stopped_cleanly(process, out: Path, signals, expected_code: int, workers=()):
    start = time.monotonic()
    for i, s in enumerate(signals):
        if i:
            time.sleep(0.2)
        process.send_signal(s)
    _, stderr = process.communicate(timeout=30)
    took = time.monotonic() - start
    assert took < 5.0, f"took {took:.1f} s to stop"
    assert process.returncode == expected_code, stderr
    assert "previous output is unchanged" in stderr and "Traceback" not in stderr, stderr
    assert "leaked semaphore" not in stderr, stderr          # (the resource tracker's warning)
    assert (out / "report.md").read_text() == "the previous good run"
    assert not [p for p in out.parent.iterdir() if ".partial-" in p.name or ".old-" in p.name]
    time.sleep(1.0)
    assert not [w for w in workers if _alive(w)], "worker processes outlived the command"


@pytest.mark.parametrize("signals,code", [((signal.SIGTERM,), 143),
                                          ((signal.SIGINT, signal.SIGINT), 130)])
def test_training_stops_promptly(tmp_path, signals, code):
    out = _previous_output(tmp_path / "run")
    process = _start("pendulum", "--quick", "--out", out, "--no-progress")
    _wait_for(lambda: len(_children(process.pid)) >= 2)     # the worker pool is training
    time.sleep(1.0)
    _stopped_cleanly(process, out, signals, code, workers=_children(process.pid))


def test_a_hang_up_of_the_whole_process_group_stops_training_cleanly(tmp_path):
    """SIGHUP to every process of the group (a closed terminal): the clean message, and no
    traceback from multiprocessing's resource tracker (which SIGHUP used to kill)."""
    out = _previous_output(tmp_path / "run")
    process = _start("pendulum", "--quick", "--out", out, "--no-progress", new_session=True)
    _wait_for(lambda: len(_children(process.pid)) >= 2)
    time.sleep(1.0)
    workers = _children(process.pid)
    os.killpg(process.pid, signal.SIGHUP)
    _, stderr = process.communicate(timeout=30)
    assert process.returncode == 129, stderr
    assert "previous output is unchanged" in stderr, stderr
    assert "Traceback" not in stderr and "KeyError" not in stderr, stderr
    assert (out / "report.md").read_text() == "the previous good run"
    time.sleep(1.0)
    assert not [w for w in workers if _alive(w)], "worker processes outlived the command"


def test_analysis_stops_on_sighup(quick_pendulum_run, tmp_path):
    run, _ = quick_pendulum_run
    out = _previous_output(tmp_path / "analysis")
    process = _start("analyse", run / "sdn.npz", "--out", out, "--no-progress")
    _wait_for(lambda: any(p.name.startswith(".analysis.partial-") for p in tmp_path.iterdir()))
    time.sleep(4.0)                                          # inside the SOS programs
    _stopped_cleanly(process, out, (signal.SIGHUP,), 129)


def test_after_sigkill_workers_exit_and_the_next_run_cleans_up(tmp_path):
    out = _previous_output(tmp_path / "run")
    process = _start("pendulum", "--quick", "--out", out, "--no-progress")
    _wait_for(lambda: len(_children(process.pid)) >= 2)
    workers = _children(process.pid)
    process.kill()
    process.wait(timeout=10)
    _wait_for(lambda: not [w for w in workers if _alive(w)], timeout=10)
    assert [p for p in tmp_path.iterdir() if ".partial-" in p.name]   # the killed run's debris
    remove_stale_partials(out)                                        # what the next run does
    assert not [p for p in tmp_path.iterdir() if ".partial-" in p.name]
    assert (out / "report.md").read_text() == "the previous good run"
