"""The inspection scene: a PR2-style arm, a table with components, a head camera (Drake, VTK).

The arm (``assets/pr2_style_arm.sdf``: torso lift + 7 arm joints) is driven by computed torque:
a controller emits a desired joint acceleration ``u`` (rad/s^2, m/s^2 for the torso), Drake's
``InverseDynamics`` turns it into generalised forces. Every mode's law is the joint-space PD
``u = -kp (q - goal) - kd v`` with known gains, so only the goal (the reference point) is unknown,
as in the paper's section 4.2. The goals are found with Drake's ``InverseKinematics``: the tool
0.12 m above each component, pointing down.
"""

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.schema import Transform
from pydrake.geometry import Box, Cylinder, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.solvers import Solve
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder
from pydrake.lcm import DrakeLcm
from pydrake.systems.lcm import LcmBuses
from pydrake.systems.sensors import ApplyCameraConfig, CameraConfig, CameraInfo, RgbdSensor

from sdn_drake.demonstrations import Demonstrations
from sdn_drake.diagrams.assets import load_arm
from sdn_drake.diagrams.episodes import EpisodeProbes, camera_image, output, run_episode
from sdn_drake.laws import PidLawFamily

JOINT_NAMES = ("torso_lift_joint", "r_shoulder_pan_joint", "r_shoulder_lift_joint",
               "r_upper_arm_roll_joint", "r_elbow_flex_joint", "r_forearm_roll_joint",
               "r_wrist_flex_joint", "r_wrist_roll_joint")
RENDERER = "vtk"


@dataclass(frozen=True)
class Component:
    name: str
    xy: tuple[float, float]          # m, on the table top
    shape: str                       # box | cylinder | sphere
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class InspectionSpec:
    """The scene, the controller and the tour (SI units; accelerations in rad/s^2)."""

    table_height: float = 0.62
    table_centre: tuple[float, float] = (0.62, -0.32)
    table_size: tuple[float, float] = (0.62, 1.1)
    components: tuple[Component, ...] = (
        Component("red box", (0.72, 0.05), "box", (0.9, 0.1, 0.1, 1)),
        Component("green cylinder", (0.78, -0.22), "cylinder", (0.1, 0.8, 0.2, 1)),
        Component("blue sphere", (0.68, -0.50), "sphere", (0.15, 0.3, 0.95, 1)),
        Component("yellow box", (0.50, -0.72), "box", (0.95, 0.85, 0.1, 1)),
        Component("magenta cylinder", (0.50, -0.30), "cylinder", (0.9, 0.2, 0.85, 1)),
    )
    hover_height: float = 0.12       # m, tool above a component at its goal
    kp: float = 6.0                  # 1/s^2   (natural frequency 2.45 rad/s)
    kd: float = 4.9                  # 1/s     (critically damped: 2 sqrt(kp))
    control_period: float = 0.05     # s, controller and camera rate
    reached_tolerance: float = 0.035  # max |q - goal| (rad or m) at which a goal counts reached
    tours: int = 10
    image_size: int = 64
    camera_position: tuple[float, float, float] = (-0.25, -0.2, 1.75)
    camera_target: tuple[float, float, float] = (0.55, -0.3, 0.7)
    camera_fov_y: float = 0.9        # rad

    @property
    def num_goals(self) -> int:
        return len(self.components)

    def law_family(self) -> PidLawFamily:
        """Joint-space PD with known gains on desired accelerations (through InverseDynamics);
        the goal (reference) is learned per mode."""
        n = len(JOINT_NAMES)
        return PidLawFamily(num_joints=n, learned=("reference",),
                            fixed={"kp": (-self.kp,) * n, "kd": (-self.kd,) * n,
                                   "log_noise": (math.log(0.05),) * n},
                            wrap_error=False, action_limit=None, dt=self.control_period,
                            actuation="acceleration")


DEFAULT_INSPECTION = InspectionSpec()

# The simulator's default Runge-Kutta 3 integrator, with error control tightened to this.
# (Drake's ApplySimulatorConfig would start its integrator from another initial step, 0.01 s
# instead of 1e-4 s; the demonstrations then move by ~1e-8, and the FC baseline's reward, which
# is sensitive to them, from -0.802 to -0.828. The pipelines keep their numbers.)
INSPECTION_ACCURACY = 1e-5


