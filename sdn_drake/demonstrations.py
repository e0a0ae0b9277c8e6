"""Demonstrations: the one dataset type, returned by every recorder and read by every trainer.

A demonstration set is N samples at the control rate: joint states, the applied actions, time and
episode index, optionally camera images, the teacher's mode (ground truth for evaluation only:
no training loss, initialisation or restart choice ever reads it), optional named per-sample
arrays (``extras``: quantities logged beside the state that no controller reads, such as a
suitcase lid's angle) and JSON metadata. It is stored
as one ``.npz`` of plain arrays read with ``allow_pickle=False``: loading never runs code from
the file.

Readers for a user's own data: :func:`read_csv` (a CSV with the header of :data:`CSV_HELP`),
:func:`from_drake_logs` (``VectorLog`` s of a plant's state and of the actuation, as
``LogVectorOutput`` records them), :meth:`Demonstrations.from_arrays`, and
:func:`read_demonstrations`, which picks the reader by the file's suffix.
"""

import csv
import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sdn_drake.files import atomic_write, read_npz

FORMAT = "sdn-drake-demonstrations-v2"
_READABLE = (FORMAT, "sdn-drake-demonstrations-v1")
_ARRAYS = ("states", "actions", "time", "episode", "teacher_mode", "images")
_EXTRA = "extra."
CSV_HELP = ("one row per control sample; header columns q0..q{n-1} (positions, rad or m), "
            "v0..v{n-1} (velocities, rad/s or m/s), u0..u{m-1} (the action applied from this "
            "sample to the next, one per actuator: m = n when every joint is actuated), episode (integer, rows of an episode contiguous), optional "
            "time (s, increasing within an episode; else pass period) and optional mode "
            "(the demonstrator's mode, for evaluation only)")
_TIME_TOLERANCE = 1e-9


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
        actions: (N, m) applied (saturated) actions in the law family's units (N·m, or
            rad/s^2 for an acceleration-level law), one per actuator (m = n when fully
            actuated).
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
        """n: the state is [q, v], 2n numbers."""
        return self.states.shape[1] // 2

    @property
    def num_actions(self) -> int:
        """m: one action per actuator (n for a fully actuated plant)."""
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
        width, m = self.states.shape[1], self.actions.shape[1]
        if width % 2 or width == 0 or not 1 <= m <= width // 2:
            raise DemonstrationError(f"{source}: states have {width} columns and actions "
                                     f"{m}: expected 2n state columns (n positions, n "
                                     f"velocities) and 1 to n actions (one per actuator)")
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
            if value is not None and (np.ndim(value) == 0 or len(value) != n_samples):
                rows = f"{len(value)} rows" if np.ndim(value) else "no rows (a scalar)"
                raise DemonstrationError(f"{source}: {name} has {rows}, states has "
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
            bad = ~np.isfinite(array) | (array != np.round(array)) | (np.abs(array) > 2 ** 62)
            if bad.any():
                raise DemonstrationError(f"{source}: {name} must hold whole numbers (of at "
                                         f"most 2^62); row {_first_bad_row(bad)} is "
                                         f"{array[bad][0]}")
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
                   images, _metadata(metadata))

    def select(self, rows) -> "Demonstrations":
        """The demonstrations of ``rows`` (a slice or index array), metadata shared."""
        def pick(value):
            return None if value is None else value[rows]
        return Demonstrations(self.states[rows], self.actions[rows], self.time[rows],
                              self.episode[rows], pick(self.teacher_mode), pick(self.images),
                              dict(self.metadata),
                              {name: value[rows] for name, value in self.extras.items()})

    @classmethod
    def concatenate(cls, parts: list["Demonstrations"],
                    metadata: dict | None = None) -> "Demonstrations":
        """One set from several, rows in order, episodes renumbered 0, 1, ... in order;
        images, teacher modes and extras must be present in every part or in none; metadata:
        the given dict, else the first part's."""
        if not parts:
            raise DemonstrationError("demonstrations: nothing to concatenate")
        episodes, offset = [], 0
        for part in parts:
            order = np.r_[0, np.cumsum(part.episode[1:] != part.episode[:-1])]
            episodes.append(order + offset)
            offset += int(order[-1]) + 1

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
                     for name in ("states", "actions", "time")), np.concatenate(episodes),
                   join("teacher_mode"), join("images"),
                   _metadata(parts[0].metadata if metadata is None else metadata),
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


