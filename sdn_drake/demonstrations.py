"""Demonstrations: state-action pairs from a teacher, with metadata, in one ``.npz`` file.

The file holds plain arrays and a JSON metadata string, read with ``allow_pickle=False``: loading
never executes code from the file. ``teacher_mode`` is ground truth for evaluation only; the
training losses never receive it.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FORMAT = "sdn-drake-demonstrations-v1"


class DemonstrationError(ValueError):
    """A demonstrations file or array that cannot be used, with the reason."""


@dataclass
class Demonstrations:
    """N samples at the control rate, episodes contiguous and in time order.

    Attributes:
        states: (N, 2n) joint states [q, v] (Drake's order; pendulum: theta from hanging down).
        actions: (N, n) applied (saturated) actions, N·m.
        teacher_mode: (N,) the teacher's mode index (evaluation only).
        time: (N,) time within the episode, s.
        episode: (N,) episode index.
        metadata: JSON-serialisable dict (plant parameters, seed, package version, ...).
    """

    states: np.ndarray
    actions: np.ndarray
    teacher_mode: np.ndarray
    time: np.ndarray
    episode: np.ndarray
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        self.states = np.asarray(self.states, dtype=float)
        self.actions = np.asarray(self.actions, dtype=float)
        if self.actions.ndim == 1:
            self.actions = self.actions[:, None]
        self.teacher_mode = np.asarray(self.teacher_mode, dtype=np.int64)
        self.time = np.asarray(self.time, dtype=float)
        self.episode = np.asarray(self.episode, dtype=np.int64)
        self.validate()

    def __len__(self) -> int:
        return len(self.states)

    @property
    def num_joints(self) -> int:
        return self.actions.shape[1]

    def validate(self, source: str = "demonstrations"):
        """Raises DemonstrationError naming the first problem found."""
        n_samples = len(self.states)
        if self.states.ndim != 2 or self.actions.ndim != 2:
            raise DemonstrationError(f"{source}: states and actions must be 2-D, got shapes "
                                     f"{self.states.shape} and {self.actions.shape}")
        if self.states.shape[1] != 2 * self.actions.shape[1]:
            raise DemonstrationError(f"{source}: states have {self.states.shape[1]} columns, "
                                     f"expected 2 x {self.actions.shape[1]} (positions, velocities)")
        for name in ("actions", "teacher_mode", "time", "episode"):
            if len(getattr(self, name)) != n_samples:
                raise DemonstrationError(f"{source}: {name} has {len(getattr(self, name))} rows, "
                                         f"states has {n_samples}")
        if n_samples == 0:
            raise DemonstrationError(f"{source}: no samples")
        for name in ("states", "actions", "time"):
            bad = ~np.isfinite(getattr(self, name))
            if bad.any():
                row = int(np.argwhere(bad)[0][0])
                raise DemonstrationError(f"{source}: {name} has NaN or inf (first at row {row})")

    def save(self, path):
        """Writes atomically (temporary file, then rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp.npz")
        os.close(fd)
        try:
            np.savez_compressed(tmp, format=np.array(FORMAT), states=self.states,
                                actions=self.actions, teacher_mode=self.teacher_mode,
                                time=self.time, episode=self.episode,
                                metadata=np.array(json.dumps(self.metadata)))
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)

    @classmethod
    def load(cls, path) -> "Demonstrations":
        path = Path(path)
        if not path.is_file():
            raise DemonstrationError(f"{path}: no such demonstrations file")
        try:
            with np.load(path, allow_pickle=False) as f:
                if "format" not in f or str(f["format"]) != FORMAT:
                    raise DemonstrationError(f"{path}: not a {FORMAT} file")
                arrays = {k: f[k] for k in ("states", "actions", "teacher_mode", "time",
                                            "episode")}
                metadata = json.loads(str(f["metadata"]))
        except DemonstrationError:
            raise
        except Exception as err:  # zip, key or JSON errors: a corrupt file
            raise DemonstrationError(f"{path}: corrupt demonstrations file ({err})") from err
        try:
            return cls(**arrays, metadata=metadata)
        except DemonstrationError as err:
            raise DemonstrationError(f"{path}: {err}") from err