@functools.lru_cache(maxsize=8)
def _goals_cached(spec: InspectionSpec) -> np.ndarray:
    plant = MultibodyPlant(0.0)
    load_arm(plant)
    plant.Finalize()
    tool = plant.GetFrameByName("tool_frame")
    q_nominal = np.array([0.15, -0.4, 0.6, -0.5, -1.0, 0.0, -0.6, 0.0])
    goals = []
    for component in spec.components:
        ik = InverseKinematics(plant)
        target = np.array([*component.xy, spec.table_height + spec.hover_height])
        ik.AddPositionConstraint(tool, np.zeros(3), plant.world_frame(), target - 1e-3,
                                 target + 1e-3)
        ik.AddAngleBetweenVectorsConstraint(tool, [1.0, 0.0, 0.0], plant.world_frame(),
                                            [0.0, 0.0, -1.0], 0.0, 0.25)
        prog = ik.get_mutable_prog()
        prog.AddQuadraticErrorCost(np.eye(plant.num_positions()), q_nominal, ik.q())
        result = Solve(prog, q_nominal)
        if not result.is_success():
            raise RuntimeError(f"no goal configuration reaches the {component.name}")
        goals.append(result.GetSolution(ik.q()))
    return np.array(goals)


def inspection_goals(spec: InspectionSpec = DEFAULT_INSPECTION) -> np.ndarray:
    """(K, 8) goal configurations, one per component, by Drake's InverseKinematics."""
    return _goals_cached(spec).copy()


def camera_pose(spec: InspectionSpec) -> RigidTransform:
    """X_WC, the head camera's pose in the world (Drake camera frame: +z forward, towards the
    target; +x right; +y down)."""
    eye, target = np.array(spec.camera_position), np.array(spec.camera_target)
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return RigidTransform(RotationMatrix(np.column_stack([right, down, forward])), eye)


def camera_config(spec: InspectionSpec) -> CameraConfig:
    """The head camera as Drake's CameraConfig: colour only, VTK, posed at the spec's eye."""
    return CameraConfig(width=spec.image_size, height=spec.image_size,
                        focal=CameraConfig.FovDegrees(y=math.degrees(spec.camera_fov_y)),
                        clipping_near=0.05, clipping_far=10.0, z_near=0.05, z_far=10.0,
                        X_PB=Transform(camera_pose(spec)), renderer_name=RENDERER,
                        renderer_class="RenderEngineVtk", rgb=True, depth=False,
                        name="head_camera")


def camera_info(spec: InspectionSpec) -> CameraInfo:
    """The head camera's intrinsics."""
    return camera_config(spec).MakeCameras()[0].core().intrinsics()


def add_camera(builder: DiagramBuilder, scene_graph, config: CameraConfig) -> RgbdSensor:
    """The RgbdSensor that Drake's ``ApplyCameraConfig`` builds from ``config`` (rendering with
    VTK, added to ``scene_graph`` where missing), with LCM opted out: a bus on the null URL, so
    that no image publisher is added (the pipelines read frames in-process). The builder must
    hold the MultibodyPlant named "plant". It renders exactly the frames of a sensor built by
    hand from ``config.MakeCameras()`` (checked on the inspection tour)."""
    ApplyCameraConfig(config, builder, plant=builder.GetSubsystemByName("plant"),
                      scene_graph=scene_graph, lcm=DrakeLcm(LcmBuses.kLcmUrlMemqNull))
    camera = builder.GetSubsystemByName(f"rgbd_sensor_{config.name}")
    camera.set_name(config.name)        # the name the sensor had before (``head_camera``)
    return camera


def project_to_image(points_world, spec: InspectionSpec = DEFAULT_INSPECTION) -> np.ndarray:
    """Pixel coordinates (u right, v down) of world points (..., 3) in the head camera."""
    X_CW = camera_pose(spec).inverse()
    info = camera_info(spec)
    p = np.asarray(points_world, dtype=float)
    pc = (X_CW.rotation().matrix() @ p.reshape(-1, 3).T).T + X_CW.translation()
    u = info.focal_x() * pc[:, 0] / pc[:, 2] + info.center_x()
    v = info.focal_y() * pc[:, 1] / pc[:, 2] + info.center_y()
    return np.stack([u, v], 1).reshape(p.shape[:-1] + (2,))


class ToolKinematics:
    """Forward kinematics of the tool point (world frame, m) for joint configurations."""

    def __init__(self):
        self.plant = MultibodyPlant(0.0)
        load_arm(self.plant)
        self.plant.Finalize()
        self._context = self.plant.CreateDefaultContext()
        self._tool = self.plant.GetFrameByName("tool_frame")

    def __call__(self, q) -> np.ndarray:
        q = np.atleast_2d(np.asarray(q, dtype=float))
        out = []
        for qi in q:
            self.plant.SetPositions(self._context, qi)
            out.append(self.plant.CalcRelativeTransform(self._context, self.plant.world_frame(),
                                                        self._tool).translation())
        return np.array(out)


