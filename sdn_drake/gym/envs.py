"""gymnasium environments on Drake diagrams (``pydrake.gym.DrakeGymEnv``), each with two action
spaces: the plant's raw actuation, or the modes of an identified checkpoint as options.

- **raw**: a ``Box`` in [-1, 1] per actuator, scaled to the actuator's range (the pendulum's
  torque limit, N·m; the arm's ``RAW_ACCELERATION_LIMIT``, rad/s², into Drake's
  ``InverseDynamics`` as the arm's teacher commands it), held for one control period.
- **options**: ``Discrete(K)``: an SDN mode, applied through
  :class:`~sdn_drake.systems.options.OptionLawController` (the mode's law with the
  checkpoint's parameters, sampled every control period) for ``hold`` control periods.

Observations and rewards are the task's (:mod:`sdn_drake.gym.tasks`). An episode is truncated
after the task's ``episode_steps`` control periods, and terminates when the task is finished.
``info`` holds ``progress`` and ``periods`` (control periods simulated in the episode).
"""

import warnings

import gymnasium
import numpy as np
from pydrake.examples import PendulumPlant
from pydrake.gym import DrakeGymEnv
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Gain, LogVectorOutput, Saturation

from sdn_drake.diagrams.pendulum import PENDULUM_ACCURACY, set_pendulum_parameters
from sdn_drake.gym.tasks import InspectionOrderTask, PendulumSwingUpTask, TaskMonitor
from sdn_drake.pendulum import GYM_PENDULUM
from sdn_drake.systems.learned import as_policy
from sdn_drake.systems.options import OptionLawController

RAW_ACCELERATION_LIMIT = 10.0
"""rad/s² (m/s² for the torso): the arm's raw action range, about the largest acceleration the
demonstrated PD law commands between two goals (6 s⁻² × 1.5 rad)."""

INSPECTION_ENV_ACCURACY = 1e-4
"""The arm environment's integrator accuracy (RK3): under inverse dynamics the arm is a chain of
double integrators driven by a law affine in the state, which RK3 follows closely; a planner
episode's tool path came out the same at 1e-7."""


PENDULUM_OPTIONS_HOLD = 5
"""Control periods (0.05 s each) an options decision holds by default on the pendulum: the
checkpoint's own switch, held this long, keeps nearly all of its return (held 10 periods it
loses about a third)."""

INSPECTION_OPTIONS_HOLD = 20
"""Control periods (0.05 s each) an options decision holds by default on the arm (1 s; a move
between two goals takes about 2 s)."""


