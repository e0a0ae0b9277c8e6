"""Per-mode stability analysis of learned SDN controllers with Drake's tools."""

from sdn_drake.analysis.pendulum import (analyse_pendulum_checkpoint, check_pendulum_checkpoint,
                                         mode_closed_loop, mode_equilibria, region_of_attraction)
from sdn_drake.analysis.stability import classify, find_equilibrium, linearize_closed_loop

__all__ = ["analyse_pendulum_checkpoint", "check_pendulum_checkpoint", "mode_closed_loop",
           "mode_equilibria", "region_of_attraction", "classify", "find_equilibrium",
           "linearize_closed_loop"]
