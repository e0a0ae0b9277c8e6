"""The suitcase scene: the PR2-style arm opens a suitcase's lid on the inspection table (Drake).

Scene: the arm of ``assets/pr2_style_arm.sdf`` (torso lift + 7 joints), the inspection table and
``assets/suitcase.sdf`` (a base welded to the table, a lid on a damped revolute hinge along the
base's back edge, a lip at the front) in one discrete ``MultibodyPlant`` with contact, and a
64x64 colour head camera. The lid angle is part of the plant state (logged, never fed to the
controller); the arm is driven as in the inspection task.

Choices (and why):

- **Contact model: hydroelastic** (``hydroelastic_with_fallback``), every collision shape a
  compliant-hydroelastic box. The contacts that matter are box faces on box faces (the tool's top
  under the lip, the tool sliding along the lid's lining, the tool against the table or the
  base's front): point contact gives one point per pair that jumps between the corners of
  face-face contact, hydroelastic gives a pressure patch and smooth, well-spread forces. Boxes
  need no tessellation hint. The fallback only matters for shapes without hydroelastic
  properties (none are registered).
- **Time step 1 ms, SAP ("lagged" discrete approximation):** Drake's default discrete solver for
  hydroelastic contact; it treats joint limits (the lid's closed and open stops, the arm's
  limits) and joint damping implicitly, so it is stable with the light wrist pressing on the
  1 kg lid at 1 kHz; 50 plant steps per 0.05 s control period keep the impulse of a contact
  onset small (measured: the oracle closed loop's final lid angles from 10 start postures are
  the same to 0.1 deg at 0.5 ms, at twice the cost).
- **Reflected inertia on the arm's joints** (``SuitcaseSpec.reflected_inertia``, set on both
  the simulated arm and the inverse-dynamics model): with computed torque, a joint's stiffness
  against a disturbance is kp times its inertia, and the PR2-style wrist joints have 0.0005 to
  0.03 kg m^2, so a few newtons on the tool spun the wrist roll by radians and the arm jammed
  under the lip. Geared arms like the PR2 have large reflected motor inertia; 0.5 to 1 kg m^2
  per joint makes the kp = 6 law stiff enough to lift the lid. Free-space motion is unchanged
  (inverse dynamics cancels the extra inertia).
- **Computed torque with an arm-only model:** a controller emits desired arm accelerations
  ``u`` (rad/s^2, m/s^2 for the torso); Drake's ``InverseDynamics`` turns them into arm torques
  ``tau = M(q) u + C(q, v) v - tau_g(q)``. It is built on a separate continuous arm-only plant,
  not on the scene's plant: on the scene's plant it would also compute a torque for the
  unactuated hinge (cancelling the lid's weight) and would need the lid's state. The scene's
  plant is discrete; inverse dynamics does not depend on the time step (it is
  ``CalcInverseDynamics`` at the current state), so this works unchanged with a discrete plant.
  Contact forces are unknown to it, as to a real computed-torque controller: a push on the tool
  shows up as an acceleration error. ``InverseDynamicsController`` would add its own PID on a
  reference state, which is what the learned law itself is, so it is not used.
- **Camera:** the inspection task's head camera (``diagrams.inspection.camera_config``: Drake's
  ``CameraConfig``, VTK, colour only, 64x64), aimed at the suitcase by the spec's
  ``camera_position``, ``camera_target`` and ``camera_fov_y``.
"""

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.geometry import (AddCompliantHydroelasticProperties, AddContactMaterial, Box,
                              CollisionFilterDeclaration, ProximityProperties)
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import (AddMultibodyPlant, AddMultibodyPlantSceneGraph,
                                     CoulombFriction, MultibodyPlant, MultibodyPlantConfig)
from pydrake.multibody.tree import RevoluteJoint
from pydrake.solvers import Solve
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import MatrixGain
from pydrake.systems.sensors import RgbdSensor
from tqdm import tqdm

from sdn_drake.demonstrations import Demonstrations
from sdn_drake.diagrams.assets import load_arm, parser_for
from sdn_drake.diagrams.episodes import EpisodeProbes, camera_image, output, run_episode
from sdn_drake.diagrams.inspection import (DEFAULT_INSPECTION, JOINT_NAMES, add_camera,
                                           camera_config)
from sdn_drake.laws import PidLawFamily
from sdn_drake.systems.learned import LawPolicyController
from sdn_drake.systems.kinesthetic import (DemonstrationNoise, KinestheticDemonstrator,
                                           sample_plan)

SUITCASE_URL = "package://sdn_drake/suitcase.sdf"
NUM_ARM = len(JOINT_NAMES)
LID_ANGLE = "lid_angle"
"""The name of the per-frame lid angle (rad) in a recording's ``extras``."""


