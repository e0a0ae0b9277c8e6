"""Writing results safely: atomic files, atomic output folders that never hurt a user's files.

Every file sdn-drake writes goes through :func:`atomic_write` (a temporary file beside the
target, renamed over it only when complete), and every output folder through
:func:`atomic_output_dir`, so an interrupted or failed command leaves the previous good output
as it was and nothing half-written.
"""

import contextlib
import errno
import json
import math
import os
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

MARKER = ".sdn-drake-output"
"""The file that marks a folder as written by sdn-drake (so a later run may replace it)."""


class OutputFolderError(ValueError):
    """An output folder that sdn-drake refuses to write, with the reason."""


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _user_file_mode() -> int:
    return 0o666 & ~_umask()


def _user_folder_mode() -> int:
    return 0o777 & ~_umask()


def atomic_write(path, write: Callable[[Path], None]):
    """Calls ``write(tmp)`` on a temporary path beside ``path`` and renames it over ``path``.

    The temporary file is removed if ``write`` fails or is interrupted; the file gets the
    user's normal file mode (``mkstemp`` would make it private).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, _user_file_mode())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text(path, text: str):
    atomic_write(path, lambda tmp: tmp.write_text(text))


def write_json(path, data):
    write_text(path, json.dumps(data, indent=2) + "\n")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_partials(out: Path):
    """Removes ``.NAME.partial-PID-*`` / ``.NAME.old-PID-*`` folders beside ``out`` left by
    processes that no longer exist (after SIGKILL, say)."""
    if not out.parent.is_dir():
        return
    for kind in ("partial", "old"):
        for leftover in out.parent.glob(f".{out.name}.{kind}-*"):
            try:
                pid = int(leftover.name.rsplit(f".{kind}-", 1)[1].split("-")[0])
            except ValueError:
                continue
            if leftover.is_dir() and not _pid_alive(pid):
                shutil.rmtree(leftover, ignore_errors=True)


def mark_output_folder(folder: Path):
    """Leaves the marker that lets a later sdn-drake run write ``folder`` again."""
    if not (folder / MARKER).is_file():
        write_text(folder / MARKER, "written by sdn-drake; a later run may replace this "
                                    "folder or add to it\n")


def check_output_folder(out, inputs: Iterable = (), force: bool | None = False) -> Path:
    """Returns ``out`` as a Path if sdn-drake may (re)write it, else raises OutputFolderError.

    Refused: an empty path or the current directory (or one of its parents); an existing
    file; a folder that holds one of ``inputs`` (the command's own input files); a non-empty
    folder that sdn-drake did not create (no marker file), unless ``force`` (None: the
    command has no --force).
    """
    if out is None or str(out).strip() in ("", "."):
        raise OutputFolderError("--out: give a new or sdn-drake output folder, not an empty path "
                                "or the current directory")
    out = Path(out)
    resolved = out.resolve()
    if resolved == Path.cwd().resolve() or resolved in Path.cwd().resolve().parents \
            or resolved == Path.home().resolve() or resolved == Path(resolved.anchor):
        raise OutputFolderError(f"{out}: refusing to replace the current directory, one of "
                                "its parents, the home folder or the root")
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"{out}: exists and is not a folder; choose another --out")
    for item in inputs:
        item = Path(item).resolve()
        if resolved == item or resolved in item.parents:
            raise OutputFolderError(f"{out}: holds this command's input {item}; write the "
                                    "output to another folder")
    if out.is_dir() and any(out.iterdir()) and not (out / MARKER).is_file() and not force:
        raise OutputFolderError(f"{out}: is a non-empty folder that sdn-drake did not create; "
                                "choose another --out" + ("" if force is None else
                                                          ", or pass --force to replace it"))
    for parent in resolved.parents:
        if parent.exists() and not parent.is_dir():
            raise OutputFolderError(f"{out}: {parent} is a file, not a folder")
    return out


MIN_FREE_BYTES = 64 * 2 ** 20
"""Free space (bytes) an output folder's disk must have before a run starts."""


@contextlib.contextmanager
def atomic_output_dir(out, inputs: Iterable = (), force: bool = False):
    """Yields a temporary folder beside ``out`` that replaces ``out`` only if the block succeeds.

    ``out`` is first checked with :func:`check_output_folder`, and before any work that it can
    be replaced (writable) and that its disk has :data:`MIN_FREE_BYTES` free; a disk that
    fills up during the run is named. A failed or interrupted run
    (any exception, KeyboardInterrupt and SystemExit included) leaves any earlier ``out``
    untouched and removes its own partial folder; the swap's two renames are inside that
    clean-up, and the result carries the marker file.
    """
    out = check_output_folder(out, inputs, force)
    if out.exists() and not os.access(out, os.W_OK | os.X_OK):
        raise OutputFolderError(f"{out}: the folder is not writable (its permissions), so the "
                                "new output could not replace it; make it writable or give "
                                "another --out")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_partials(out)
        free = shutil.disk_usage(out.parent).free
        if free < MIN_FREE_BYTES:
            raise OutputFolderError(f"{out}: only {free / 2 ** 20:.0f} MiB free on its disk, "
                                    f"less than the {MIN_FREE_BYTES / 2 ** 20:.0f} MiB a run "
                                    "needs; free some space or give another --out")
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-{os.getpid()}-",
                                    dir=out.parent))
    except OSError as err:
        raise OutputFolderError(f"{out}: cannot create the output folder "
                                f"({err.strerror or err})") from err
    old = None
    try:
        os.chmod(tmp, _user_folder_mode())
        mark_output_folder(tmp)
        try:
            yield tmp
        except OSError as err:
            if err.errno == errno.ENOSPC:
                raise OutputFolderError(f"{out}: the disk filled up while the output was "
                                        "written (No space left on device); the previous "
                                        "output is unchanged") from err
            raise
        try:
            if out.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-{os.getpid()}-",
                                            dir=out.parent))
                os.replace(out, old / "previous")
            try:
                os.replace(tmp, out)
            except BaseException:
                if old is not None:
                    os.replace(old / "previous", out)
                raise
        except OSError as err:
            raise OutputFolderError(f"{out}: cannot replace the output folder "
                                    f"({err.strerror or err})") from err
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def _check_member(path: Path, archive: zipfile.ZipFile, info: zipfile.ZipInfo,
                  error: type[Exception], what: str):
    """``error`` unless the member is an ``.npy`` array whose header's shape and type fit the
    bytes the member holds (a header may claim any size; nothing is allocated before this)."""
    if not info.filename.endswith(".npy"):
        raise error(f"{path}: member {info.filename!r} is not an array (.npy); a {what} holds "
                    "only arrays")
    with archive.open(info) as member:
        try:
            version = np.lib.format.read_magic(member)
            read_header = {(1, 0): np.lib.format.read_array_header_1_0,
                           (2, 0): np.lib.format.read_array_header_2_0}.get(version)
            if read_header is None:
                raise ValueError(f".npy format version {version} is not read")
            shape, _, dtype = read_header(member)
        except (ValueError, OSError, EOFError, SyntaxError) as err:
            raise error(f"{path}: member {info.filename!r} is not a valid .npy array "
                        f"({err})") from err
    claimed = math.prod(shape) * dtype.itemsize
    if claimed > info.file_size:
        raise error(f"{path}: member {info.filename!r} claims an array of shape {shape} "
                    f"({claimed / 2 ** 20:.0f} MiB) but holds {info.file_size} bytes: corrupt "
                    f"{what} file")


