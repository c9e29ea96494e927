"""The Franka Emika Panda shipped with the package (``assets/panda.xml``) and its limits."""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from safe_invariance_env.type_aliases import FloatArray

PANDA_XML: Path = Path(str(resources.files("safe_invariance_env.robots") / "assets" / "panda.xml"))
#: Tool centre point site, 0.1034 m beyond the flange.
PANDA_EE_SITE = "ee"
#: A comfortable joint configuration (rad), the usual "ready" pose.
PANDA_HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits: positions (rad), speeds (rad/s), torques (N·m)."""

    names: tuple[str, ...]
    position_lower: FloatArray
    position_upper: FloatArray
    velocity: FloatArray
    torque: FloatArray


def panda_limits(model: mujoco.MjModel | None = None) -> JointLimits:
    """Limits read from the Panda MJCF: joint ranges, actuator ranges, ``velocity_limit``."""
    model = model if model is not None else mujoco.MjModel.from_xml_path(str(PANDA_XML))
    names = tuple(f"joint{i}" for i in range(1, 8))
    ids = [model.joint(n).id for n in names]
    torque = np.array([model.actuator(n).ctrlrange[1] for n in names])
    velocity = np.array(model.numeric("velocity_limit").data)
    return JointLimits(
        names=names,
        position_lower=model.jnt_range[ids, 0].copy(),
        position_upper=model.jnt_range[ids, 1].copy(),
        velocity=velocity,
        torque=torque,
    )