@dataclass(frozen=True)
class ArmCollision:
    """A compliant-hydroelastic box registered on an arm link (the arm SDF has none).

    ``size`` (m) and ``centre`` (m, in the link frame) match the link's visual solid."""

    link: str
    size: tuple[float, float, float]
    centre: tuple[float, float, float]


@dataclass(frozen=True)
class SuitcaseSpec:
    """Every constant of the suitcase scene outside ``assets/suitcase.sdf`` (SI units: m, s,
    kg, rad, Pa; accelerations in rad/s^2, m/s^2 for the torso).

    The suitcase's own dimensions, masses, hinge limits and damping live in the SDF (its one
    source); :func:`suitcase_properties` reads them back from a loaded plant.
    """

    # plant and contact
    time_step: float = 1e-3                   # s, discrete plant step
    contact_model: str = "hydroelastic_with_fallback"
    discrete_contact_approximation: str = "lagged"
    hydroelastic_modulus: float = 5e6         # Pa, arm and table boxes
    hunt_crossley_dissipation: float = 5.0    # s/m
    friction: float = 0.3                     # Coulomb coefficient (static = dynamic)
    arm_collision: tuple[ArmCollision, ...] = (
        ArmCollision("r_wrist_roll_link", (0.18, 0.09, 0.04), (0.09, 0.0, 0.0)),
        ArmCollision("r_forearm_roll_link", (0.321, 0.1, 0.1), (0.16, 0.0, 0.0)),
    )
    # gear-motor reflected inertia of the arm's joints (kg m^2; kg for the torso), added to
    # the joint-space mass matrix of both the simulated arm and the inverse-dynamics model
    reflected_inertia: tuple[float, ...] = (0.0, 1.0, 1.0, 0.5, 0.5, 0.5, 0.5, 0.5)
    # scene placement (the inspection task's table)
    table_height: float = DEFAULT_INSPECTION.table_height
    table_centre: tuple[float, float] = DEFAULT_INSPECTION.table_centre
    table_size: tuple[float, float] = DEFAULT_INSPECTION.table_size
    table_thickness: float = 0.05
    suitcase_xy: tuple[float, float] = (0.75, -0.20)  # base's bottom centre on the table top
    # controller (the inspection family's law) and sampling
    kp: float = DEFAULT_INSPECTION.kp         # 1/s^2
    kd: float = DEFAULT_INSPECTION.kd         # 1/s
    control_period: float = DEFAULT_INSPECTION.control_period   # s, controller and camera
    # hand-picked tool targets, relative to the lip's underside frame (m, suitcase axes)
    via_pitch: float = 0.5                    # rad, the tool tipped up (a finger under the lip)
    open_pitch: float = 1.0                   # rad, the tool's tip-up at the open goal
    via_offset: tuple[float, float, float] = (-0.03, 0.0, -0.045)
    # the open goal: the tool point this far from the hinge (m, world axes), above the case
    open_offset: tuple[float, float, float] = (-0.10, 0.0, 0.36)
    lip_half_depth: float = 0.045             # m, half the lip's front-back size (SDF)
    start_retreat_x: tuple[float, float] = (0.08, 0.16)   # m, tool pulled back from the via
    start_retreat_y: float = 0.08                         # m, +- sideways
    start_retreat_z: tuple[float, float] = (0.0, 0.08)    # m, and down
    start_noise: float = 0.05                 # rad (m), joint noise on the start posture
    under_lip_noise: float = 0.03             # rad (m), joint noise on a rest under the lip
    ik_weights: tuple[float, ...] = (1.0, 1.0, 1.0, 10.0, 1.0, 10.0, 1.0, 10.0)  # rolls stay
    nominal_posture: tuple[float, ...] = (0.26, 0.0, 1.3, 0.0, -1.8, 0.0, 0.0, 0.0)
    opened_angle: float = math.radians(60.0)  # rad, the lid counts as open above this
    # camera
    image_size: int = 64
    camera_position: tuple[float, float, float] = (-0.25, -0.2, 1.75)
    camera_target: tuple[float, float, float] = (0.68, -0.2, 0.9)
    camera_fov_y: float = 0.75                # rad

    def __post_init__(self):
        if not self.time_step > 0:
            raise ValueError(f"SuitcaseSpec.time_step must be > 0 s, got {self.time_step}")
        steps = self.control_period / self.time_step
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise ValueError(f"SuitcaseSpec.control_period ({self.control_period} s) must be a "
                             f"whole number of time steps ({self.time_step} s)")
        if self.image_size < 8:
            raise ValueError(f"SuitcaseSpec.image_size must be >= 8 pixels, got "
                             f"{self.image_size}")

    def law_family(self) -> PidLawFamily:
        """Joint-space PD with known gains on the arm; the goal is learned per mode."""
        return PidLawFamily(num_joints=NUM_ARM, learned=("reference",),
                            fixed={"kp": (-self.kp,) * NUM_ARM, "kd": (-self.kd,) * NUM_ARM,
                                   "log_noise": (math.log(0.05),) * NUM_ARM},
                            wrap_error=False, action_limit=None, dt=self.control_period)

    def plant_config(self) -> MultibodyPlantConfig:
        # Live (not sampled) output ports: the state port then reports the state at t_k itself,
        # so a controller sampled at t_k sees exactly the state a recorder logs at t_k.
        return MultibodyPlantConfig(
            time_step=self.time_step, contact_model=self.contact_model,
            discrete_contact_approximation=self.discrete_contact_approximation,
            use_sampled_output_ports=False)


