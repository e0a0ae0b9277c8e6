"""A hybrid cart-pole controller on Drake's ``cart_pole.sdf``: energy-shaping swing-up through
collocated partial feedback linearisation, and an LQR balance inside a level set of its
cost-to-go (as Underactuated Robotics describes it; written here for sdn-drake).

State ``x = [x_cart (m), theta (rad), x_cart_dot (m/s), theta_dot (rad/s)]`` in Drake's order,
theta = 0 with the pole hanging, pi upright; the action is the force on the cart (N).

- **Swing-up**: the cart's desired acceleration
  ``a = k_e theta_dot cos(theta) (E - E_d) - k_p x_cart - k_d x_cart_dot``, with
  ``E = m l^2 theta_dot^2 / 2 - m g l cos(theta)`` the pole's energy (point mass m at l from the
  pin) and ``E_d = m g l`` its energy at rest upright, since then
  ``E' = -m l k_e (theta_dot cos(theta))^2 (E - E_d)``. The force that gives the cart that
  acceleration whatever the pole does (collocated PFL) is ``u = (a + [M^-1 h]_x) / [M^-1]_xx``,
  with the plant's mass matrix M and bias h.
- **Balance**: ``u = -K (x - x*)`` (theta wrapped about pi), K and S from Drake's
  ``LinearQuadraticRegulator`` on the plant linearised at upright, applied where
  ``(x - x*)' S (x - x*) < threshold``.

Both are saturated at ``force_limit``.
"""

import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.controllers import LinearQuadraticRegulator
from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import Linearize

from sdn_drake.checks import Checked, positive
from sdn_drake.model_files import continuous_plant

CART_POLE_URL = "package://drake/examples/multibody/cart_pole/cart_pole.sdf"
POLE_MASS = 1.0           # kg, the point mass of cart_pole.sdf's pole
POLE_LENGTH = 0.5         # m, from the pin to the point mass
UPRIGHT = np.array([0.0, math.pi, 0.0, 0.0])
SWING_UP, BALANCE = 0, 1


@dataclass
class CartPoleGains(Checked):
    """The controller's settings: swing-up gains ``energy_gain`` (k_e: m/s^2 of cart
    acceleration per rad/s · J), ``position_gain`` (k_p, 1/s^2), ``velocity_gain`` (k_d, 1/s); the
    LQR's weights ``state_cost`` (diagonal of Q, on [m, rad, m/s, rad/s]) and ``force_cost``
    (R, 1/N^2); ``threshold``: the cost-to-go level below which it balances; ``force_limit``
    (N)."""

    energy_gain: float = 0.5
    position_gain: float = 1.0
    velocity_gain: float = 2.0
    state_cost: list[float] = field(default_factory=lambda: [10.0, 10.0, 1.0, 1.0])
    force_cost: float = 0.01
    threshold: float = 40.0
    force_limit: float = 100.0

    def validate(self):
        positive(self, "energy_gain", "force_cost", "threshold", "force_limit")
        if len(self.state_cost) != 4 or not all(c >= 0 for c in self.state_cost):
            raise ValueError(f"CartPoleGains.state_cost must be 4 numbers >= 0, got "
                             f"{self.state_cost}")


class CartPoleSwingUpBalance(LeafSystem):
    """The hybrid controller of the module docstring as a continuous Drake system (direct
    feedthrough): input port ``state`` (4), output port ``force`` (1, N).

    Attributes: ``K`` (1 x 4) and ``S`` (4 x 4), the LQR's gain and cost-to-go; ``gains``.
    """

    def __init__(self, gains: CartPoleGains | None = None, model: str = CART_POLE_URL):
        super().__init__()
        self.gains = CartPoleGains() if gains is None else gains
        self._plant = continuous_plant(model)
        self._context = self._plant.CreateDefaultContext()
        actuation = self._plant.get_actuation_input_port()
        actuation.FixValue(self._context, [0.0])
        self._context.SetContinuousState(UPRIGHT)
        linear = Linearize(self._plant, self._context, actuation.get_index(),
                           self._plant.get_state_output_port().get_index())
        self.K, self.S = LinearQuadraticRegulator(linear.A(), linear.B(),
                                                  np.diag(self.gains.state_cost),
                                                  np.eye(1) * self.gains.force_cost)
        self.DeclareVectorInputPort("state", 4)
        self.DeclareVectorOutputPort("force", 1, self._calc_force)

    @staticmethod
    def error(state) -> np.ndarray:
        """x - x* with theta's error wrapped to [-pi, pi)."""
        e = np.asarray(state, dtype=float) - UPRIGHT
        e[1] = (e[1] + math.pi) % (2 * math.pi) - math.pi
        return e

    def mode(self, state) -> int:
        """BALANCE (1) inside the cost-to-go level set, else SWING_UP (0)."""
        e = self.error(state)
        return BALANCE if float(e @ self.S @ e) < self.gains.threshold else SWING_UP

    def force(self, state) -> float:
        """The saturated force (N) at ``state``."""
        g = self.gains
        x = np.asarray(state, dtype=float)
        if self.mode(x) == BALANCE:
            u = -float((self.K @ self.error(x))[0])
        else:
            theta, theta_dot = x[1], x[3]
            gravity = 9.81
            energy = (0.5 * POLE_MASS * POLE_LENGTH ** 2 * theta_dot ** 2
                      - POLE_MASS * gravity * POLE_LENGTH * math.cos(theta))
            target = POLE_MASS * gravity * POLE_LENGTH
            desired = (g.energy_gain * theta_dot * math.cos(theta) * (energy - target)
                       - g.position_gain * x[0] - g.velocity_gain * x[2])
            self._plant.SetPositionsAndVelocities(self._context, x)
            mass = self._plant.CalcMassMatrix(self._context)
            bias = (self._plant.CalcBiasTerm(self._context)
                    - self._plant.CalcGravityGeneralizedForces(self._context))
            inverse = np.linalg.inv(mass)
            u = (desired + float(inverse[0] @ bias)) / inverse[0, 0]
        return float(np.clip(u, -g.force_limit, g.force_limit))

    def _calc_force(self, context, output):
        output.SetAtIndex(0, self.force(self.get_input_port(0).Eval(context)))
