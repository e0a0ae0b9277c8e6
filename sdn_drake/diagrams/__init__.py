"""Diagram builders: the pendulum closed loop, rollouts, evaluation, demonstration recording."""

from sdn_drake.diagrams.pendulum import (PendulumClosedLoop, Rollout, evaluate_closed_loop,
                                         set_pendulum_parameters)

__all__ = ["PendulumClosedLoop", "Rollout", "evaluate_closed_loop", "set_pendulum_parameters"]
