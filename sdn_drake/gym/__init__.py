"""Re-using identified modes: gymnasium environments on Drake diagrams whose actions are the
plant's raw actuation or an SDN's modes as options, the tasks they pose, and the learners that
schedule the options (``pip install 'sdn-drake[rl]'``: gymnasium and stable-baselines3)."""

try:
    import gymnasium  # noqa: F401  (pydrake.gym needs it; Drake does not install it)
except ImportError as err:                                   # pragma: no cover
    raise ImportError("sdn_drake.gym needs gymnasium: pip install 'sdn-drake[rl]'") from err

from sdn_drake.gym.envs import (RAW_ACCELERATION_LIMIT, SdnGymEnv, inspection_env, make_env,
                                pendulum_env)
from sdn_drake.gym.tasks import InspectionOrderTask, PendulumSwingUpTask, TaskMonitor

__all__ = ["SdnGymEnv", "pendulum_env", "inspection_env", "make_env", "RAW_ACCELERATION_LIMIT",
           "PendulumSwingUpTask", "InspectionOrderTask", "TaskMonitor"]