DEFAULT_SUITCASE = SuitcaseSpec()


def add_arm(plant: MultibodyPlant, spec: SuitcaseSpec = DEFAULT_SUITCASE):
    """Adds the PR2-style arm (welded to the world) with ``spec.reflected_inertia`` on its
    actuators (rotor inertia with gear ratio 1) to ``plant``; returns its model instance."""
    arm = load_arm(plant)
    for name, inertia in zip(JOINT_NAMES, spec.reflected_inertia, strict=True):
        actuator = plant.GetJointActuatorByName(name, arm)
        actuator.set_default_rotor_inertia(inertia)
        actuator.set_default_gear_ratio(1.0)
    return arm


def _proximity(spec: SuitcaseSpec) -> ProximityProperties:
    props = ProximityProperties()
    AddContactMaterial(dissipation=spec.hunt_crossley_dissipation,
                       friction=CoulombFriction(spec.friction, spec.friction), properties=props)
    AddCompliantHydroelasticProperties(resolution_hint=0.05,
                                       hydroelastic_modulus=spec.hydroelastic_modulus,
                                       properties=props)
    return props


def add_suitcase_scene(plant: MultibodyPlant, spec: SuitcaseSpec = DEFAULT_SUITCASE,
                       collision: bool = True):
    """Adds arm, table and suitcase to ``plant`` (not finalised); returns (arm, suitcase) model
    instances. With ``collision`` the arm's tool and forearm and the table get collision boxes;
    a plant without a SceneGraph gets no geometry at all."""
    arm = add_arm(plant, spec)
    suitcase = parser_for(plant).AddModels(url=SUITCASE_URL)[0]
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base", suitcase),
                     RigidTransform([*spec.suitcase_xy, spec.table_height]))
    if not plant.geometry_source_is_registered():   # a kinematics-only plant
        return arm, suitcase
    world = plant.world_body()
    cx, cy = spec.table_centre
    sx, sy = spec.table_size
    X_table = RigidTransform([cx, cy, spec.table_height - spec.table_thickness / 2])
    table = Box(sx, sy, spec.table_thickness)
    plant.RegisterVisualGeometry(world, X_table, table, "table_top", [0.55, 0.4, 0.25, 1.0])
    plant.RegisterVisualGeometry(world, RigidTransform([0.0, 0.0, -0.005]), Box(4.0, 4.0, 0.01),
                                 "floor", [0.85, 0.85, 0.85, 1.0])
    if collision:
        plant.RegisterCollisionGeometry(world, X_table, table, "table_top", _proximity(spec))
        for c in spec.arm_collision:
            body = plant.GetBodyByName(c.link, arm)
            plant.RegisterCollisionGeometry(body, RigidTransform(c.centre), Box(*c.size),
                                            f"{c.link}_collision", _proximity(spec))
    return arm, suitcase


def _filter_arm_self_collision(plant: MultibodyPlant, scene_graph, arm):
    bodies = [plant.get_body(i) for i in plant.GetBodyIndices(arm)]
    arm_geometries = plant.CollectRegisteredGeometries(bodies)
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(arm_geometries))


def lid_joint(plant: MultibodyPlant) -> RevoluteJoint:
    return plant.GetJointByName("lid_hinge")


@dataclass(frozen=True)
class SuitcaseProperties:
    """The suitcase's constants as loaded from its SDF (rad, N·m·s/rad, kg)."""

    lid_lower: float
    lid_upper: float
    hinge_damping: float
    lid_mass: float