def add_arm_and_table(builder: DiagramBuilder, spec: InspectionSpec = DEFAULT_INSPECTION):
    """A finalised continuous-time plant of the arm, the table and its components (visual
    geometry only) in ``builder``; returns (plant, scene_graph). The closed loop and the
    Meshcat replay build their scene with it."""
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.0)
    load_arm(plant)
    world = plant.world_body()
    cx, cy = spec.table_centre
    sx, sy = spec.table_size
    plant.RegisterVisualGeometry(world, RigidTransform([cx, cy, spec.table_height - 0.025]),
                                 Box(sx, sy, 0.05), "table_top", [0.55, 0.4, 0.25, 1.0])
    plant.RegisterVisualGeometry(world, RigidTransform([0.0, 0.0, -0.005]),
                                 Box(4.0, 4.0, 0.01), "floor", [0.85, 0.85, 0.85, 1.0])
    for i, c in enumerate(spec.components):
        shape = {"box": Box(0.07, 0.07, 0.07), "cylinder": Cylinder(0.04, 0.08),
                 "sphere": Sphere(0.04)}[c.shape]
        plant.RegisterVisualGeometry(world, RigidTransform([*c.xy, spec.table_height + 0.04]),
                                     shape, f"component_{i}", list(c.rgba))
    plant.Finalize()
    return plant, scene_graph


@dataclass
class InspectionDiagram:
    """Handles of a built inspection diagram."""

    diagram: object
    plant: MultibodyPlant
    controller: object
    camera: RgbdSensor
    spec: InspectionSpec = field(default=DEFAULT_INSPECTION)


def build_inspection_diagram(controller, spec: InspectionSpec = DEFAULT_INSPECTION,
                             render: bool = True) -> InspectionDiagram:
    """Arm + scene + head camera in closed loop with ``controller``.

    ``controller`` has input ports ``state`` ([q, v], 16) and, optionally, ``image`` (an
    ImageRgba8U, connected to the camera's colour image), and an ``action`` output (desired
    joint accelerations, 8). Drake's InverseDynamics maps the action to generalised forces.
    """
    builder = DiagramBuilder()
    plant, scene_graph = add_arm_and_table(builder, spec)
    camera = add_camera(builder, scene_graph, camera_config(spec)) if render else None
    builder.AddSystem(controller)
    inverse_dynamics = builder.AddSystem(InverseDynamics(
        plant, InverseDynamics.InverseDynamicsMode.kInverseDynamics))
    builder.Connect(plant.get_state_output_port(), controller.GetInputPort("state"))
    builder.Connect(plant.get_state_output_port(),
                    inverse_dynamics.get_input_port_estimated_state())
    builder.Connect(controller.GetOutputPort("action"),
                    inverse_dynamics.get_input_port_desired_acceleration())
    builder.Connect(inverse_dynamics.get_output_port_generalized_force(),
                    plant.get_applied_generalized_force_input_port())
    if controller.HasInputPort("image"):
        if camera is None:
            raise ValueError("an image-input controller needs render=True")
        builder.Connect(camera.color_image_output_port(), controller.GetInputPort("image"))
    return InspectionDiagram(builder.Build(), plant, controller, camera, spec)


def run_inspection(handles: InspectionDiagram, num_frames: int, initial_q=None,
                   progress: str | None = None, record_images: bool = True,
                   stop_after_switches: int | None = None) -> Demonstrations:
    """Simulates up to ``num_frames`` control periods and samples state, image, action and
    mode; with ``stop_after_switches`` it stops once the controller's mode has changed that many
    times (10 tours of K goals: 10 K switches).

    Returns one episode of Demonstrations: row k is the state (and image) at t_k and the
    action (desired accelerations, rad/s^2) held after it; ``teacher_mode`` is the
    controller's mode (the active goal); ``metadata["render_seconds"]`` the time spent
    rendering.
    """
    spec = handles.spec
    simulator = Simulator(handles.diagram)
    simulator.get_mutable_integrator().set_target_accuracy(INSPECTION_ACCURACY)
    context = simulator.get_mutable_context()
    plant_context = handles.plant.GetMyMutableContextFromRoot(context)
    q0 = inspection_goals(spec)[-1] if initial_q is None else np.asarray(initial_q, float)
    handles.plant.SetPositions(plant_context, q0)
    probes = EpisodeProbes(
        state=lambda: handles.plant.GetPositionsAndVelocities(plant_context),
        action=output(handles.controller, "action", context),
        mode=output(handles.controller, "mode", context),
        image=camera_image(handles.camera, context)
        if record_images and handles.camera is not None else None)
    episode = run_episode(simulator, probes, spec.control_period, num_frames,
                          stop_after_switches, progress)
    count = len(episode)
    return Demonstrations(episode.states, episode.actions,
                          np.arange(count) * spec.control_period, np.zeros(count, dtype=int),
                          teacher_mode=episode.modes, images=episode.images,
                          metadata={"render_seconds": episode.render_seconds})
