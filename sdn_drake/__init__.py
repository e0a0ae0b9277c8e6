"""sdn-drake: switching density networks (hybrid PID controller identification) for Drake.

``sdn_drake.load(path)`` evaluates a trained checkpoint with numpy, outside any diagram;
``sdn_drake.systems.SdnController`` runs it inside a Drake diagram.
"""

from sdn_drake.checkpoint import CheckpointError
from sdn_drake.policy import Policy, load

__all__ = ["load", "Policy", "CheckpointError"]
__version__ = "0.1.0"
