"""The reference hybrid controller of the pendulum: pump, spin and balance PD laws."""

import math
from dataclasses import dataclass

import numpy as np

from sdn_drake.checks import Checked, positive, require
from sdn_drake.laws import wrap_angle
from sdn_drake.pendulum import GYM_PENDULUM, PendulumSpec
from sdn_drake.systems.sampled_law_controller import SampledLawController

PUMP, SPIN, BALANCE = 0, 1, 2
MODE_NAMES = ("pump", "spin", "balance")
MODE_COLOURS = ("#d95f02", "#7570b3", "#1b9e77")   # one colour per mode, in figures and replays


@dataclass
class EnergyTeacherGains(Checked):
    """The teacher's three laws on the upright error e = [wrap(theta - pi), theta_dot].

    pump:    u = +pump_kd * theta_dot          (positive velocity feedback: injects energy)
    spin:    u = -spin_kd * theta_dot          (negative velocity feedback: removes energy)
    balance: u = balance_kp * e + balance_kd * theta_dot   (PD about upright)

    Balance is used where the pendulum is within ``balance_angle`` (rad) of upright and the
    balance law does not saturate; elsewhere pump below the upright energy, spin above it.

    Why these numbers (identifiability is part of the design, see DESIGN.md): the spin gain is
    small enough that spin rarely saturates, so its magnitude is visible in the data; the pump
    gain saturates at high speed but not around the turning points of every swing; and the
    balance law is only used where it is unsaturated, which keeps its gains identifiable and its
    region a region where the linear analysis holds.
    """

    pump_kd: float = 2.0        # N·m·s/rad
    spin_kd: float = 0.25       # N·m·s/rad
    balance_kp: float = -10.0   # N·m/rad
    balance_kd: float = -2.0    # N·m·s/rad
    balance_angle: float = 0.6  # rad

    def validate(self):
        for name in ("pump_kd", "spin_kd", "balance_kp", "balance_kd"):
            require(self, math.isfinite(getattr(self, name)), name, "finite")
        positive(self, "balance_angle", unit="rad")

    def mode_parameters(self, action_noise: float) -> np.ndarray:
        """(3, 3) packed [kp, kd, log_noise] per mode, in MODE_NAMES order."""
        log_noise = math.log(max(action_noise, 1e-6))
        return np.array([[0.0, self.pump_kd, log_noise],
                         [0.0, -self.spin_kd, log_noise],
                         [self.balance_kp, self.balance_kd, log_noise]])


def teacher_mode(states, gains: EnergyTeacherGains = EnergyTeacherGains(),
                 spec: PendulumSpec = GYM_PENDULUM) -> np.ndarray:
    """The teacher's mode for Drake states (..., 2): PUMP, SPIN or BALANCE (vectorised)."""
    states = np.asarray(states, dtype=float)
    theta_up = wrap_angle(states[..., 0] - math.pi)
    theta_dot = states[..., 1]
    balance_torque = gains.balance_kp * theta_up + gains.balance_kd * theta_dot
    balance = (np.abs(theta_up) < gains.balance_angle) & (np.abs(balance_torque)
                                                          <= spec.torque_limit)
    energy = spec.energy(states)
    return np.where(balance, BALANCE, np.where(energy < 0.0, PUMP, SPIN))


class PendulumEnergyTeacher(SampledLawController):
    """The demonstrator: a Drake LeafSystem running the energy-switched pump/spin/balance laws.

    Input ``state`` is the PendulumPlant state [theta (0 = hanging down), theta_dot]. With
    ``action_noise > 0`` an optional input port ``noise`` (1) is added to the law output before
    saturation (connect a unit Gaussian source; the noise is scaled here), modelling an imperfect
    demonstrator; the evaluation teacher has none.
    """

    def __init__(self, gains: EnergyTeacherGains = EnergyTeacherGains(),
                 spec: PendulumSpec = GYM_PENDULUM, action_noise: float = 0.0):
        if action_noise < 0:
            raise ValueError(f"action_noise must be >= 0 N·m, got {action_noise}")
        super().__init__(spec.law_family(), gains.mode_parameters(action_noise),
                         spec.control_period)
        self.gains = gains
        self.spec = spec
        self.action_noise = action_noise
        self.noise_input_port = (self.DeclareVectorInputPort("noise", 1)
                                 if action_noise > 0 else None)

    def select_mode(self, context, state):
        return int(teacher_mode(state, self.gains, self.spec))

    def perturbation(self, context):
        if self.noise_input_port is None:
            return 0.0
        return self.action_noise * self.noise_input_port.Eval(context)