def suitcase_properties(plant: MultibodyPlant) -> SuitcaseProperties:
    joint = lid_joint(plant)
    return SuitcaseProperties(float(joint.position_lower_limits()[0]),
                              float(joint.position_upper_limits()[0]),
                              float(joint.default_damping()),
                              float(plant.GetBodyByName("lid").default_mass()))


class SceneKinematics:
    """A continuous copy of the scene (same geometry, no camera) for kinematics and
    collision-aware inverse kinematics: tool and lip poses, goals, start postures."""

    def __init__(self, spec: SuitcaseSpec = DEFAULT_SUITCASE):
        self.spec = spec
        builder = DiagramBuilder()
        self.plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
        self.arm, self.suitcase = add_suitcase_scene(self.plant, spec)
        self.plant.Finalize()
        _filter_arm_self_collision(self.plant, scene_graph, self.arm)
        self.diagram = builder.Build()
        self.diagram_context = self.diagram.CreateDefaultContext()
        self.context = self.plant.GetMyMutableContextFromRoot(self.diagram_context)
        self.tool = self.plant.GetFrameByName("tool_frame", self.arm)
        self.lip = self.plant.GetFrameByName("lip_underside", self.suitcase)

    def penetrations(self, q_arm, lid_angle: float = 0.0) -> list[tuple[str, str, float]]:
        """Pairs of geometries (names) that overlap at ``q_arm`` and ``lid_angle``, with the
        depth (m)."""
        self.plant.SetPositions(self.context, self.arm, np.asarray(q_arm, float))
        self.plant.SetPositions(self.context, self.suitcase, [lid_angle])
        query = self.plant.get_geometry_query_input_port().Eval(self.context)
        inspector = query.inspector()
        return [(inspector.GetName(p.id_A), inspector.GetName(p.id_B), p.depth)
                for p in query.ComputePointPairPenetration()]

    def tool_position(self, q_arm) -> np.ndarray:
        """World position (m) of the tool point for arm positions ``q_arm`` (8,) or (T, 8)."""
        q = np.atleast_2d(np.asarray(q_arm, dtype=float))
        out = []
        for qi in q:
            self.plant.SetPositions(self.context, self.arm, qi)
            out.append(self.tool.CalcPoseInWorld(self.context).translation())
        return np.array(out) if np.ndim(q_arm) == 2 else out[0]

    def hinge_position(self) -> np.ndarray:
        """World position (m) of the lid hinge's axis, in the suitcase's middle plane."""
        joint = lid_joint(self.plant)
        return joint.frame_on_parent().CalcPoseInWorld(self.context).translation()

    def lip_position(self, lid_angle: float) -> np.ndarray:
        """World position (m) of the middle of the lip's underside at ``lid_angle`` (rad)."""
        self.plant.SetPositions(self.context, self.suitcase, [lid_angle])
        return self.lip.CalcPoseInWorld(self.context).translation()

    def solve_tool_target(self, target, q_nominal, pitch: float = 0.0, lid_angle: float = 0.0,
                          min_distance: float | None = 0.01, tolerance: float = 1e-3,
                          starts: int = 12, seed: int = 0) -> np.ndarray:
        """Arm positions (8) that put the tool point at ``target`` (m, world) with the tool
        pointing forward (world +x) and tipped up by ``pitch`` (rad; within 0.15 rad), its thin
        side vertical (the tool box is symmetric, so up or down), closest to ``q_nominal``
        (weighted by ``spec.ik_weights``);
        with ``min_distance`` (m) every
        arm collision box keeps that far from the scene at lid angle ``lid_angle`` (rad).
        Drake's InverseKinematics from ``starts`` starting points (``q_nominal`` and seeded
        perturbations of it)."""
        target = np.asarray(target, dtype=float)
        q_nominal = np.asarray(q_nominal, dtype=float)
        rng = np.random.default_rng(seed)
        lower, upper = self.plant.GetPositionLowerLimits(), self.plant.GetPositionUpperLimits()
        lid = lid_joint(self.plant).position_start()
        nominal = np.zeros(self.plant.num_positions())
        self.plant.SetPositionsInArray(self.arm, q_nominal, nominal)
        nominal[lid] = lid_angle
        weights = np.ones(self.plant.num_positions())
        self.plant.SetPositionsInArray(self.arm, np.array(self.spec.ik_weights), weights)
        best, best_cost = None, np.inf
        for i in range(starts):
            ik = InverseKinematics(self.plant, self.context)
            q = ik.q()
            ik.AddPositionConstraint(self.tool, np.zeros(3), self.plant.world_frame(),
                                     target - tolerance, target + tolerance)
            ik.AddAngleBetweenVectorsConstraint(self.tool, [1.0, 0.0, 0.0],
                                                self.plant.world_frame(),
                                                [math.cos(pitch), 0.0, math.sin(pitch)],
                                                0.0, 0.15)
            ik.AddAngleBetweenVectorsConstraint(self.tool, [0.0, 1.0, 0.0],
                                                self.plant.world_frame(), [0.0, 0.0, 1.0],
                                                math.pi / 2 - 0.05, math.pi / 2 + 0.05)
            if min_distance is not None:
                ik.AddMinimumDistanceLowerBoundConstraint(min_distance)
            prog = ik.get_mutable_prog()
            prog.AddBoundingBoxConstraint(lid_angle, lid_angle, q[lid])
            prog.AddQuadraticErrorCost(np.diag(weights), nominal, q)
            guess = nominal.copy()
            if i > 0:
                guess = np.clip(nominal + rng.normal(0.0, 0.5, len(nominal)), lower, upper)
                guess[lid] = lid_angle
            result = Solve(prog, guess)
            if result.is_success() and result.get_optimal_cost() < best_cost:
                best, best_cost = result.GetSolution(q), result.get_optimal_cost()
        if best is None:
            raise RuntimeError(f"no arm configuration puts the tool at {target.tolist()} m "
                               f"(lid at {lid_angle:.3f} rad, min distance {min_distance} m)")
        return self.plant.GetPositionsFromArray(self.arm, best)