# --------------------------------------------------------------------------- readers
def _metadata(metadata) -> dict:
    """A copy of ``metadata`` (None: empty); DemonstrationError unless it is a mapping."""
    if metadata is None:
        return {}
    if not isinstance(metadata, Mapping):
        raise DemonstrationError(f"metadata must be a dict of names to values, got "
                                 f"{type(metadata).__name__} {metadata!r}")
    return dict(metadata)


def read_demonstrations(path, period: float | None = None) -> "Demonstrations":
    """Demonstrations from a file: ``.npz`` (written by :meth:`Demonstrations.save`) or
    ``.csv`` (see :func:`read_csv`; ``period`` in s when it has no time column)."""
    path = Path(path)
    if path.is_dir():
        raise DemonstrationError(f"{path}: is a folder, not a demonstrations file (.npz or "
                                 ".csv)")
    if path.suffix.lower() == ".npz":
        demos = Demonstrations.load(path)
        _check_episodes(demos.episode, np.arange(len(demos)), str(path), "row")
        return demos
    if path.suffix.lower() == ".csv":
        return read_csv(path, period)
    raise DemonstrationError(f"{path}: unknown demonstrations format {path.suffix!r}; expected "
                             f".npz (sdn-drake) or .csv ({CSV_HELP})")


def _csv_columns(path: Path, header: list[str]) -> tuple[int, dict[str, int]]:
    """(n, column index of every name) from a CSV header; DemonstrationError naming what is
    wrong."""
    names = [h.strip() for h in header]
    seen = {}
    for i, name in enumerate(names):
        if name in seen:
            raise DemonstrationError(f"{path}: column {name!r} appears twice (columns "
                                     f"{seen[name] + 1} and {i + 1})")
        seen[name] = i
        if not (re.fullmatch(r"[qvu]\d+", name) or name in ("episode", "time", "mode")):
            raise DemonstrationError(f"{path}: unknown column {name!r} (column {i + 1}); "
                                     f"expected {CSV_HELP}")
    joints = {letter: sorted(int(n[1:]) for n in names if n[:1] == letter and n[1:].isdigit())
              for letter in "qvu"}
    n = len(joints["q"])
    for letter, what in (("q", "positions"), ("v", "velocities"), ("u", "actions")):
        count = len(joints[letter]) if letter == "u" else n
        if joints[letter] != list(range(count)) or count == 0 or count > n:
            found = [letter + str(j) for j in joints[letter]]
            many = ("one per actuator, at most as many as the q columns" if letter == "u"
                    else "one per joint, as many as the q columns")
            raise DemonstrationError(f"{path}: {what} columns are {found}; expected "
                                     f"{letter}0..{letter}{max(count - 1, 0)} ({many})")
    if "episode" not in seen:
        raise DemonstrationError(f"{path}: no 'episode' column; expected {CSV_HELP}")
    return n, seen


