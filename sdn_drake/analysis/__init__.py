"""Per-mode stability analysis of learned SDN controllers with Drake's tools."""

from sdn_drake.analysis.certificates import Certificate, check_certificate, region_of_attraction
from sdn_drake.analysis.composition import Composition, energy_effect, sequential_composition
from sdn_drake.analysis.hybrid_certificate import PendulumAnalysisConfig
from sdn_drake.analysis.pendulum import (analyse_pendulum_checkpoint, check_pendulum_checkpoint,
                                         mode_equilibria)
from sdn_drake.analysis.stability import classify, find_equilibrium, linearize_closed_loop

__all__ = ["analyse_pendulum_checkpoint", "PendulumAnalysisConfig", "check_pendulum_checkpoint",
           "mode_equilibria",
           "region_of_attraction", "check_certificate", "Certificate", "Composition",
           "energy_effect", "sequential_composition", "classify", "find_equilibrium",
           "linearize_closed_loop"]