@functools.lru_cache(maxsize=8)
def _goals_cached(spec: SuitcaseSpec) -> np.ndarray:
    kin = SceneKinematics(spec)
    nominal = np.array(spec.nominal_posture)
    via = kin.solve_tool_target(kin.lip_position(0.0) + spec.via_offset, nominal,
                                spec.via_pitch, min_distance=0.003)
    opened = kin.solve_tool_target(kin.hinge_position() + spec.open_offset, via,
                                   spec.open_pitch, math.radians(100.0))
    return np.array([via, opened])


def suitcase_goals(spec: SuitcaseSpec = DEFAULT_SUITCASE) -> np.ndarray:
    """(2, 8) hand-picked arm goals (Drake's InverseKinematics): row 0 the tool under the lip
    (the via point, ``spec.via_offset`` from the lip's underside, clear of the scene), row 1 the
    tool above the case, ``spec.open_offset`` from the hinge."""
    return _goals_cached(spec).copy()


def _sample_postures(count: int, seed: int, kin: SceneKinematics, propose, what: str):
    """(count, 8) postures drawn by ``propose(rng, lower, upper)`` (a posture, or None for a
    rejected draw) with ``np.random.default_rng(seed)``, at most 100 draws per posture."""
    if count < 0:
        raise ValueError(f"count must be >= 0, got {count}")
    rng = np.random.default_rng(seed)
    lower = kin.plant.GetPositionLowerLimits()[:NUM_ARM]
    upper = kin.plant.GetPositionUpperLimits()[:NUM_ARM]
    out = []
    for _ in range(100 * max(count, 1)):
        if len(out) == count:
            break
        q = propose(rng, lower, upper)
        if q is not None:
            out.append(q)
    if len(out) < count:
        raise RuntimeError(f"found only {len(out)} of {count} collision-free {what}")
    return np.array(out).reshape(count, NUM_ARM)


def sample_start_postures(count: int, seed: int, spec: SuitcaseSpec = DEFAULT_SUITCASE,
                          kinematics: SceneKinematics | None = None) -> np.ndarray:
    """(count, 8) collision-free start postures in front of the closed suitcase.

    Each is the arm posture that pulls the tool back from the via point by a random
    ``spec.start_retreat`` (m) plus Gaussian joint noise ``spec.start_noise`` (rad, m), kept
    when no arm box touches the scene and the tool is in front of the lip."""
    kin = kinematics or SceneKinematics(spec)
    via = suitcase_goals(spec)[0]
    via_tool = kin.tool_position(via)
    lip_front = kin.lip_position(0.0)[0] - spec.lip_half_depth

    def propose(rng, lower, upper):
        back = np.array([-rng.uniform(*spec.start_retreat_x), rng.uniform(-1, 1) *
                         spec.start_retreat_y, -rng.uniform(*spec.start_retreat_z)])
        try:
            q = kin.solve_tool_target(via_tool + back, via, spec.via_pitch, starts=1,
                                      min_distance=0.01)
        except RuntimeError:
            return None
        q = np.clip(q + rng.normal(0.0, spec.start_noise, NUM_ARM), lower, upper)
        if kin.penetrations(q) or kin.tool_position(q)[0] > lip_front - 0.01:
            return None
        return q

    return _sample_postures(count, seed, kin, propose, "start postures")


