"""Pipeline plumbing: atomic output folders, JSON writing, worker pools."""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import os
import shutil
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path


@contextlib.contextmanager
def atomic_output_dir(out: Path):
    """Yields a temporary folder beside ``out`` that replaces ``out`` only if the block succeeds.

    A failed run leaves any earlier ``out`` untouched and removes its own partial folder.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)          # mkdtemp's folder is private; the result is not
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        os.replace(out, old)
    os.replace(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def write_json(path: Path, data):
    Path(path).write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")


def worker_pool(workers: int) -> ProcessPoolExecutor:
    """A process pool whose workers use one torch thread each (spawned: no forked state)."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_init_worker)


def _init_worker():
    import torch
    torch.set_num_threads(1)


def default_workers() -> int:
    return max(1, min(2, os.cpu_count() or 1))
