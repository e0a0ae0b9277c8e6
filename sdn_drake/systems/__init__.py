"""Drake LeafSystems: the teachers, the learned SDN controller, baseline policies, one fixed law."""

from sdn_drake.systems.inspection_teacher import InspectionTeacher
from sdn_drake.systems.learned import PolicyController, SdnController, as_policy, controller_for
from sdn_drake.systems.sampled_law_controller import FixedLawController, SampledLawController
from sdn_drake.systems.switched_teacher import SwitchedLawTeacher
from sdn_drake.systems.teacher import (BALANCE, MODE_NAMES, PUMP, SPIN, EnergyTeacherGains,
                                       PendulumEnergyTeacher, teacher_mode)

__all__ = ["InspectionTeacher", "SwitchedLawTeacher", "SampledLawController", "FixedLawController", "SdnController",
           "PolicyController", "as_policy", "controller_for", "PendulumEnergyTeacher",
           "EnergyTeacherGains", "teacher_mode", "PUMP", "SPIN", "BALANCE", "MODE_NAMES"]
