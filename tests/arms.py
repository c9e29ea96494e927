"""A foreign MJCF arm written here, not shipped with the package: the shield's drop-in case."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

THREE_JOINT_ARM = """
<mujoco model="three_joint_arm">
  <compiler angle="radian"/>
  <option timestep="0.002" integrator="Euler"/>
  <worldbody>
    <body name="upper" pos="0 0 0.1">
      <joint name="shoulder" type="hinge" axis="0 0 1" range="-2.5 2.5" damping="0.5"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1.0"/>
      <body name="fore" pos="0.3 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0" range="-2.0 2.0" damping="0.3"/>
        <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.025" mass="0.6"/>
        <body name="hand" pos="0.25 0 0">
          <joint name="wrist" type="hinge" axis="0 1 0" range="-2.0 2.0" damping="0.1"/>
          <geom type="capsule" fromto="0 0 0 0.1 0 0" size="0.02" mass="0.2"/>
          <site name="tip" pos="0.1 0 0"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" gear="10" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="elbow" gear="10" ctrlrange="-1 1" ctrllimited="true"/>
    <motor joint="wrist" gear="3" ctrlrange="-1 1" ctrllimited="true"/>
  </actuator>
</mujoco>
"""


def planar_arm(gravity: str = "0 0 0") -> str:
    """A 2-link arm in the x-y plane (5 kg links of 0.5 m, ±100 N·m, Δt = 10 ms), the
    closed-loop attackers' plant; ``gravity`` is MuJoCo's option string (m/s²)."""
    return f"""
<mujoco model="planar_arm">
  <compiler angle="radian"/>
  <option timestep="0.01" integrator="Euler" gravity="{gravity}"/>
  <worldbody>
    <body name="upper">
      <joint name="shoulder" type="hinge" axis="0 0 1"/>
      <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.02" mass="5.0"/>
      <body name="fore" pos="0.5 0 0">
        <joint name="elbow" type="hinge" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.02" mass="5.0"/>
        <site name="tip" pos="0.5 0 0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" ctrlrange="-100 100"/>
    <motor joint="elbow" ctrlrange="-100 100"/>
  </actuator>
</mujoco>
"""


JOINTS = ("shoulder", "elbow", "wrist")


class ArmEnv(MujocoEnv):
    """A minimal Gymnasium MujocoEnv around an MJCF file: observation (q, q̇), reward 0."""

    def __init__(self, path: str | Path, frame_skip: int = 5, **kwargs: Any) -> None:
        import mujoco

        model = mujoco.MjModel.from_xml_path(str(path))
        self.metadata = {
            "render_modes": ["human", "rgb_array", "depth_array"],
            "render_fps": round(1.0 / (model.opt.timestep * frame_skip)),
        }
        size = 2 * model.nq
        space = spaces.Box(-np.inf, np.inf, (size,), np.float64)
        super().__init__(str(path), frame_skip, observation_space=space, **kwargs)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.do_simulation(action, self.frame_skip)
        return self._get_obs(), 0.0, False, False, {}

    def reset_model(self) -> np.ndarray:
        noise = self.np_random.uniform(-0.1, 0.1, self.model.nq)
        self.set_state(self.init_qpos + noise, self.init_qvel)
        return self._get_obs()

    def _get_obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos, self.data.qvel])


def arm_env(tmp_path: Path, xml: str = THREE_JOINT_ARM, **kwargs: Any) -> ArmEnv:
    """The arm of ``xml`` as a Gymnasium env (the file is written into ``tmp_path``)."""
    path = tmp_path / "arm.xml"
    path.write_text(xml)
    return ArmEnv(path, **kwargs)
