"""Diagram builders: the pendulum, the inspection arm and any plant from a model file in closed
loop, rollouts, recording, and continuous-time loops of learned laws for the analysis
(``mode_closed_loop``, which Drake's ``Linearize`` takes)."""

from sdn_drake.diagrams.assets import load_arm, parser_for
from sdn_drake.diagrams.fixed_mode import arm_goal_loop, mode_closed_loop, pendulum_mode_loop
from sdn_drake.diagrams.inspection import (DEFAULT_INSPECTION, InspectionSpec,
                                           build_inspection_diagram, inspection_goals,
                                           run_inspection)
from sdn_drake.diagrams.pendulum import (PendulumClosedLoop, Rollout, evaluate_closed_loop,
                                         record_demonstrations, set_pendulum_parameters)
from sdn_drake.diagrams.plant import (PlantLoop, PlantModelError, build_loop, build_plant_loop,
                                      load_plant, record_episodes, simulate_episode)

__all__ = ["PendulumClosedLoop", "Rollout", "evaluate_closed_loop", "record_demonstrations",
           "set_pendulum_parameters", "InspectionSpec", "DEFAULT_INSPECTION",
           "build_inspection_diagram", "inspection_goals", "run_inspection", "load_arm",
           "parser_for", "pendulum_mode_loop", "arm_goal_loop", "mode_closed_loop", "PlantLoop",
           "PlantModelError", "build_loop", "build_plant_loop", "load_plant", "record_episodes",
           "simulate_episode"]