def sample_under_lip_postures(count: int, seed: int, spec: SuitcaseSpec = DEFAULT_SUITCASE,
                              kinematics: SceneKinematics | None = None) -> np.ndarray:
    """(count, 8) collision-free arm postures with the tool under the closed lid's lip: the
    via point plus Gaussian joint noise ``spec.under_lip_noise`` (rad, m), kept when no arm box
    touches the scene. A person who places the tool under the lip and lifts from there starts
    a demonstration at one of these. Nothing bounds the noise: a posture farther from the via
    point than the episode's switch distance is first pulled towards it."""
    kin = kinematics or SceneKinematics(spec)
    via = suitcase_goals(spec)[0]

    def propose(rng, lower, upper):
        q = np.clip(via + rng.normal(0.0, spec.under_lip_noise, NUM_ARM), lower, upper)
        return None if kin.penetrations(q) else q

    return _sample_postures(count, seed, kin, propose, "postures under the lip")


@dataclass
class SuitcaseDiagram:
    """Handles of a built suitcase diagram."""

    diagram: object
    plant: MultibodyPlant
    scene_graph: object
    controller: object
    camera: RgbdSensor | None
    arm: object                      # ModelInstanceIndex
    suitcase: object                 # ModelInstanceIndex
    lid_joint: RevoluteJoint
    inverse_dynamics: InverseDynamics
    control_plant: MultibodyPlant    # the arm-only model of inverse_dynamics (kept alive here)
    spec: SuitcaseSpec = field(default=DEFAULT_SUITCASE)


def build_suitcase_diagram(controller, spec: SuitcaseSpec = DEFAULT_SUITCASE,
                           render: bool = True) -> SuitcaseDiagram:
    """Arm + table + suitcase (+ head camera) in closed loop with ``controller``.

    ``controller`` is a System with an input port ``state`` (the arm's [q, v], 16; the lid's
    state is not fed to it), optionally an input port ``image`` (connected to the camera's colour
    image, an ImageRgba8U), and an output port ``action``: desired arm accelerations (8; rad/s^2,
    m/s^2 for the torso). An arm-only InverseDynamics turns the action into arm torques.
    """
    for name, kind in (("state", "input"), ("action", "output")):
        has = controller.HasInputPort(name) if kind == "input" else \
            controller.HasOutputPort(name)
        if not has:
            raise ValueError(f"controller {controller.get_name()!r} needs an {kind} port "
                             f"{name!r}")
    if controller.HasInputPort("image") and not render:
        raise ValueError("an image-input controller needs render=True")
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(spec.plant_config(), builder)
    arm, suitcase = add_suitcase_scene(plant, spec)
    plant.Finalize()
    _filter_arm_self_collision(plant, scene_graph, arm)

    control_plant = MultibodyPlant(0.0)
    add_arm(control_plant, spec)
    control_plant.Finalize()
    inverse_dynamics = builder.AddNamedSystem("inverse_dynamics", InverseDynamics(
        control_plant, InverseDynamics.InverseDynamicsMode.kInverseDynamics))
    # arm torques (8) -> the plant's generalised forces (arm joints and the free hinge)
    selector = np.zeros((plant.num_velocities(), NUM_ARM))
    for i in range(NUM_ARM):
        column, full = np.zeros(NUM_ARM), np.zeros(plant.num_velocities())
        column[i] = 1.0
        plant.SetVelocitiesInArray(arm, column, full)
        selector[:, i] = full
    to_plant = builder.AddNamedSystem("arm_torques_to_plant", MatrixGain(selector))

    builder.AddSystem(controller)
    arm_state = plant.get_state_output_port(arm)
    builder.Connect(arm_state, controller.GetInputPort("state"))
    builder.Connect(arm_state, inverse_dynamics.get_input_port_estimated_state())
    builder.Connect(controller.GetOutputPort("action"),
                    inverse_dynamics.get_input_port_desired_acceleration())
    builder.Connect(inverse_dynamics.get_output_port_generalized_force(),
                    to_plant.get_input_port())
    builder.Connect(to_plant.get_output_port(), plant.get_applied_generalized_force_input_port())

    camera = None
    if render:
        camera = add_camera(builder, scene_graph, camera_config(spec))
        if controller.HasInputPort("image"):
            builder.Connect(camera.color_image_output_port(), controller.GetInputPort("image"))
    return SuitcaseDiagram(builder.Build(), plant, scene_graph, controller, camera, arm,
                           suitcase, lid_joint(plant), inverse_dynamics, control_plant, spec)


