"""sdn-drake: switching density networks (hybrid PID controller identification) for Drake.

``sdn_drake.load(path)`` evaluates a trained checkpoint with numpy, outside any diagram;
``sdn_drake.systems.SdnController`` runs it inside a Drake diagram;
``sdn_drake.Demonstrations`` is the dataset every recorder returns and every trainer reads.
Importing the package needs neither torch nor Drake.
"""

from sdn_drake.checkpoint import CheckpointError
from sdn_drake.demonstrations import DemonstrationError, Demonstrations
from sdn_drake.policy import Policy, load

__all__ = ["load", "Policy", "CheckpointError", "Demonstrations", "DemonstrationError"]
__version__ = "0.1.0"
