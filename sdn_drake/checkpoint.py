"""Checkpoints: named numpy arrays plus a JSON config in one ``.npz`` file.

This is the only thing the Drake side needs from training. It is read with
``allow_pickle=False`` (no code from the file ever runs) and needs no torch. Writing is atomic.

Contents: ``format``, ``config`` (JSON: model kind, architecture, the law family, feature
transform, training summary, package version) and one array per model weight, named as in the
torch ``state_dict``, plus ``feature_mean`` / ``feature_std`` (input normalisation).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

FORMAT = "sdn-drake-checkpoint-v1"
MODEL_KINDS = ("sdn", "fc", "mdn", "cnn")


class CheckpointError(ValueError):
    """A checkpoint that is missing, corrupt, or does not fit what it is used for."""


def write_checkpoint(path, config: dict, arrays: dict[str, np.ndarray]):
    """Writes ``config`` and ``arrays`` to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp.npz")
    os.close(fd)
    try:
        np.savez(tmp, format=np.array(FORMAT), config=np.array(json.dumps(config)),
                 **{f"array/{k}": np.asarray(v) for k, v in arrays.items()})
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def read_checkpoint(path) -> tuple[dict, dict[str, np.ndarray]]:
    """Returns (config, arrays); raises CheckpointError naming the file and the problem."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        with np.load(path, allow_pickle=False) as f:
            if "format" not in f.files or str(f["format"]) != FORMAT:
                raise CheckpointError(f"{path}: not an {FORMAT} file")
            config = json.loads(str(f["config"]))
            arrays = {k[len("array/"):]: f[k] for k in f.files if k.startswith("array/")}
    except CheckpointError:
        raise
    except Exception as err:  # zip, key or JSON errors
        raise CheckpointError(f"{path}: corrupt checkpoint ({type(err).__name__}: {err})") from err
    if config.get("kind") not in MODEL_KINDS:
        raise CheckpointError(f"{path}: unknown model kind {config.get('kind')!r}; "
                              f"expected one of {MODEL_KINDS}")
    for name, value in arrays.items():
        if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            raise CheckpointError(f"{path}: array {name!r} holds NaN or inf")
    return config, arrays
