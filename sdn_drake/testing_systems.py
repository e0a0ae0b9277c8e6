"""Hybrid PID demonstrators of known structure on Drake plants, for tests and benchmarks.

Each :class:`HybridSystem` is a plant model file, a law family, the true laws (one row of packed
parameters per mode) and a state-based switch. :func:`demonstrations` records a demonstrator in
Drake (``LogVectorOutput`` logs read by :func:`~sdn_drake.demonstrations.from_drake_logs`), so
that the identification is tested end to end on the same path a user's log takes.

=================  ======  ==========  ==================================  =====  ============
system             joints  actuation   learned                             modes  saturation
=================  ======  ==========  ==================================  =====  ============
``pendulum_gains``  1      torque      kp, kd, noise (wrapped error)        3     the joint
``arm_gains``       2      torque      kp, kd, noise                        2     shoulder only
``arm_tour``        2      accel.      references (gains fixed): a tour     4     none
``rotor_tour``      1      accel.      references (gains fixed, wrapped)    5     none
=================  ======  ==========  ==================================  =====  ============

In both tours every mode's reference lies outside the region where the mode is active (in the
next region): the demonstrator hands over before it arrives, so the arm keeps circulating.
Units: rad, rad/s; N·m (torque laws) or rad/s^2 (acceleration laws).
"""

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from sdn_drake.demonstrations import Demonstrations
from sdn_drake.diagrams.plant import build_plant_loop, record_episodes
from sdn_drake.evaluation import best_mode_matching
from sdn_drake.laws import PidLawFamily, wrap_angle
from sdn_drake.systems.switched_teacher import SwitchedLawTeacher

PENDULUM_URL = "package://drake/examples/pendulum/Pendulum.urdf"
ARM_URL = "package://sdn_drake/two_link_arm.urdf"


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

    def initial_states(self, count: int, seed: int) -> np.ndarray:
        rng = np.random.default_rng(seed)
        return rng.uniform(self.state_low, self.state_high, size=(count, len(self.state_low)))


def demonstrations(system: HybridSystem, num_samples: int = 10_000, seed: int = 0,
                   progress: str | None = None) -> Demonstrations:
    """``num_samples`` pairs (rounded up to whole episodes) of the noisy demonstrator from
    random initial states, recorded in Drake; ``teacher_mode`` holds the true modes."""
    episodes = math.ceil(num_samples / system.episode_steps)
    loop = build_plant_loop(system.model, system.teacher(seed=seed), system.family)
    demos = record_episodes(loop, system.initial_states(episodes, seed), system.episode_steps,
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


SYSTEMS = {f.__name__: f for f in (pendulum_gains, arm_gains, arm_tour, rotor_tour)}
"""Every test system's constructor by name."""


# --------------------------------------------------------------------------- scoring
def law_errors(system: HybridSystem, policy, predicted_modes, true_modes) -> dict:
    """The identified laws against the true ones under the best mode matching (evaluation
    only): the largest relative error of a learned gain (each joint, each matched mode), the
    largest reference error (deg on revolute joints), and the matching."""
    matching = best_mode_matching(predicted_modes, true_modes, policy.num_modes,
                                  system.num_modes)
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


def closed_loop_error(system: HybridSystem, controller, initial_states,
                      steps: int | None = None) -> dict:
    """Runs the noise-free demonstrator and ``controller`` (e.g. an SdnController) on the
    plant from the same initial states and compares the joint positions: RMS over each
    episode (deg; wrapped joints compared on the circle), and the share of samples where
    the controller's mode maps to the demonstrator's (not needed to match: reported)."""
    steps = system.episode_steps if steps is None else steps
    teacher = record_episodes(build_plant_loop(system.model, system.teacher(noise=False),
                                               system.family), initial_states, steps)
    learned = record_episodes(build_plant_loop(system.model, controller, system.family),
                              initial_states, steps)
    n = system.family.num_joints
    difference = learned.states[:, :n] - teacher.states[:, :n]
    difference = np.where(system.family.wrap_mask, wrap_angle(difference), difference)
    rms = np.array([np.sqrt(np.mean(np.degrees(difference[teacher.episode == e]) ** 2))
                    for e in np.unique(teacher.episode)])
    return {"episodes": len(rms), "steps": steps, "rms_deg_median": float(np.median(rms)),
            "rms_deg_max": float(rms.max()), "rms_deg_per_episode": rms.tolist()}
