"""Drake LeafSystems: the teachers and demonstrators, the learned SDN controller (sampled, and
in continuous time for Drake's analysis), baseline policies, one fixed law, any Drake
controller sampled."""

from sdn_drake.systems.cart_pole import CartPoleSwingUpBalance
from sdn_drake.systems.continuous import ContinuousLawController
from sdn_drake.systems.inspection_teacher import InspectionTeacher
from sdn_drake.systems.kinesthetic import (DemonstrationNoise, DemonstrationPlan,
                                           KinestheticDemonstrator, sample_plan)
from sdn_drake.systems.options import OptionLawController
from sdn_drake.systems.learned import (LawPolicyController, PolicyController, SdnController,
                                       SwitchPerceptron, as_policy, controller_for)
from sdn_drake.systems.sampled_law_controller import FixedLawController, SampledLawController
from sdn_drake.systems.sampled_system import SampledSystemController
from sdn_drake.systems.suitcase_oracle import OracleSwitchController
from sdn_drake.systems.switched_teacher import SwitchedLawTeacher
from sdn_drake.systems.teacher import (BALANCE, MODE_COLOURS, MODE_NAMES, PUMP, SPIN,
                                       EnergyTeacherGains, PendulumEnergyTeacher, teacher_mode)

__all__ = ["InspectionTeacher", "SwitchedLawTeacher", "SampledLawController",
           "FixedLawController", "SdnController", "LawPolicyController", "PolicyController",
           "SwitchPerceptron", "as_policy", "controller_for", "PendulumEnergyTeacher",
           "EnergyTeacherGains", "teacher_mode", "MODE_COLOURS", "PUMP", "SPIN", "BALANCE",
           "MODE_NAMES", "KinestheticDemonstrator", "DemonstrationPlan", "DemonstrationNoise",
           "sample_plan", "OracleSwitchController", "ContinuousLawController",
           "CartPoleSwingUpBalance", "SampledSystemController", "OptionLawController"]