def read_csv(path, period: float | None = None) -> Demonstrations:
    """Demonstrations from a CSV file with a header (see :data:`CSV_HELP`).

    Args:
        path: the file.
        period: the control period (s), needed only when there is no ``time`` column (time
            then restarts at 0 in every episode); with a time column it must match the
            spacing of the samples when given.
    Raises:
        DemonstrationError naming the file, the line (1 is the header) and the column of the
        first problem: a missing or unknown column, a short row, a value that is not a number,
        NaN or inf, an episode whose rows are not contiguous, time that does not increase
        within an episode, or an episode of one sample (no transition to learn from); a
        period that is not > 0.
    """
    path = Path(path)
    if period is not None and not 0 < period < math.inf:
        raise DemonstrationError(f"{path}: period must be > 0 s, got {period}")
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:    # a BOM (Excel) is dropped
            rows = list(csv.reader(f))
    except OSError as err:
        raise DemonstrationError(f"{path}: cannot read the CSV file ({err.strerror})") from err
    except (UnicodeDecodeError, csv.Error) as err:
        raise DemonstrationError(f"{path}: not a CSV text file ({err})") from err
    if not rows:
        raise DemonstrationError(f"{path}: empty file; expected a header: {CSV_HELP}")
    n, columns = _csv_columns(path, rows[0])
    body = [(line, row) for line, row in enumerate(rows[1:], start=2) if any(c.strip()
                                                                             for c in row)]
    if not body:
        raise DemonstrationError(f"{path}: no data rows after the header")
    names = rows[0]
    values = np.empty((len(body), len(names)))
    for r, (line, row) in enumerate(body):
        if len(row) != len(names):
            raise DemonstrationError(f"{path}: line {line} has {len(row)} fields, the header "
                                     f"{len(names)}")
        for c, text in enumerate(row):
            try:
                values[r, c] = float(text)
            except ValueError:
                raise DemonstrationError(f"{path}: line {line}, column {names[c].strip()!r}: "
                                         f"{text!r} is not a number") from None
            if not np.isfinite(values[r, c]):
                raise DemonstrationError(f"{path}: line {line}, column {names[c].strip()!r}: "
                                         f"{text.strip()} (every value must be finite)")
    lines = np.array([line for line, _ in body])

    def column(name):
        return values[:, columns[name]]

    def whole(name):
        value = column(name)
        bad = (value != np.round(value)) | (np.abs(value) > 2 ** 62)
        if bad.any():
            r = _first_bad_row(bad)
            raise DemonstrationError(f"{path}: line {lines[r]}, column {name!r}: {value[r]} "
                                     "is not a whole number (of at most 2^62)")
        return value.astype(np.int64)

    episode = whole("episode")
    _check_episodes(episode, lines, str(path), "line")
    if "time" in columns:
        time = column("time")
        _check_time(time, episode, lines, str(path), "line", period)
    elif period is None:
        raise DemonstrationError(f"{path}: no 'time' column; give the control period "
                                 "(period=..., or --period) to time the samples")
    else:
        time = None
    states = np.stack([column(f"{x}{j}") for x in "qv" for j in range(n)], 1)
    actions = np.stack([column(name) for name in sorted(
        (c for c in columns if c.startswith("u")), key=lambda c: int(c[1:]))], 1)
    mode = whole("mode") if "mode" in columns else None
    metadata = {"source": str(path), "format": "csv"}
    try:
        if time is None:
            return Demonstrations.from_arrays(states, actions, period, episode, mode,
                                              metadata=metadata)
        return Demonstrations(states, actions, time, episode, mode, metadata=metadata)
    except DemonstrationError as err:
        raise DemonstrationError(f"{path}: {str(err).removeprefix('demonstrations: ')}") \
            from err


def _check_episodes(episode: np.ndarray, rows: np.ndarray, source: str, unit: str):
    """Contiguous episodes of at least two samples; DemonstrationError naming the row."""
    starts = np.flatnonzero(np.r_[True, episode[1:] != episode[:-1]])
    seen = set()
    for i, start in enumerate(starts):
        end = starts[i + 1] if i + 1 < len(starts) else len(episode)
        label = int(episode[start])
        if label in seen:
            raise DemonstrationError(f"{source}: {unit} {rows[start]}: episode {label} starts "
                                     "again; the rows of an episode must be contiguous")
        seen.add(label)
        if end - start < 2:
            raise DemonstrationError(f"{source}: {unit} {rows[start]}: episode {label} has "
                                     "one sample; an episode needs at least two")


def _check_time(time: np.ndarray, episode: np.ndarray, rows: np.ndarray, source: str,
                unit: str, period: float | None):
    same = episode[1:] == episode[:-1]
    step = np.diff(time)
    backwards = same & (step <= 0)
    if backwards.any():
        r = _first_bad_row(backwards) + 1
        raise DemonstrationError(f"{source}: {unit} {rows[r]}, column 'time': {time[r]} s "
                                 f"does not increase (previous {time[r - 1]} s in the same "
                                 "episode)")
    if period is not None:
        off = same & (np.abs(step - period) > 1e-6 * max(period, 1.0))
        if off.any():
            r = _first_bad_row(off) + 1
            raise DemonstrationError(f"{source}: {unit} {rows[r]}, column 'time': step "
                                     f"{step[r - 1]:.6g} s differs from the period {period} s")


def _log_arrays(log, name: str):
    """(times (T,), data (T, size)) of a VectorLog (or anything with ``sample_times()`` and
    ``data()``)."""
    try:
        times = np.asarray(log.sample_times(), dtype=float)
        data = np.asarray(log.data(), dtype=float)
    except AttributeError:
        raise DemonstrationError(f"{name}: expected a Drake VectorLog (from LogVectorOutput), "
                                 f"got {type(log).__name__}") from None
    if data.ndim != 2 or data.shape[1] != len(times):
        raise DemonstrationError(f"{name}: data has shape {data.shape}, expected (size, "
                                 f"{len(times)} samples)")
    if len(times) < 2:
        raise DemonstrationError(f"{name}: {len(times)} samples; a log needs at least two")
    if np.any(np.diff(times) < 0):
        r = _first_bad_row(np.diff(times) < 0) + 1
        raise DemonstrationError(f"{name}: sample times go back at sample {r} "
                                 f"({times[r - 1]} s -> {times[r]} s)")
    bad = ~np.isfinite(data.T)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise DemonstrationError(f"{name}: NaN or inf at sample {r} (t = {times[r]} s), "
                                 f"entry {c}")
    return times, data.T


