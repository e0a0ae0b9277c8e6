"""Hybrid demonstrators of known structure on Drake plants, for tests and benchmarks.

Each :class:`HybridSystem` is a plant model file, a PID law family, the true laws (one row of
packed parameters per mode) and a state-based switch; each :class:`DrakeDemonstrator` is a
Drake controller system on a plant (Drake's own ``AcrobotSpongController`` on ``AcrobotPlant``;
this package's cart-pole swing-up and balance) with a linear law family that expresses it and
its true weights. :func:`demonstrations` records a demonstrator in Drake
(:func:`~sdn_drake.diagrams.plant.record_episodes`, which pairs each state with the action
applied after it exactly as :func:`~sdn_drake.demonstrations.from_drake_logs` pairs a user's
``LogVectorOutput`` logs: ``tests/test_readers.py`` checks the two agree bit for bit).

==================  ======  =============  ========================================  =====  ==========
system              joints  actuation      learned                                   modes  saturation
==================  ======  =============  ========================================  =====  ==========
``pendulum_gains``   1      torque         kp, kd, noise (wrapped error)              3     the joint
``arm_gains``        2      torque         kp, kd, noise                              2     shoulder
``arm_setpoints``    2      torque         kp, kd, references, noise                  3     shoulder
``arm_tour``         2      accel.         references (gains fixed): a tour           4     none
``rotor_tour``       1      accel.         references (gains fixed, wrapped)          5     none
``acrobot_spong``    2      elbow only     LQR gain; PFL, energy weights (linear)     2     the elbow
``cart_pole``        2      cart only      LQR gain; PFL, energy weights (linear)     2     the cart
==================  ======  =============  ========================================  =====  ==========

In both tours every mode's reference lies outside the region where the mode is active (in the
next region): the demonstrator hands over before it arrives, so the arm keeps circulating.
Units: rad, rad/s (m, m/s for the cart); N·m or N (torque laws) or rad/s^2 (acceleration laws).
"""

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from sdn_drake.demonstrations import Demonstrations
from sdn_drake.diagrams.plant import build_loop, build_plant_loop, record_episodes
from sdn_drake.evaluation import best_mode_matching
from sdn_drake.laws import PidLawFamily, wrap_angle
from sdn_drake.linear_laws import LinearLawFamily
from sdn_drake.systems.sampled_system import SampledSystemController
from sdn_drake.systems.switched_teacher import SwitchedLawTeacher

PENDULUM_URL = "package://drake/examples/pendulum/Pendulum.urdf"
ARM_URL = "package://sdn_drake/two_link_arm.urdf"
ACROBOT_URL = "package://drake/examples/acrobot/Acrobot.urdf"