def lid_angles_per_episode(demos: Demonstrations, which: str = "final") -> np.ndarray:
    """(E,) the ``"final"`` (last recorded) or ``"max"`` lid angle (rad) of each episode of a
    suitcase recording, in episode order."""
    if LID_ANGLE not in demos.extras:
        raise ValueError(f"these demonstrations have no extras[{LID_ANGLE!r}]: not a suitcase "
                         "recording")
    if which not in ("final", "max"):
        raise ValueError(f"which must be 'final' or 'max', got {which!r}")
    lid = demos.extras[LID_ANGLE]
    pick = (lambda a: a[-1]) if which == "final" else np.max
    return np.array([pick(lid[demos.episode == e]) for e in np.unique(demos.episode)])


class SuitcaseRunner:
    """Runs episodes of a built suitcase diagram and records them (one Simulator, reused).

    ``phase_port`` is the controller's output port recorded as ``teacher_mode`` (``phase`` for
    the demonstrator: 0 moving under the lip, 1 opening; ``mode`` for a switching controller)."""

    def __init__(self, handles: SuitcaseDiagram, phase_port: str):
        if not handles.controller.HasOutputPort(phase_port):
            raise ValueError(f"controller {handles.controller.get_name()!r} has no output port "
                             f"{phase_port!r}")
        self.handles = handles
        self.simulator = Simulator(handles.diagram)
        self.context = self.simulator.get_mutable_context()
        self.plant_context = handles.plant.GetMyMutableContextFromRoot(self.context)
        self.controller_context = handles.controller.GetMyMutableContextFromRoot(self.context)
        self._action = output(handles.controller, "action", self.context)
        self._phase = output(handles.controller, phase_port, self.context)

    def reset(self, q_arm, lid_angle: float = 0.0):
        """Default context at t = 0, the arm at rest at ``q_arm`` and the lid at
        ``lid_angle`` (rad), also at rest. Call before setting per-episode parameters."""
        q_arm = np.asarray(q_arm, dtype=float)
        if q_arm.shape != (NUM_ARM,):
            raise ValueError(f"q_arm must have shape ({NUM_ARM},), got {q_arm.shape}")
        self.context.SetTime(0.0)
        self.handles.diagram.SetDefaultContext(self.context)
        self.handles.plant.SetPositions(self.plant_context, self.handles.arm, q_arm)
        self.handles.plant.SetPositions(self.plant_context, self.handles.suitcase, [lid_angle])

    def run(self, num_frames: int, episode: int = 0, record_images: bool = True,
            ) -> Demonstrations:
        """Simulates ``num_frames`` control periods from the state set by :meth:`reset`.

        Returns one episode of Demonstrations: row k is the arm state [q, v] (rad, rad/s; m,
        m/s for the torso) and image at t_k and the action (desired accelerations, rad/s^2)
        the controller computed from them and applied over [t_k, t_k+1); ``teacher_mode`` is
        the ``phase_port`` output (evaluation only); ``extras["lid_angle"]`` the lid angle
        (rad, never fed to the controller); ``metadata`` the wall time spent simulating
        (``sim_seconds``) and rendering (``render_seconds``).
        """
        h = self.handles
        period = h.spec.control_period
        probes = EpisodeProbes(
            state=lambda: h.plant.GetPositionsAndVelocities(self.plant_context, h.arm),
            action=self._action, mode=self._phase,
            image=camera_image(h.camera, self.context)
            if record_images and h.camera is not None else None,
            extras={LID_ANGLE: lambda: h.plant.GetPositions(self.plant_context, h.suitcase)[0]})
        sampled = run_episode(self.simulator, probes, period, num_frames)
        return Demonstrations(sampled.states, sampled.actions, np.arange(num_frames) * period,
                              np.full(num_frames, episode), teacher_mode=sampled.modes,
                              images=sampled.images,
                              metadata={"sim_seconds": sampled.sim_seconds,
                                        "render_seconds": sampled.render_seconds},
                              extras=sampled.extras)


def concatenate(recordings: list[Demonstrations]) -> Demonstrations:
    """One recording of several episodes, with their simulation and render times summed."""
    joined = Demonstrations.concatenate(recordings)
    for key in ("sim_seconds", "render_seconds"):
        joined.metadata[key] = sum(r.metadata[key] for r in recordings)
    return joined


ACTION_SOURCES = ("motion", "command")