def read_npz(path, error: type[Exception], what: str, max_bytes: int = 2 ** 31) -> dict:
    """All arrays of an ``.npz`` file, read without pickling and with a bound on their size.

    Raises ``error`` naming the file when it is missing, not a zip of ``.npy`` arrays, holds
    object arrays, or would expand to more than ``max_bytes`` (checked before anything is
    decompressed).
    """
    path = Path(path)
    if not path.is_file():
        raise error(f"{path}: " + (f"is a folder, not a {what} file" if path.is_dir() else
                                   f"is not a regular file (a pipe or device?), not a {what} "
                                   "file" if path.exists() else f"no such {what} file"))
    try:
        with zipfile.ZipFile(path) as archive:
            total = sum(info.file_size for info in archive.infolist())
            if total > max_bytes:
                raise error(f"{path}: its arrays would expand to {total / 2 ** 20:.0f} MiB, more "
                            f"than the {max_bytes / 2 ** 20:.0f} MiB a {what} may hold")
            for info in archive.infolist():
                _check_member(path, archive, info, error, what)
        with np.load(path, allow_pickle=False) as f:
            return {name: f[name] for name in f.files}
    except error:
        raise
    except ValueError as err:
        if "pickle" in str(err):
            raise error(f"{path}: holds Python objects, which a {what} never does; it was not "
                        "written by sdn-drake and is not read") from err
        raise error(f"{path}: corrupt {what} file ({err})") from err
    except (OSError, zipfile.BadZipFile, EOFError, KeyError) as err:
        raise error(f"{path}: corrupt {what} file ({type(err).__name__}: {err})") from err
