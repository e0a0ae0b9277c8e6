"""sdn-drake: switching density networks (hybrid controller identification) for Drake.

``sdn_drake.load(path)`` evaluates a trained checkpoint with numpy, outside any diagram;
``sdn_drake.systems.SdnController`` runs it inside a Drake diagram;
``sdn_drake.Demonstrations`` is the dataset every recorder returns and every trainer reads
(``read_demonstrations``, ``read_csv``, ``from_drake_logs`` read a user's own);
``sdn_drake.identify(demos, family, modes="auto")`` identifies a controller from them, with
the law family from ``load_family`` and the settings of ``IdentifyConfig``; every mode of a
checkpoint is analysed on a plant with ``analyse_plant_modes`` (one mode's closed loop:
``mode_closed_loop``). Importing the package does not import torch (nor Drake's multibody and
analysis modules): the names that need them (the configs, the families, the analysis) are
imported when first used.
"""

import importlib

from sdn_drake.checkpoint import CheckpointError
from sdn_drake.demonstrations import (DemonstrationError, Demonstrations, from_drake_logs,
                                     read_csv, read_demonstrations)
from sdn_drake.identify import identify
from sdn_drake.policy import Policy, load

_LAZY = {
    "IdentifyConfig": "sdn_drake.tasks.identify",
    "identify_sdn_config": "sdn_drake.tasks.identify",
    "ExecutionConfig": "sdn_drake.tasks.execution",
    "ModeSelectionConfig": "sdn_drake.models.selection",
    "SdnConfig": "sdn_drake.models.training",
    "load_family": "sdn_drake.families",
    "PidLawFamily": "sdn_drake.laws",
    "LinearLawFamily": "sdn_drake.linear_laws",
    "parser_for": "sdn_drake.model_files",
    "analyse_plant_modes": "sdn_drake.analysis.plant_modes",
    "mode_closed_loop": "sdn_drake.diagrams.fixed_mode",
}
"""Public names whose modules need torch or Drake: imported on first use (PEP 562)."""


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'sdn_drake' has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))


__all__ = ["load", "Policy", "CheckpointError", "Demonstrations", "DemonstrationError",
           "identify", "read_demonstrations", "read_csv", "from_drake_logs", *_LAZY]
__version__ = "0.1.0"