def motion_actions(demos: Demonstrations) -> Demonstrations:
    """The demonstrations with each row's action replaced by the arm's acceleration over
    [t_k, t_k+1), ``(v_k+1 - v_k) / dt`` (rad/s^2, m/s^2 for the torso), what a kinesthetic
    recording measures; each episode's last row (with no next velocity) is dropped."""
    keep = np.r_[demos.episode[1:] == demos.episode[:-1], False]
    dt = np.diff(demos.time)
    n = demos.num_joints
    acceleration = np.zeros_like(demos.actions)
    acceleration[:-1] = (demos.states[1:, n:] - demos.states[:-1, n:]) / np.where(
        keep[:-1], dt, 1.0)[:, None]
    out = demos.select(keep)
    out.actions = acceleration[keep]
    return out


def record_demonstrations(count: int, seed: int = 0, spec: SuitcaseSpec = DEFAULT_SUITCASE,
                          noise: DemonstrationNoise = DemonstrationNoise(),
                          render: bool = True, action_source: str = "motion",
                          progress: str | None = None, starts=None,
                          lid_angles=None) -> Demonstrations:
    """``count`` kinesthetic suitcase openings (see :mod:`sdn_drake.systems.kinesthetic`) from
    seeded start postures (:func:`sample_start_postures`), or from the arm postures ``starts``
    (count, 8) where given, with the lid at ``lid_angles`` (count,) rad (default closed), arm
    and lid at rest; each ``noise.episode_time`` s
    long, simulated with contact and recorded at the control period. The guiding hand's
    stiffness and damping vary per episode around the law's ``spec.kp`` and ``spec.kd``.

    ``action_source`` says what a row's action is: ``"motion"`` (default) the arm's measured
    acceleration over the period (:func:`motion_actions`: a person guiding the arm leaves a
    record of the motion, not of the hand's forces); ``"command"`` the guiding hand's desired
    acceleration, which under contact holds the hand's push against the lid (the lid's weight
    on the tool is not in the computed torque, so the arm accelerates less than commanded).
    ``teacher_mode`` is the demonstrator's phase (0 moving under the
    lip, 1 opening), ``extras["lid_angle"]`` the lid angle (rad); both evaluation only.
    """
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    if action_source not in ACTION_SOURCES:
        raise ValueError(f"action_source must be one of {ACTION_SOURCES}, got "
                         f"{action_source!r}")
    rng = np.random.default_rng(seed)
    if starts is None:
        starts = sample_start_postures(count, seed, spec)
    starts = np.asarray(starts, dtype=float)
    if starts.shape != (count, NUM_ARM):
        raise ValueError(f"starts must have shape ({count}, {NUM_ARM}), got {starts.shape}")
    lid_angles = np.zeros(count) if lid_angles is None else np.asarray(lid_angles, dtype=float)
    if lid_angles.shape != (count,):
        raise ValueError(f"lid_angles must have shape ({count},), got {lid_angles.shape}")
    goals = suitcase_goals(spec)
    demonstrator = KinestheticDemonstrator(NUM_ARM, spec.control_period)
    runner = SuitcaseRunner(build_suitcase_diagram(demonstrator, spec, render), "phase")
    episodes = []
    extra_frame = action_source == "motion"
    frames = int(math.ceil(noise.episode_time / spec.control_period))
    for e in tqdm(range(count), desc=progress, disable=progress is None, leave=False):
        plan = sample_plan(starts[e], goals, rng, spec.kp, spec.kd, noise)
        runner.reset(starts[e], lid_angles[e])
        demonstrator.set_plan(runner.controller_context, plan)
        episodes.append(runner.run(frames + extra_frame, episode=e, record_images=render))
    demos = concatenate(episodes)
    if extra_frame:
        demos = motion_actions(demos)
    demos.metadata.update({"action_source": action_source, "seed": seed, "count": count,
                           "hand_picked_goals": goals.tolist()})
    return demos


def run_closed_loop(controller, starts, duration: float, spec: SuitcaseSpec = DEFAULT_SUITCASE,
                    render: bool = False, progress: str | None = None) -> Demonstrations:
    """Runs ``controller`` (ports as :func:`build_suitcase_diagram`, plus a ``mode`` output)
    for ``duration`` s from each start posture in ``starts`` (E, 8), the lid closed. A
    controller that draws its mode (``LawPolicyController(switch="sample")``) draws on stream
    e in episode e, so that the episodes' draws are independent."""
    starts = np.atleast_2d(np.asarray(starts, dtype=float))
    runner = SuitcaseRunner(build_suitcase_diagram(controller, spec, render), "mode")
    frames = int(round(duration / spec.control_period))
    episodes = []
    for e in tqdm(range(len(starts)), desc=progress, disable=progress is None, leave=False):
        runner.reset(starts[e])
        if isinstance(controller, LawPolicyController):
            controller.set_draw_stream(runner.controller_context, e)
        episodes.append(runner.run(frames, episode=e, record_images=render))
    return concatenate(episodes)
