"""Demonstrations: the one dataset type, returned by every recorder and read by every trainer.

A demonstration set is N samples at the control rate: joint states, the applied actions, time and
episode index, optionally camera images, the teacher's mode (ground truth for evaluation only:
no training loss, initialisation or restart choice ever reads it), optional named per-sample
arrays (``extras``: quantities logged beside the state that no controller reads, such as a
suitcase lid's angle) and JSON metadata. It is stored
as one ``.npz`` of plain arrays read with ``allow_pickle=False``: loading never runs code from
the file.
"""

import json
from dataclasses import dataclass, field

import numpy as np

from sdn_drake.files import atomic_write, read_npz

FORMAT = "sdn-drake-demonstrations-v2"
_READABLE = (FORMAT, "sdn-drake-demonstrations-v1")
_ARRAYS = ("states", "actions", "time", "episode", "teacher_mode", "images")
_EXTRA = "extra."


class DemonstrationError(ValueError):
    """A demonstrations file or array that cannot be used, with the reason."""


def _first_bad_row(bad: np.ndarray) -> int:
    return int(np.argwhere(bad)[0][0])


@dataclass
class Demonstrations:
    """N samples, episodes contiguous and in time order.

    Row k pairs the state at t_k with the action applied over [t_k, t_k+1) (a logger of a
    sampled controller's output records the action held from the previous update: shift it).

    Attributes:
        states: (N, 2n) joint states [q, v] in Drake's order (rad, m; rad/s, m/s).
        actions: (N, n) applied (saturated) actions in the law family's units (N·m, or
            rad/s^2 for an acceleration-level law).
        time: (N,) time within the episode, s, strictly increasing within an episode.
        episode: (N,) episode index; each episode's samples are contiguous.
        teacher_mode: (N,) the demonstrator's mode, or None (evaluation only).
        images: (N, H, W, 3) uint8 RGB camera frames, or None.
        extras: named (N, ...) real arrays logged per sample (evaluation only; units in the
            recorder's docstring), selected and concatenated with the rows.
        metadata: JSON-serialisable dict (plant, demonstrator, seed, package version, ...).
    """

    states: np.ndarray
    actions: np.ndarray
    time: np.ndarray
    episode: np.ndarray
    teacher_mode: np.ndarray | None = None
    images: np.ndarray | None = None
    metadata: dict = field(default_factory=dict)
    extras: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self):
        self.validate()

    def __len__(self) -> int:
        return len(self.states)

    @property
    def num_joints(self) -> int:
        return self.actions.shape[1]

    @property
    def num_episodes(self) -> int:
        return len(np.unique(self.episode))

    def validate(self, source: str = "demonstrations"):
        """Coerces the arrays and raises DemonstrationError naming the first problem found."""
        def real(name, value):
            array = np.asarray(value)
            if array.dtype.kind not in "biuf":
                raise DemonstrationError(f"{source}: {name} must be real numbers, got dtype "
                                         f"{array.dtype}")
            return array.astype(float)

        self.states = real("states", self.states)
        self.actions = real("actions", self.actions)
        if self.actions.ndim == 1:
            self.actions = self.actions[:, None]
        self.time = real("time", self.time)
        if self.states.ndim != 2 or self.actions.ndim != 2:
            raise DemonstrationError(f"{source}: states and actions must be 2-D, got shapes "
                                     f"{self.states.shape} and {self.actions.shape}")
        if self.states.shape[1] != 2 * self.actions.shape[1]:
            raise DemonstrationError(f"{source}: states have {self.states.shape[1]} columns, "
                                     f"expected 2 x {self.actions.shape[1]} (positions, "
                                     "velocities)")
        n_samples = len(self.states)
        if n_samples == 0:
            raise DemonstrationError(f"{source}: no samples")
        for name in ("states", "actions", "time"):
            bad = ~np.isfinite(getattr(self, name))
            if bad.any():
                raise DemonstrationError(f"{source}: {name} has NaN or inf (first at row "
                                         f"{_first_bad_row(bad)})")
        self.episode = self._labels("episode", self.episode, source)
        if self.teacher_mode is not None:
            self.teacher_mode = self._labels("teacher_mode", self.teacher_mode, source)
        for name in ("actions", "time", "episode", "teacher_mode", "images"):
            value = getattr(self, name)
            if value is not None and len(value) != n_samples:
                raise DemonstrationError(f"{source}: {name} has {len(value)} rows, states has "
                                         f"{n_samples}")
        if self.images is not None:
            self.images = np.asarray(self.images)
            if self.images.dtype != np.uint8 or self.images.ndim != 4 \
                    or self.images.shape[-1] != 3:
                raise DemonstrationError(f"{source}: images must be uint8 (N, H, W, 3) RGB, got "
                                         f"{self.images.dtype} {self.images.shape}")
        starts = np.flatnonzero(np.r_[True, self.episode[1:] != self.episode[:-1]])
        if len(starts) != len(np.unique(self.episode)):
            raise DemonstrationError(f"{source}: the samples of each episode must be "
                                     "contiguous; some episode index appears in two places")
        same = self.episode[1:] == self.episode[:-1]
        backwards = same & (np.diff(self.time) <= 0)
        if backwards.any():
            row = _first_bad_row(backwards) + 1
            raise DemonstrationError(f"{source}: time must increase within an episode; row "
                                     f"{row} (t = {self.time[row]} s) does not")
        if not isinstance(self.extras, dict):
            raise DemonstrationError(f"{source}: extras must be a dict of arrays, got "
                                     f"{type(self.extras).__name__}")
        extras = {}
        for name, value in self.extras.items():
            if not isinstance(name, str) or not name.isidentifier():
                raise DemonstrationError(f"{source}: extras names must be identifiers, got "
                                         f"{name!r}")
            array = real(f"extras[{name!r}]", value)
            if array.ndim == 0 or len(array) != n_samples:
                raise DemonstrationError(f"{source}: extras[{name!r}] has shape {array.shape}, "
                                         f"expected {n_samples} rows")
            extras[name] = array
        self.extras = extras
        if not isinstance(self.metadata, dict):
            raise DemonstrationError(f"{source}: metadata must be a dict, got "
                                     f"{type(self.metadata).__name__}")

    @staticmethod
    def _labels(name: str, value, source: str) -> np.ndarray:
        array = np.asarray(value)
        if array.ndim != 1:
            raise DemonstrationError(f"{source}: {name} must be 1-D, got shape {array.shape}")
        if array.dtype.kind == "f":
            bad = ~np.isfinite(array) | (array != np.round(array))
            if bad.any():
                raise DemonstrationError(f"{source}: {name} must hold whole numbers; row "
                                         f"{_first_bad_row(bad)} is {array[bad][0]}")
        elif array.dtype.kind not in "biu":
            raise DemonstrationError(f"{source}: {name} must hold integers, got dtype "
                                     f"{array.dtype}")
        return array.astype(np.int64)

    @classmethod
    def from_arrays(cls, states, actions, period: float, episode=None, teacher_mode=None,
                    images=None, metadata: dict | None = None) -> "Demonstrations":
        """Demonstrations from plain arrays sampled every ``period`` seconds; ``episode``
        defaults to one episode, and time restarts at 0 in each episode."""
        states = np.asarray(states)
        episode = np.zeros(len(states), dtype=int) if episode is None else np.asarray(episode)
        if len(episode) != len(states):
            raise DemonstrationError(f"demonstrations: episode has {len(episode)} rows, states "
                                     f"has {len(states)}")
        starts = np.r_[True, episode[1:] != episode[:-1]] if len(episode) else episode
        index = np.arange(len(episode))
        first = np.maximum.accumulate(np.where(starts, index, 0)) if len(episode) else index
        return cls(states, actions, (index - first) * float(period), episode, teacher_mode,
                   images, dict(metadata or {}))

    def select(self, rows) -> "Demonstrations":
        """The demonstrations of ``rows`` (a slice or index array), metadata shared."""
        def pick(value):
            return None if value is None else value[rows]
        return Demonstrations(self.states[rows], self.actions[rows], self.time[rows],
                              self.episode[rows], pick(self.teacher_mode), pick(self.images),
                              dict(self.metadata),
                              {name: value[rows] for name, value in self.extras.items()})

    @classmethod
    def concatenate(cls, parts: list["Demonstrations"]) -> "Demonstrations":
        """One set of several, rows in order (episode indices kept: give each part its own);
        images, teacher modes and extras must be present in all parts or none; the first
        part's metadata."""
        if not parts:
            raise DemonstrationError("concatenate needs at least one Demonstrations")

        def join(name):
            values = [getattr(p, name) for p in parts]
            if all(v is None for v in values):
                return None
            if any(v is None for v in values):
                raise DemonstrationError(f"concatenate: {name} is present in some parts only")
            return np.concatenate(values)

        names = list(parts[0].extras)
        if any(list(p.extras) != names for p in parts):
            raise DemonstrationError("concatenate: the parts have different extras")
        return cls(*(np.concatenate([getattr(p, name) for p in parts])
                     for name in ("states", "actions", "time", "episode")),
                   join("teacher_mode"), join("images"), dict(parts[0].metadata),
                   {name: np.concatenate([p.extras[name] for p in parts]) for name in names})

    def save(self, path):
        """Writes one compressed ``.npz`` atomically (temporary file, then rename)."""
        arrays = {name: getattr(self, name) for name in _ARRAYS
                  if getattr(self, name) is not None}
        arrays.update({_EXTRA + name: value for name, value in self.extras.items()})

        def write(tmp):
            with open(tmp, "wb") as f:
                np.savez_compressed(f, format=np.array(FORMAT),
                                    metadata=np.array(json.dumps(self.metadata)), **arrays)
        atomic_write(path, write)

    @classmethod
    def load(cls, path) -> "Demonstrations":
        """Reads a file written by :meth:`save`; DemonstrationError naming the file otherwise."""
        data = read_npz(path, DemonstrationError, "demonstrations")
        if "format" not in data or str(data["format"]) not in _READABLE:
            raise DemonstrationError(f"{path}: not an sdn-drake demonstrations file (format "
                                     f"{str(data.get('format', 'missing'))!r}; this version "
                                     f"reads {' and '.join(_READABLE)})")
        missing = [name for name in ("states", "actions", "time", "episode", "metadata")
                   if name not in data]
        if missing:
            raise DemonstrationError(f"{path}: missing arrays {missing}")
        try:
            metadata = json.loads(str(data["metadata"]))
        except json.JSONDecodeError as err:
            raise DemonstrationError(f"{path}: metadata is not JSON ({err})") from err
        try:
            extras = {name.removeprefix(_EXTRA): data[name] for name in data
                      if name.startswith(_EXTRA)}
            return cls(**{name: data.get(name) for name in _ARRAYS}, metadata=metadata,
                       extras=extras)
        except DemonstrationError as err:
            raise DemonstrationError(f"{path}: {str(err).removeprefix('demonstrations: ')}") \
                from err
