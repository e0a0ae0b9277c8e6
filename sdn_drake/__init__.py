"""sdn-drake: switching density networks (hybrid PID controller identification) for Drake.

``sdn_drake.load(path)`` evaluates a trained checkpoint with numpy, outside any diagram;
``sdn_drake.systems.SdnController`` runs it inside a Drake diagram;
``sdn_drake.Demonstrations`` is the dataset every recorder returns and every trainer reads
(``read_demonstrations``, ``read_csv``, ``from_drake_logs`` read a user's own);
``sdn_drake.identify(demos, family, modes="auto")`` identifies a controller from them.
Importing the package needs neither torch nor Drake.
"""

from sdn_drake.checkpoint import CheckpointError
from sdn_drake.demonstrations import (DemonstrationError, Demonstrations, from_drake_logs,
                                     read_csv, read_demonstrations)
from sdn_drake.identify import identify
from sdn_drake.policy import Policy, load

__all__ = ["load", "Policy", "CheckpointError", "Demonstrations", "DemonstrationError",
           "identify", "read_demonstrations", "read_csv", "from_drake_logs"]
__version__ = "0.1.0"