def from_drake_logs(state_log, action_log, period: float, mode_log=None, start_time=None,
                    episode: int = 0, metadata: dict | None = None) -> Demonstrations:
    """One episode of demonstrations from Drake logs, resampled to the control period.

    ``state_log`` logs the plant's state [q, v] (Drake order) and ``action_log`` the
    controller's action (and ``mode_log``, optionally, its mode; evaluation only), as
    ``LogVectorOutput`` records them: either at every simulator step or every ``period`` s.
    Sample k pairs the state at t_k = start + k period (linearly interpolated between logged
    samples when needed) with the action applied over [t_k, t_k+1). A sampled controller's
    output logged at t_k is the value held over [t_k-1, t_k) (the log is taken before that
    instant's update), so that action is the last value logged in (t_k, t_k+1], i.e. at
    t_k+1 for a log every period: the pairing shifts the action log by one sample.

    Args:
        state_log: the plant state's ``VectorLog`` (``sample_times()``, ``data()``).
        action_log: the actuation's ``VectorLog``.
        period: the control period (s).
        mode_log: the demonstrator's mode's ``VectorLog`` (evaluation only), or None.
        start_time: t_0 (s); default the first state sample.
        episode: the episode index of every sample.
        metadata: a dict stored with the demonstrations.
    Raises:
        DemonstrationError naming the log: sizes that do not fit (state 2n, action m <= n), time
        that goes back, NaN, or logs that cover fewer than two control periods.
    """
    if not period > 0:
        raise DemonstrationError(f"period must be > 0 s, got {period}")
    t_state, states = _log_arrays(state_log, "state_log")
    t_action, actions = _log_arrays(action_log, "action_log")
    m = actions.shape[1]
    if states.shape[1] % 2 or m > states.shape[1] // 2:
        raise DemonstrationError(f"state_log has {states.shape[1]} entries per sample, "
                                 f"action_log {m}: expected 2n [q, v] (log the plant's state "
                                 f"output port) and at most n actions")
    t0 = t_state[0] if start_time is None else float(start_time)
    end = min(t_state[-1], t_action[-1])
    count = int(np.floor((end - t0) / period + _TIME_TOLERANCE))      # full intervals
    if count < 2:
        raise DemonstrationError(f"the logs cover {max(end - t0, 0.0):.6g} s from t = {t0} s, "
                                 f"fewer than two control periods of {period} s")
    grid = t0 + period * np.arange(count)
    tol = _TIME_TOLERANCE * max(1.0, abs(end))
    if grid[0] < t_state[0] - tol:
        raise DemonstrationError(f"state_log starts at {t_state[0]} s, after start_time {t0} s")
    # the state at t_k: the last value logged at t_k (exact), else interpolated
    exact = np.searchsorted(t_state, grid + tol, side="right") - 1
    hit = np.abs(t_state[exact] - grid) <= tol
    interpolated = np.stack([np.interp(grid, t_state, states[:, i])
                             for i in range(states.shape[1])], 1)
    x = np.where(hit[:, None], states[exact], interpolated)

    def held(times, values, name):
        last = np.searchsorted(times, grid + period + tol, side="right") - 1
        covered = times[last] > grid + tol
        if not covered.all():
            k = _first_bad_row(~covered)
            raise DemonstrationError(f"{name}: no sample in ({grid[k]:.6g}, "
                                     f"{grid[k] + period:.6g}] s; log it at least every "
                                     f"period ({period} s)")
        return values[last]

    u = held(t_action, actions, "action_log")
    modes = None
    if mode_log is not None:
        t_mode, mode_values = _log_arrays(mode_log, "mode_log")
        modes = held(t_mode, mode_values, "mode_log")[:, 0]
        bad = (modes != np.round(modes)) | (np.abs(modes) > 2 ** 62)
        if bad.any():
            k = _first_bad_row(bad)
            raise DemonstrationError(f"mode_log: {modes[k]} at t = {grid[k]:.6g} s is not a "
                                     "whole number (of at most 2^62): log the mode index")
        modes = modes.astype(np.int64)
    return Demonstrations(x, u, grid - t0, np.full(count, int(episode)), modes,
                          metadata=dict(_metadata(metadata), period=period,
                                        format="drake-logs"))