class SdnGymEnv(DrakeGymEnv):
    """A :class:`pydrake.gym.DrakeGymEnv` that knows its task: rewards from the diagram's
    :class:`~sdn_drake.gym.tasks.TaskMonitor`, starts from the task's distribution (seeded by
    ``reset(seed=...)``), truncation after the task's episode, and, with options, a
    ``Discrete`` action turned into the controller's ``option`` input.

    Attributes:
        task: the task; action: "raw" or "options"; hold: control periods per step;
        controller: the :class:`OptionLawController` (options) or None; monitor: the
        TaskMonitor; plant: the plant system (its context holds the state).
    """

    def __init__(self, diagram, task, monitor, plant, action: str, hold: int,
                 controller=None, set_start=None, camera=None, accuracy: float = 1e-6,
                 logs=None):
        simulator = Simulator(diagram)
        self._logs, self._accuracy = logs, accuracy
        simulator.get_mutable_integrator().set_target_accuracy(accuracy)
        self.task, self.monitor, self.plant = task, monitor, plant
        self.action, self.hold, self.controller = action, int(hold), controller
        self.camera = camera
        self._set_start = set_start
        self._last_return, self._periods = 0.0, 0
        size = diagram.GetInputPort("action").size()
        port_space = gymnasium.spaces.Box(-1.0, 1.0, (size,), dtype=np.float64)
        observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (task.observation_size,),
                                                 dtype=np.float64)
        super().__init__(simulator, hold * task.control_period, port_space,
                         observation_space, self._step_reward, action_port_id="action",
                         observation_port_id="observation",
                         render_rgb_port_id="image" if camera is not None else None,
                         reset_handler=self._reset_state)
        if action == "options":
            # DrakeGymEnv checks a vector port against a Box; the learner sees the modes.
            self.action_space = gymnasium.spaces.Discrete(controller.num_modes)
        # Drake evaluates the action input at initialisation: give it a value before reset.
        self.action_port.FixValue(simulator.get_mutable_context(), np.zeros(size))

    def _port_value(self, action) -> np.ndarray:
        if self.action == "options":
            value = np.asarray(action).reshape(-1)
            if value.size != 1 or value.dtype.kind not in "iu" \
                    or not 0 <= value[0] < self.action_space.n:
                raise ValueError(f"an options action is one mode index (a whole number) in "
                                 f"[0, {self.action_space.n}), got {action!r}")
            return value.astype(float)
        action = np.asarray(action, dtype=float).reshape(-1)
        if action.shape != self.action_space.shape or not np.all(np.isfinite(action)):
            raise ValueError(f"a raw action is {self.action_space.shape[0]} finite numbers in "
                             f"[-1, 1], got {action!r}")
        return action

    def _reset_state(self, simulator, context, seed):
        self._set_start(self, context, self.task.start(self.np_random))
        for log in self._logs:
            log.FindMutableLog(context).Clear()
        # A fresh integrator (its step-size guess too): an episode does not depend on the
        # ones before it, to the last bit.
        integrator = simulator.get_mutable_integrator()
        integrator.Reset()
        integrator.set_target_accuracy(self._accuracy)
        simulator.Initialize()
        self._last_return, self._periods = 0.0, 0

    def _step_reward(self, system, context) -> float:
        total, _ = self.monitor.score(self.monitor.GetMyContextFromRoot(context))
        reward, self._last_return = total - self._last_return, total
        return reward

    def state(self) -> np.ndarray:
        """The plant's state [q, v] now."""
        context = self.plant.GetMyContextFromRoot(self.simulator.get_context())
        return context.get_continuous_state_vector().CopyToVector()

    def episode_log(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(times (T,) s, states (T, 2n), actuation (T, m)) of the episode so far, one row per
        control period: the state at t_k and the actuation applied over [t_k, t_k+1) (the
        options' law output, N·m or rad/s²; for raw actions the scaled action)."""
        context = self.simulator.get_context()
        state_log, actuation_log = (log.FindLog(context) for log in self._logs)
        count = self._periods
        # A logger publishes at t_k before the step from t_k is taken (the controller's update,
        # the action fixed for it): the actuation over [t_k, t_k+1) is its record at t_k+1.
        return (state_log.sample_times()[:count], state_log.data().T[:count].copy(),
                actuation_log.data().T[1:count + 1].copy())

    def step(self, action):
        """DrakeGymEnv's step, advancing to the exact end of this step's control periods
        (``periods * control_period``, not a sum of step lengths, whose rounding could move a
        controller sample at a step's end into the step before it). The episode's last step
        holds only the periods left, so every episode is ``task.episode_steps`` periods."""
        context = self.simulator.get_mutable_context()
        self.action_port.FixValue(context, self._port_value(action))
        self._periods = min(self._periods + self.hold, self.task.episode_steps)
        try:
            self.simulator.AdvanceTo(self._periods * self.task.control_period)
        except RuntimeError as err:
            # As DrakeGymEnv: a failed integration ends the episode (truncated), no reward.
            warnings.warn(f"the simulation failed, episode truncated: {err}")
            observation = self.observation_port.Eval(context)
            return observation, 0.0, False, True, {"progress": None, "periods": self._periods}
        observation = self.observation_port.Eval(context)
        reward = self._step_reward(self.simulator.get_system(), context)
        _, progress = self.monitor.score(self.monitor.GetMyContextFromRoot(context))
        terminated = self.task.finished(progress)
        truncated = self._periods >= self.task.episode_steps
        return (observation, float(reward), bool(terminated), bool(truncated),
                {"progress": progress, "periods": self._periods})

    def reset(self, *, seed=None, options=None):
        observation, info = super().reset(seed=seed, options=options)
        _, progress = self.monitor.score(
            self.monitor.GetMyContextFromRoot(self.simulator.get_context()))
        return observation, dict(info, progress=progress, periods=0)


def _logs(builder, state_port, actuation_port, period: float):
    """Loggers of the plant state and the actuation at every control period."""
    return (LogVectorOutput(state_port, builder, period),
            LogVectorOutput(actuation_port, builder, period))


def _check_choice(action: str, checkpoint, hold: int | None, options_hold: int) -> int:
    """The hold (control periods per step; default 1 for raw actions, ``options_hold`` for
    options), after checking the choice of action space."""
    if action not in ("raw", "options"):
        raise ValueError(f"action must be 'raw' or 'options', got {action!r}")
    if action == "options" and checkpoint is None:
        raise ValueError("action='options' needs checkpoint= (an identified SDN's modes)")
    if hold is None:
        return 1 if action == "raw" else options_hold
    if isinstance(hold, bool) or not isinstance(hold, (int, np.integer)) or hold < 1:
        raise ValueError(f"hold must be a whole number of control periods >= 1, got {hold!r}")
    return hold


def pendulum_env(task: PendulumSwingUpTask | None = None, action: str = "options",
                 checkpoint=None, hold: int | None = None) -> SdnGymEnv:
    """The pendulum (Drake's ``PendulumPlant`` with gymnasium's constants) on ``task``
    (default :class:`PendulumSwingUpTask`: 1.5 N·m). ``action="options"``: the modes of the
    pendulum SDN ``checkpoint``, saturated at the task's torque limit; ``"raw"``: the torque,
    ``u = torque_limit · a`` for a in [-1, 1]."""
    task = PendulumSwingUpTask() if task is None else task
    hold = _check_choice(action, checkpoint, hold, PENDULUM_OPTIONS_HOLD)
    builder = DiagramBuilder()
    plant = builder.AddSystem(PendulumPlant())
    plant.set_name("pendulum")
    monitor = builder.AddSystem(TaskMonitor(task))
    builder.Connect(plant.get_state_output_port(), monitor.state_input_port)
    builder.ExportOutput(monitor.observation_output_port, "observation")
    limit = task.torque_limit
    controller = None
    if action == "options":
        policy = as_policy(checkpoint)
        if policy.num_joints != 1:
            raise ValueError(f"{policy.path}: the pendulum's options need a 1-joint checkpoint, "
                             f"this one has {policy.num_joints} joints")
        controller = builder.AddSystem(OptionLawController(policy, action_limit=limit,
                                                           period=task.control_period))
        builder.Connect(plant.get_state_output_port(), controller.state_input_port)
        builder.Connect(controller.action_output_port, plant.get_input_port(0))
        builder.ExportInput(controller.option_input_port, "action")
        actuation = controller.action_output_port
    else:
        scale = builder.AddSystem(Gain(limit, 1))
        clip = builder.AddSystem(Saturation([-limit], [limit]))
        builder.Connect(scale.get_output_port(), clip.get_input_port())
        builder.Connect(clip.get_output_port(), plant.get_input_port(0))
        builder.ExportInput(scale.get_input_port(), "action")
        actuation = clip.get_output_port()
    logs = _logs(builder, plant.get_state_output_port(), actuation, task.control_period)

    def set_start(env, context, start):
        plant_context = plant.GetMyMutableContextFromRoot(context)
        set_pendulum_parameters(plant, plant_context, GYM_PENDULUM)
        plant_context.SetContinuousState(start)

    return SdnGymEnv(builder.Build(), task, monitor, plant, action, hold, controller,
                     set_start, accuracy=PENDULUM_ACCURACY, logs=logs)


def inspection_env(task: InspectionOrderTask | None = None, action: str = "options",
                   checkpoint=None, hold: int | None = None,
                   camera: bool = False) -> SdnGymEnv:
    """The PR2-style arm (computed torque through ``InverseDynamics``) on ``task`` (default
    :class:`InspectionOrderTask`, order [2, 0, 4, 1, 3]). ``action="options"``: the goal modes
    of the inspection SDN ``checkpoint``; ``"raw"``: desired joint accelerations,
    ``RAW_ACCELERATION_LIMIT · a`` for a in [-1, 1]. ``camera=True`` adds the head camera
    (``env.render()`` gives its RGB image, what an image checkpoint's switch reads)."""
    from sdn_drake.diagrams.inspection import add_arm_and_table, add_camera, camera_config
    task = InspectionOrderTask() if task is None else task
    hold = _check_choice(action, checkpoint, hold, INSPECTION_OPTIONS_HOLD)
    builder = DiagramBuilder()
    plant, scene_graph = add_arm_and_table(builder, task.spec)
    monitor = builder.AddSystem(TaskMonitor(task))
    builder.Connect(plant.get_state_output_port(), monitor.state_input_port)
    builder.ExportOutput(monitor.observation_output_port, "observation")
    inverse_dynamics = builder.AddSystem(InverseDynamics(
        plant, InverseDynamics.InverseDynamicsMode.kInverseDynamics))
    builder.Connect(plant.get_state_output_port(),
                    inverse_dynamics.get_input_port_estimated_state())
    builder.Connect(inverse_dynamics.get_output_port_generalized_force(),
                    plant.get_applied_generalized_force_input_port())
    controller = None
    if action == "options":
        policy = as_policy(checkpoint)
        if policy.num_joints != plant.num_positions():
            raise ValueError(f"{policy.path}: the arm's options need an {plant.num_positions()}"
                             f"-joint checkpoint, this one has {policy.num_joints} joints")
        controller = builder.AddSystem(OptionLawController(policy,
                                                           period=task.control_period))
        builder.Connect(plant.get_state_output_port(), controller.state_input_port)
        builder.Connect(controller.action_output_port,
                        inverse_dynamics.get_input_port_desired_acceleration())
        builder.ExportInput(controller.option_input_port, "action")
        actuation = controller.action_output_port
    else:
        n = plant.num_positions()
        scale = builder.AddSystem(Gain(RAW_ACCELERATION_LIMIT, n))
        builder.Connect(scale.get_output_port(),
                        inverse_dynamics.get_input_port_desired_acceleration())
        builder.ExportInput(scale.get_input_port(), "action")
        actuation = scale.get_output_port()
    logs = _logs(builder, plant.get_state_output_port(), actuation, task.control_period)
    sensor = None
    if camera:
        sensor = add_camera(builder, scene_graph, camera_config(task.spec))
        builder.ExportOutput(sensor.color_image_output_port(), "image")

    def set_start(env, context, start):
        plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(context), start)

    return SdnGymEnv(builder.Build(), task, monitor, plant, action, hold, controller,
                     set_start, camera=sensor, accuracy=INSPECTION_ENV_ACCURACY, logs=logs)


def make_env(task, action: str = "options", checkpoint=None, hold: int | None = None,
             camera: bool = False) -> SdnGymEnv:
    """The environment of a task: ``pendulum_env`` for a PendulumSwingUpTask,
    ``inspection_env`` for an InspectionOrderTask (``camera`` only there)."""
    if isinstance(task, PendulumSwingUpTask):
        if camera:
            raise ValueError("camera=True: the pendulum environment has no camera")
        return pendulum_env(task, action, checkpoint, hold)
    if isinstance(task, InspectionOrderTask):
        return inspection_env(task, action, checkpoint, hold, camera)
    raise ValueError(f"task must be a PendulumSwingUpTask or an InspectionOrderTask, got "
                     f"{type(task).__name__}")


__all__ = ["SdnGymEnv", "PENDULUM_OPTIONS_HOLD", "INSPECTION_OPTIONS_HOLD", "pendulum_env", "inspection_env", "make_env", "RAW_ACCELERATION_LIMIT"]
