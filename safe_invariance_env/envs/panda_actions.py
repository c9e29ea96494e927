"""What a PandaHuman-v0 action asks for: the nominal torque of a torque, joint-velocity or
end-effector-velocity command (the env module's docstring, "Action space")."""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from safe_invariance_env.robots.panda import PANDA_HOME
from safe_invariance_env.type_aliases import FloatArray

if TYPE_CHECKING:
    from safe_invariance_env.envs.panda_human import PandaHumanEnv

#: Damping λ (m) of the ``ee_velocity`` action's pseudo-inverse Jᵀ (J Jᵀ + λ² I)⁻¹.
EE_DAMPING = 0.05


class ActionCommand:
    """Turns ``env``'s actions into nominal torques, on scratch buffers of its own."""

    def __init__(self, env: PandaHumanEnv) -> None:
        self.env = env
        nv = env.model.nv
        # M(q) and the bias at the current state, of the nominal model (the env's plant may
        # be a perturbed one, which a controller does not know)
        self._data = mujoco.MjData(env.nominal_model)
        self._inertia = np.zeros((nv, nv))
        self._ee_jac = np.zeros((3, nv))

    def torque(self, a: FloatArray) -> FloatArray:
        """The torque (N·m, without g(q) when the env adds it) an action in [−1, 1]ⁿ asks
        for: a ⊙ τ_max, or the joint- or end-effector-velocity command's (see the module
        docstring)."""
        torque = self.env.limits.torque
        if self.env.config.action == "torque":
            return a * torque
        data = self._data  # a scratch MjData: M(q) and the bias at the current state
        data.qpos[:], data.qvel[:] = self.env.data.qpos, self.env.data.qvel
        model = self.env.nominal_model
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, self._inertia)
        speed_limit = self.env.config.joint_speed_fraction * self.env.limits.velocity
        if self.env.config.action == "ee_velocity":
            qdot_des = self._ee_velocity(a, data, speed_limit)
        else:
            qdot_des = a * speed_limit
        time_constant = 2e-3 * self.env.frame_skip  # two env steps
        gravity = self.env.gravity_torque()
        tau = self._inertia @ (qdot_des - data.qvel) / time_constant + data.qfrc_bias - gravity
        if not self.env.config.gravity_compensation:
            tau += gravity
        return np.clip(tau, -torque, torque)

    def _ee_velocity(
        self, a: FloatArray, data: mujoco.MjData, speed_limit: FloatArray
    ) -> FloatArray:
        """q̇_des (rad/s) for the end-effector velocity ṗ_des = a · ``ee_speed`` (m/s):
        J⁺ ṗ_des + (I − J†J) k_n (q_home − q), with J⁺ the damped and J† the exact
        pseudo-inverse of the ``ee`` site's position Jacobian (the posture term then does
        not move the hand: a damped projector leaks it into ṗ), scaled down as a whole if
        a joint would exceed ``speed_limit``. ``data`` holds the kinematics at the current
        state."""
        jac = self._ee_jac
        mujoco.mj_jacSite(self.env.nominal_model, data, jac, None, self.env._ee_site)
        damped = jac.T @ np.linalg.inv(jac @ jac.T + EE_DAMPING**2 * np.eye(3))
        home = self.env.config.null_space_gain * (PANDA_HOME - data.qpos)
        posture = home - np.linalg.pinv(jac) @ (jac @ home)
        qdot_des = damped @ (a * self.env.config.ee_speed) + posture
        excess = float(np.max(np.abs(qdot_des) / speed_limit))
        return qdot_des / excess if excess > 1.0 else qdot_des
