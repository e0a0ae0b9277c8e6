"""The torque-limited pendulum of gymnasium's ``Pendulum-v1``: the one place its constants live.

Conventions (Drake's): the state is ``[theta, theta_dot]`` with ``theta`` measured from *hanging
down* (rad) and ``theta_dot`` in rad/s; the action is the joint torque (N·m). gymnasium measures
the angle from upright; ``upright_error`` converts. Drake's ``PendulumPlant`` is a point mass, and
``drake_parameters`` gives the point mass whose dynamics equal gymnasium's uniform rod:
``theta_ddot = -15 sin(theta) + 3 u`` (i.e. ``15 sin(theta_up) + 3 u``).
"""

import math
from dataclasses import dataclass

import numpy as np

from sdn_drake.laws import PidLawFamily, wrap_angle


@dataclass(frozen=True)
class PendulumSpec:
    """Physical constants, control rate, episode and reward of the benchmark (SI units)."""

    rod_mass: float = 1.0            # kg, uniform rod (gymnasium)
    rod_length: float = 1.0          # m
    gravity: float = 10.0            # m/s^2
    damping: float = 0.0             # N·m·s/rad
    torque_limit: float = 2.0        # N·m
    control_period: float = 0.05     # s (20 Hz, zero-order hold)
    episode_steps: int = 200         # 10 s
    start_angle_range: float = math.pi      # |theta_up(0)| <= this (uniform)
    start_speed_range: float = 1.0          # |theta_dot(0)| <= this (uniform)
    reward_speed_weight: float = 0.1
    reward_torque_weight: float = 0.001

    @property
    def inertia(self) -> float:
        """Rod inertia about the pivot, m l^2 / 3 (kg·m^2)."""
        return self.rod_mass * self.rod_length ** 2 / 3.0

    @property
    def gravity_coefficient(self) -> float:
        """a in theta_ddot = a sin(theta_up) + b u: 3 g / (2 l) (1/s^2)."""
        return self.rod_mass * self.gravity * self.rod_length / 2.0 / self.inertia

    @property
    def torque_coefficient(self) -> float:
        """b in theta_ddot = a sin(theta_up) + b u: 1 / I (1/(kg·m^2))."""
        return 1.0 / self.inertia

    def acceleration(self, angle, speed, torque, upright: bool = False):
        """The rod's angular acceleration (rad/s^2): -a sin(theta) + b (u - c theta_dot) at the
        angle theta from hanging (rad), or with ``upright`` a sin(e) + b (u - c theta_dot) at
        the upright error e = theta - pi; ``speed`` theta_dot (rad/s), ``torque`` u (N·m) as
        applied (already saturated). Floats or numpy arrays. The one numpy form of the dynamics
        that the certificates and their simulations use."""
        sign = 1.0 if upright else -1.0
        return (sign * self.gravity_coefficient * np.sin(angle)
                + self.torque_coefficient * (torque - self.damping * speed))

    def drake_parameters(self) -> dict:
        """Point-mass parameters of Drake's PendulumPlant with the same dynamics as the rod."""
        length = 2.0 * self.rod_length / 3.0           # m l_c^2 = I and m l_c = m_rod l / 2
        mass = self.inertia / length ** 2
        return dict(mass=mass, length=length, gravity=self.gravity, damping=self.damping)

    def energy(self, state) -> np.ndarray:
        """Mechanical energy relative to resting upright (J): 0 upright at rest, -m g l hanging."""
        state = np.asarray(state, dtype=float)
        theta, theta_dot = state[..., 0], state[..., 1]
        return (0.5 * self.inertia * theta_dot ** 2
                + self.rod_mass * self.gravity * self.rod_length / 2.0 * (-np.cos(theta) - 1.0))

    def reward(self, state, torque) -> np.ndarray:
        """gymnasium's per-step reward -(theta_up^2 + 0.1 theta_dot^2 + 0.001 u^2)."""
        state = np.asarray(state, dtype=float)
        theta_up = upright_error(state[..., 0])
        return -(theta_up ** 2 + self.reward_speed_weight * state[..., 1] ** 2
                 + self.reward_torque_weight * np.asarray(torque, dtype=float) ** 2)

    def sample_initial_states(self, count: int, seed: int, speed_range: float | None = None):
        """gymnasium's start distribution, as Drake states (count, 2)."""
        rng = np.random.default_rng(seed)
        speed = self.start_speed_range if speed_range is None else speed_range
        theta_up = rng.uniform(-self.start_angle_range, self.start_angle_range, count)
        theta_dot = rng.uniform(-speed, speed, count)
        return np.stack([wrap_angle(theta_up + math.pi), theta_dot], axis=1)

    def law_family(self) -> PidLawFamily:
        """The pendulum's PD family: gains and noise learned, reference fixed at upright."""
        return PidLawFamily(num_joints=1, learned=("kp", "kd", "log_noise"),
                            fixed={"reference": (math.pi,)}, wrap_error=True,
                            action_limit=self.torque_limit, dt=self.control_period)


GYM_PENDULUM = PendulumSpec()


def upright_error(theta) -> np.ndarray:
    """Angle from upright, wrapped to [-pi, pi) (gymnasium's theta), from Drake's angle."""
    return wrap_angle(np.asarray(theta, dtype=float) - math.pi)


def state_grid(resolution: int = 201, max_speed: float = 8.0):
    """A grid over the (theta, theta_dot) plane: (theta_up axis (R,), theta_dot axis (R,),
    Drake states (R*R, 2)); theta_up in [-pi, pi] rad, theta_dot in [-max_speed, max_speed]
    rad/s."""
    theta_up = np.linspace(-math.pi, math.pi, resolution)
    theta_dot = np.linspace(-max_speed, max_speed, resolution)
    tu, td = np.meshgrid(theta_up, theta_dot)
    states = np.stack([tu.ravel() + math.pi, td.ravel()], axis=1)
    return theta_up, theta_dot, states