@dataclass
class HybridSystem:
    """A demonstrator of known structure.

    Attributes:
        name: short name.
        model: the plant's model file (URL or path).
        family: the law family the identification uses.
        laws: (K, num_learned) true packed parameters, one row per mode.
        switch: states (B, 2n) -> (B,) true mode (module-level function).
        action_noise: the demonstrator's noise standard deviation (family units).
        state_low, state_high: the box initial states [q, v] are drawn from.
        episode_steps: samples per episode.
    """

    name: str
    model: str
    family: PidLawFamily
    laws: np.ndarray
    switch: Callable
    action_noise: float
    state_low: list[float]
    state_high: list[float]
    episode_steps: int

    @property
    def num_modes(self) -> int:
        return len(self.laws)

    def teacher(self, noise: bool = True, seed: int = 0) -> SwitchedLawTeacher:
        """The demonstrator as a Drake LeafSystem (``noise=False``: the noise-free laws)."""
        return SwitchedLawTeacher(self.family, self.laws, self.switch,
                                  action_noise=self.action_noise if noise else 0.0, seed=seed)

    def loop(self, controller):
        """The closed loop of the plant with ``controller`` (a demonstrator, a learned one)."""
        return build_plant_loop(self.model, controller, self.family)

    def initial_states(self, count: int, seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        return rng.uniform(self.state_low, self.state_high, size=(count, len(self.state_low)))


@dataclass
class DrakeDemonstrator:
    """A Drake controller system on a plant system, with the linear family that expresses it.

    Attributes:
        name: short name.
        model: the plant's model file (the family's plant terms read it).
        family: the linear law family the identification uses.
        laws: (K, num_learned) the controller's weights in that family, one row per branch.
        make_plant: () -> the plant system the controller drives (state out, actuation in).
        make_controller: () -> (controller system, mode function of one state).
        state_low, state_high: the box demonstrations' initial states are drawn from.
        episode_steps: samples per demonstration episode.
        hanging: the state the closed-loop checks start near.
    """

    name: str
    model: str
    family: LinearLawFamily
    laws: np.ndarray
    make_plant: Callable
    make_controller: Callable
    state_low: list[float]
    state_high: list[float]
    episode_steps: int
    hanging: list[float]

    @property
    def num_modes(self) -> int:
        return len(self.laws)

    def teacher(self, noise: bool = True, seed: int = 0) -> SampledSystemController:
        """The controller sampled every ``family.dt`` (it has no noise: ``noise`` and
        ``seed`` are accepted for :class:`HybridSystem`'s signature)."""
        system, mode = self.make_controller()
        return SampledSystemController(system, self.family.dt, mode)

    def loop(self, controller):
        """The closed loop of the plant system with ``controller``."""
        plant = self.make_plant()
        state_port, actuation_port = plant_ports(plant)
        return build_loop(plant, controller, state_port, actuation_port)

    def initial_states(self, count: int, seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        return rng.uniform(self.state_low, self.state_high, size=(count, len(self.state_low)))

    def starts_near_hanging(self, count: int, seed: int, spread: float = 0.1) -> np.ndarray:
        """``count`` states within ``spread`` (rad, rad/s; m, m/s) of hanging at rest."""
        rng = np.random.default_rng(seed)
        return np.asarray(self.hanging) + rng.uniform(-spread, spread, (count, 4))


def plant_ports(plant):
    """(state output, actuation input) of a MultibodyPlant or of a plant with one of each."""
    if hasattr(plant, "get_actuation_input_port"):
        return plant.get_state_output_port(), plant.get_actuation_input_port()
    return plant.get_output_port(0), plant.get_input_port(0)


def demonstrations(system, num_samples: int = 10_000, seed: int = 0,
                   progress: str | None = None) -> Demonstrations:
    """``num_samples`` pairs (rounded up to whole episodes) of the (noisy, where it has noise)
    demonstrator from random initial states, recorded in Drake; ``teacher_mode`` holds the
    true modes."""
    episodes = math.ceil(num_samples / system.episode_steps)
    demos = record_episodes(system.loop(system.teacher(seed=seed)),
                            system.initial_states(episodes, seed), system.episode_steps,
                            progress, metadata={"system": system.name, "seed": seed})
    return demos.select(slice(0, num_samples))


# --------------------------------------------------------------------------- switches
def pendulum_gains_switch(states):
    """0 "brake" where |v| > 4 rad/s; else 1 "swing" where |wrap(q)| > 0.8 rad; else 2
    "hold"."""
    e, v = np.abs(wrap_angle(states[:, 0])), np.abs(states[:, 1])
    return np.where(v > 4.0, 0, np.where(e > 0.8, 1, 2))


def arm_gains_switch(states):
    """0 "far" where the shoulder is more than 0.5 rad from hanging, else 1 "near"."""
    return np.where(np.abs(states[:, 0]) > 0.5, 0, 1)


ARM_TOUR_RADIUS = 0.6     # rad, distance of the tour's goals from the centre


def arm_setpoints_switch(states):
    """0 where the shoulder is below -0.3 rad, 2 above 0.3 rad, else 1."""
    return np.where(states[:, 0] < -0.3, 0, np.where(states[:, 0] > 0.3, 2, 1))


def arm_tour_switch(states):
    """The quadrant of (q0, q1) about 0: mode k for angles in [-pi + k pi/2, -pi + (k+1) pi/2)."""
    angle = np.arctan2(states[:, 1], states[:, 0])
    return np.minimum(np.floor((angle + math.pi) / (math.pi / 2)).astype(int), 3)


def rotor_tour_switch(states):
    """The sector of the wrapped angle: mode k on [-pi + 2 pi k / 5, -pi + 2 pi (k+1) / 5)."""
    angle = wrap_angle(states[:, 0])
    return np.minimum(np.floor((angle + math.pi) / (2 * math.pi / 5)).astype(int), 4)


# --------------------------------------------------------------------------- systems
def pendulum_gains() -> HybridSystem:
    """Drake's pendulum (1 joint, q = 0 hanging), three PD laws about hanging with learned
    gains, |u| <= 4 N·m."""
    family = PidLawFamily(num_joints=1, learned=["kp", "kd", "log_noise"], wrap_error=True,
                          action_limit=4.0, dt=0.05)
    noise = 0.1
    laws = np.array([[-1.0, -0.5], [-2.5, -0.3], [-6.0, -1.0]])
    return HybridSystem("pendulum_gains", PENDULUM_URL, family,
                        np.c_[laws, np.full(3, math.log(noise))], pendulum_gains_switch, noise,
                        [-math.pi, -8.0], [math.pi, 8.0], 50)


def arm_gains() -> HybridSystem:
    """The two-link arm (torque), two PD laws about hanging with learned gains; the shoulder
    saturates at 6 N·m, the elbow is unlimited."""
    family = PidLawFamily(num_joints=2, learned=["kp", "kd", "log_noise"],
                          action_limits=[6.0, None], dt=0.05)
    noise = 0.2
    far = [-8.0, -4.0, -2.0, -1.0]
    near = [-25.0, -12.0, -5.0, -2.5]
    laws = np.c_[np.array([far, near]), np.full((2, 2), math.log(noise))]
    return HybridSystem("arm_gains", ARM_URL, family, laws, arm_gains_switch, noise,
                        [-1.2, -1.2, -2.0, -2.0], [1.2, 1.2, 2.0, 2.0], 100)


def arm_setpoints() -> HybridSystem:
    """The two-link arm (torque), three PD laws with different gains at different setpoints,
    chosen by the shoulder's angle; the shoulder saturates at 12 N·m, the elbow is unlimited.
    Short episodes (2 s) from a wide box keep every mode in the data (25-38 % each)."""
    family = PidLawFamily(num_joints=2, learned=["kp", "kd", "reference", "log_noise"],
                          action_limits=[12.0, None], dt=0.05)
    noise = 0.2
    gains = np.array([[-20.0, -6.0, -4.0, -1.5], [-30.0, -12.0, -6.0, -2.5],
                      [-15.0, -8.0, -3.0, -2.0]])
    setpoints = np.array([[-1.2, 0.5], [0.0, -0.4], [1.1, 0.6]])
    laws = np.c_[gains, setpoints, np.full((3, 2), math.log(noise))]
    return HybridSystem("arm_setpoints", ARM_URL, family, laws, arm_setpoints_switch, noise,
                        [-2.0, -1.2, -2.0, -2.0], [2.0, 1.2, 2.0, 2.0], 40)


def arm_tour() -> HybridSystem:
    """The two-link arm (acceleration, through inverse dynamics) touring four goals: in
    quadrant k the PD law pulls towards the goal in quadrant k + 1."""
    noise = 0.1
    family = PidLawFamily(num_joints=2, learned=["reference"],
                          fixed={"kp": [-4.0, -4.0], "kd": [-3.0, -3.0],
                                 "log_noise": [math.log(noise)] * 2}, dt=0.05,
                          actuation="acceleration")
    middles = -math.pi + math.pi / 4 + np.arange(4) * math.pi / 2
    nxt = np.roll(middles, -1)
    goals = ARM_TOUR_RADIUS * np.c_[np.cos(nxt), np.sin(nxt)]
    return HybridSystem("arm_tour", ARM_URL, family, goals, arm_tour_switch, noise,
                        [-1.0, -1.0, -1.0, -1.0], [1.0, 1.0, 1.0, 1.0], 100)


def rotor_tour() -> HybridSystem:
    """Drake's pendulum (acceleration, through inverse dynamics) driven round by five goals:
    in sector k the PD law pulls towards the middle of sector k + 1 (72 degrees on)."""
    noise = 0.05
    family = PidLawFamily(num_joints=1, learned=["reference"],
                          fixed={"kp": [-3.0], "kd": [-2.0], "log_noise": [math.log(noise)]},
                          wrap_error=True, dt=0.05, actuation="acceleration")
    width = 2 * math.pi / 5
    goals = wrap_angle(-math.pi + width * (np.arange(5) + 1.5))[:, None]
    return HybridSystem("rotor_tour", PENDULUM_URL, family, goals, rotor_tour_switch, noise,
                        [-math.pi, -3.0], [math.pi, 3.0], 50)


# --------------------------------------------------------------------------- underactuated
def _acrobot_lqr():
    """(K, S) of the LQR AcrobotSpongController computes: AcrobotPlant linearised at upright,
    Q = diag(10, 10, 1, 1), R = 1 (u = -K (x - x*))."""
    from pydrake.examples import AcrobotPlant
    from pydrake.systems.controllers import LinearQuadraticRegulator
    from pydrake.systems.primitives import Linearize
    plant = AcrobotPlant()
    context = plant.CreateDefaultContext()
    context.SetContinuousState([math.pi, 0.0, 0.0, 0.0])
    plant.get_input_port(0).FixValue(context, [0.0])
    linear = Linearize(plant, context)
    return LinearQuadraticRegulator(linear.A(), linear.B(), np.diag([10.0, 10.0, 1.0, 1.0]),
                                    np.eye(1))


_ACROBOT_S = None


def acrobot_spong_mode(state) -> int:
    """The branch AcrobotSpongController takes at ``state``: 1 (LQR balance) where
    (x - x*)' S (x - x*) < 1000 with theta1 wrapped to [0, 2 pi) and theta2 to [-pi, pi),
    else 0 (energy-shaping swing-up)."""
    global _ACROBOT_S
    if _ACROBOT_S is None:
        _ACROBOT_S = _acrobot_lqr()[1]
    x = np.asarray(state, dtype=float).copy()
    x[0] = x[0] % (2 * math.pi)
    x[1] = wrap_angle(x[1])
    e = x - np.array([math.pi, 0.0, 0.0, 0.0])
    return int(e @ _ACROBOT_S @ e < 1000.0)


def _spong_controller():
    from pydrake.examples import AcrobotSpongController
    return AcrobotSpongController(), acrobot_spong_mode


def _acrobot_plant():
    from pydrake.examples import AcrobotPlant
    return AcrobotPlant()


def acrobot_spong() -> DrakeDemonstrator:
    """Drake's ``AcrobotSpongController`` on ``AcrobotPlant`` (Drake's default parameters),
    sampled every 0.02 s. Its swing-up is ``u = (a2 C0 + y) / a3 + C1 - k_e (E - E_d) v1``
    with ``y = -k_p q1 - k_d v1`` (q1 not wrapped), its balance ``u = -K (x - x*)``; both
    saturate at 20 N·m. In the linear family: ``pfl:q1`` = -k_p, ``pfl:v1`` = -k_d,
    ``pfl_bias`` = 1, ``energy*v1`` = -k_e; ``e0..e3`` = -K."""
    from pydrake.examples import SpongControllerParams
    family = LinearLawFamily(
        num_joints=2, actuated_joints=[1], features=["e0", "e1", "e2", "e3", "energy*v1"],
        pfl_features=["q1", "v1"], reference=[math.pi, 0.0, 0.0, 0.0],
        wrap_joints=[True, True], action_limits=[20.0], dt=0.02, plant=ACROBOT_URL)
    params = SpongControllerParams()
    gain = _acrobot_lqr()[0][0]
    noise = math.log(family.min_noise)
    swing_up = [0.0, 0.0, 0.0, 0.0, -params.k_e(), -params.k_p(), -params.k_d(), 1.0, noise]
    balance = [*(-gain), 0.0, 0.0, 0.0, 0.0, noise]
    return DrakeDemonstrator("acrobot_spong", ACROBOT_URL, family,
                             np.array([swing_up, balance]), _acrobot_plant, _spong_controller,
                             [-math.pi, -math.pi, -2.0, -2.0], [math.pi, math.pi, 2.0, 2.0],
                             500, [0.0, 0.0, 0.0, 0.0])


def _cart_pole_controller():
    from sdn_drake.systems.cart_pole import CartPoleSwingUpBalance
    controller = CartPoleSwingUpBalance()
    return controller, controller.mode


def _cart_pole_plant():
    from sdn_drake.model_files import continuous_plant
    from sdn_drake.systems.cart_pole import CART_POLE_URL
    return continuous_plant(CART_POLE_URL)


def cart_pole() -> DrakeDemonstrator:
    """Drake's ``cart_pole.sdf`` with :class:`~sdn_drake.systems.cart_pole.
    CartPoleSwingUpBalance` (its default gains), sampled every 0.02 s: in the linear family
    ``pfl:q0`` = -k_p, ``pfl:v0`` = -k_d, ``pfl:energy_unactuated*v1*cos(q1)`` = k_e,
    ``pfl_bias`` = 1 (swing-up); ``e0..e3`` = -K (balance); |u| <= 100 N."""
    from sdn_drake.systems.cart_pole import CART_POLE_URL, CartPoleGains, CartPoleSwingUpBalance
    gains = CartPoleGains()
    family = LinearLawFamily(
        num_joints=2, actuated_joints=[0], features=["e0", "e1", "e2", "e3"],
        pfl_features=["q0", "v0", "energy_unactuated*v1*cos(q1)"],
        reference=[0.0, math.pi, 0.0, 0.0], wrap_joints=[False, True],
        action_limits=[gains.force_limit], dt=0.02, plant=CART_POLE_URL)
    noise = math.log(family.min_noise)
    gain = CartPoleSwingUpBalance(gains).K[0]
    swing_up = [0.0, 0.0, 0.0, 0.0, -gains.position_gain, -gains.velocity_gain,
                gains.energy_gain, 1.0, noise]
    balance = [*(-gain), 0.0, 0.0, 0.0, 0.0, noise]
    return DrakeDemonstrator("cart_pole", CART_POLE_URL, family, np.array([swing_up, balance]),
                             _cart_pole_plant, _cart_pole_controller,
                             [-1.0, -math.pi, -1.0, -2.0], [1.0, math.pi, 1.0, 2.0], 250,
                             [0.0, 0.0, 0.0, 0.0])


SYSTEMS = {f.__name__: f for f in (pendulum_gains, arm_gains, arm_setpoints, arm_tour,
                                   rotor_tour, acrobot_spong, cart_pole)}
"""Every test system's constructor by name."""


# --------------------------------------------------------------------------- scoring
def law_errors(system, policy, predicted_modes, true_modes) -> dict:
    """The identified laws against the true ones under the best mode matching (evaluation
    only). PID systems: the largest relative error of a learned gain (each joint, each matched
    mode) and the largest reference error (deg on revolute joints). Linear systems
    (:func:`weight_errors`): the largest relative error over the terms each true law uses. And
    the matching."""
    matching = best_mode_matching(predicted_modes, true_modes, policy.num_modes,
                                  system.num_modes)
    if isinstance(system.family, LinearLawFamily):
        errors = weight_errors(system, policy, matching)
        return {"gain_rel_error": max(e["relative"] for e in errors.values()),
                "reference_error_deg": None, "weights": errors,
                "matching": {str(k): int(v) for k, v in matching.items()}}
    gain_error, reference_error = 0.0, 0.0
    for learned, true in matching.items():
        p, t = policy.parameters(learned), system.family.unpack(system.laws[true])
        for name in ("kp", "kd", "ki"):
            if name in system.family.learned:
                relative = np.abs(p[name] - t[name]) / np.maximum(np.abs(t[name]), 1e-12)
                gain_error = max(gain_error, float(relative.max()))
        if "reference" in system.family.learned:
            error = p["reference"] - t["reference"]
            error = np.where(system.family.wrap_mask, wrap_angle(error), error)
            reference_error = max(reference_error, float(np.degrees(np.abs(error)).max()))
    return {"gain_rel_error": gain_error if any(n in system.family.learned
                                                for n in ("kp", "kd", "ki")) else None,
            "reference_error_deg": reference_error if "reference" in system.family.learned
            else None, "matching": {str(k): int(v) for k, v in matching.items()}}


GAIN_GROUP = "state feedback"


def weight_errors(system: DrakeDemonstrator, policy, matching: dict[int, int]) -> dict:
    """Per true mode matched by a learned one: each term the true law uses (a non-zero weight;
    the ``e<i>`` terms together as one gain, ``GAIN_GROUP``, by relative norm) with its
    learned and true weights and relative error, the largest of those (``relative``), and the
    largest learned weight of a term the true law does not use (``unused_max``)."""
    family = system.family
    state_terms = [t for t in family.features if t.startswith("e") and t[1:].isdigit()]
    rows = {}
    for learned, true in matching.items():
        p, t = policy.parameters(learned), family.unpack(system.laws[true])
        terms, unused = {}, 0.0
        gain_true = np.concatenate([t[name] for name in state_terms]) if state_terms else []
        if state_terms and np.linalg.norm(gain_true) > 0:
            gain = np.concatenate([p[name] for name in state_terms])
            terms[GAIN_GROUP] = {"learned": gain.tolist(), "true": gain_true.tolist(),
                                 "relative": float(np.linalg.norm(gain - gain_true)
                                                   / np.linalg.norm(gain_true))}
        for name in family.terms[:-1]:
            if name in state_terms and GAIN_GROUP in terms:
                continue
            if np.all(t[name] == 0):
                unused = max(unused, float(np.abs(p[name]).max()))
                continue
            terms[name] = {"learned": np.asarray(p[name]).tolist(), "true": t[name].tolist(),
                           "relative": float(np.max(np.abs(p[name] - t[name])
                                                    / np.abs(t[name])))}
        rows[str(true)] = {"learned_mode": int(learned), "terms": terms,
                           "relative": max(v["relative"] for v in terms.values()),
                           "unused_max": unused}
    return rows


def closed_loop_error(system, controller, initial_states, steps: int | None = None) -> dict:
    """Runs the noise-free demonstrator and ``controller`` (e.g. an SdnController) on the
    plant from the same initial states and compares the joint positions: RMS over each
    episode (deg; wrapped joints compared on the circle), and the share of samples where
    the controller's mode maps to the demonstrator's (not needed to match: reported)."""
    steps = system.episode_steps if steps is None else steps
    teacher = record_episodes(system.loop(system.teacher(noise=False)), initial_states, steps)
    learned = record_episodes(system.loop(controller), initial_states, steps)
    n = system.family.num_joints
    difference = learned.states[:, :n] - teacher.states[:, :n]
    difference = np.where(system.family.wrap_mask, wrap_angle(difference), difference)
    rms = np.array([np.sqrt(np.mean(np.degrees(difference[teacher.episode == e]) ** 2))
                    for e in np.unique(teacher.episode)])
    return {"episodes": len(rms), "steps": steps, "rms_deg_median": float(np.median(rms)),
            "rms_deg_max": float(rms.max()), "rms_deg_per_episode": rms.tolist()}


UPRIGHT_TOLERANCE = 0.05    # rad
HOLD_SECONDS = 2.0


def swing_up_successes(system: DrakeDemonstrator, make_controller: Callable, initial_states,
                       seconds: float = 20.0) -> list[bool]:
    """Whether ``make_controller()`` (a new sampled controller per episode) swings the plant up
    and balances it from each initial state: every wrapped joint within 0.05 rad of the
    family's reference (upright) over the last 2 s of a ``seconds`` episode."""
    steps = int(round(seconds / system.family.dt))
    hold = int(round(HOLD_SECONDS / system.family.dt))
    wrapped = np.flatnonzero(system.family.wrap_mask)
    upright = system.family.reference_state[wrapped]
    loop = system.loop(make_controller())
    episodes = record_episodes(loop, initial_states, steps)
    results = []
    for e in np.unique(episodes.episode):
        last = episodes.states[episodes.episode == e][-hold:, wrapped]
        results.append(bool(np.all(np.abs(wrap_angle(last - upright)) < UPRIGHT_TOLERANCE)))
    return results
