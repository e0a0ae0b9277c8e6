"""Input checks shared by the viz writers: each error names the argument and what was expected."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def check_path(path, suffix: str, kind: str) -> Path:
    """``path`` as a Path ending in ``suffix``, its folder created."""
    path = Path(path)
    if path.suffix != suffix:
        raise ValueError(f"{kind} path must end in {suffix}, got {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def check_times(times, name: str = "times") -> np.ndarray:
    """(T,) float s, T >= 2, finite, >= 0 and strictly increasing."""
    times = np.asarray(times, dtype=float)
    if times.ndim != 1 or len(times) < 2:
        raise ValueError(f"{name} must have shape (T,) with T >= 2 (s), got {times.shape}")
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0) or times[0] < 0:
        raise ValueError(f"{name} must be finite, >= 0 and strictly increasing (s)")
    return times


def check_modes(modes, count: int, num_modes: int, name: str = "modes") -> np.ndarray:
    """(count,) int in [0, num_modes)."""
    modes = np.asarray(modes)
    if modes.shape != (count,):
        raise ValueError(f"{name} must have shape ({count},), got {modes.shape}")
    if not np.all(np.equal(np.mod(modes, 1), 0)) or np.any(modes < 0) or np.any(
            modes >= num_modes):
        raise ValueError(f"{name} must be integers in [0, {num_modes}) (one per mode)")
    return modes.astype(int)


def check_mode_legend(mode_names, mode_colours):
    """One colour per mode name, at least one mode."""
    if len(mode_names) != len(mode_colours) or not mode_names:
        raise ValueError(f"need one colour per mode name: {len(mode_names)} names, "
                         f"{len(mode_colours)} colours")
