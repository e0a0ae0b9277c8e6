"""Pipeline plumbing: training one model into a checkpoint, and every output's provenance."""

import platform
import subprocess
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from sdn_drake.config import config_to_dict
from sdn_drake.demonstrations import Demonstrations
from sdn_drake.laws import PidLawFamily
from sdn_drake.models.experts import fit_mixture_of_experts
from sdn_drake.models.io import save_model
from sdn_drake.models.training import train_baseline, train_sdn


def train_and_save(model: str, demos: Demonstrations, family: PidLawFamily, config, seed: int,
                   out_path) -> dict:
    """Trains one model ("sdn", "regressor" or "mdn") with a pipeline config's ``encoder`` and
    ``sdn`` or ``baseline`` settings, or fits the mixture of experts ("moe", by EM, with its
    ``moe`` settings), saves its checkpoint and returns its history."""
    if model == "sdn":
        trained, history = train_sdn(demos, family, config.encoder, config.sdn, seed)
        settings = config.sdn
    elif model == "moe":
        trained, history = fit_mixture_of_experts(demos, family, config.moe, seed)
        settings = config.moe
    else:
        trained, history = train_baseline(model, demos, family, config.encoder,
                                          config.baseline, seed)
        settings = config.baseline
    save_model(trained, out_path, {"seed": seed, "config": config_to_dict(settings),
                                   "seconds": history["seconds"]})
    return history


def _version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "not installed"


def _commit() -> str | None:
    """The git commit of the source checkout (with "+dirty" if modified), or None."""
    root = Path(__file__).resolve().parents[2]
    if not (root / ".git").exists():
        return None
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], check=True,
                                capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--",
                                "sdn_drake"], check=True, capture_output=True, text=True,
                               timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if dirty else "")


def provenance() -> dict:
    """What made an output: package and dependency versions, the commit, the machine."""
    return {"sdn_drake": _version("sdn-drake"), "drake": _version("drake"),
            "torch": _version("torch"), "numpy": _version("numpy"), "commit": _commit(),
            "python": platform.python_version(), "processor": platform.machine()}
