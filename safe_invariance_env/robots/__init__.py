"""Robot models: the :class:`RobotModel` protocol, MuJoCo and Pinocchio back ends, the Panda."""

from safe_invariance_env.robots.model import (
    PointCurvature,
    PointKinematics,
    RobotModel,
    RobotState,
    UnknownNameError,
)
from safe_invariance_env.robots.mujoco_model import MujocoRobotModel
from safe_invariance_env.robots.panda import (
    PANDA_EE_SITE,
    PANDA_HOME,
    PANDA_XML,
    JointLimits,
    panda_limits,
)
from safe_invariance_env.robots.pinocchio_model import PinocchioRobotModel

__all__ = [
    "PANDA_EE_SITE",
    "PANDA_HOME",
    "PANDA_XML",
    "JointLimits",
    "MujocoRobotModel",
    "PinocchioRobotModel",
    "PointCurvature",
    "PointKinematics",
    "RobotModel",
    "RobotState",
    "UnknownNameError",
    "panda_limits",
]
