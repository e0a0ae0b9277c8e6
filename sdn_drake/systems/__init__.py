"""Drake LeafSystems: the pendulum teacher, the learned SDN controller, baseline policies."""

from sdn_drake.systems.inspection_teacher import InspectionTeacher
from sdn_drake.systems.learned import PolicyController, SdnController, controller_for
from sdn_drake.systems.sampled_law_controller import SampledLawController
from sdn_drake.systems.teacher import (BALANCE, MODE_NAMES, PUMP, SPIN, EnergyTeacherGains,
                                       PendulumEnergyTeacher, teacher_mode)

__all__ = ["InspectionTeacher", "SampledLawController", "SdnController", "PolicyController", "controller_for", "PendulumEnergyTeacher", "EnergyTeacherGains",
           "teacher_mode", "PUMP", "SPIN", "BALANCE", "MODE_NAMES"]
