"""The shield on someone else's env: Gymnasium's ``Pusher-v5`` (7-DOF arm, 11 qpos).

    python -m safe_invariance_env.envs.pusher      # violations with and without the shield

Pusher's model also holds an object and a goal (4 slide joints), so the robot model is
MuJoCo's, restricted to the 7 arm joints. A sphere of radius 0.12 m circles 0.15 m beside
the fingertip's reset position; the shield keeps the fingertip and wrist out of it (with
a 5 mm margin) and the joints inside their ranges. Pusher integrates with Euler at
Δt = 10 ms with damped joints, which :class:`MujocoRobotModel` accounts for (M + Δt D).
Contacts with the table or the object are forces the shield does not model. Pusher-v5
resets the elbow and wrist flex joints onto their range ends, outside the joint rows;
:class:`ArmInsideItsRows` starts each episode 0.05 rad inside them instead, so that the
guarantee has a start (P0).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

from safe_invariance_env.constraints import CircularMotion, JointPositionLimits, MovingSpheres
from safe_invariance_env.robots.mujoco_model import MujocoRobotModel
from safe_invariance_env.type_aliases import FloatArray
from safe_invariance_env.wrappers.invariance_shield import InvarianceShield

PUSHER_ARM_JOINTS = (
    "r_shoulder_pan_joint",
    "r_shoulder_lift_joint",
    "r_upper_arm_roll_joint",
    "r_elbow_flex_joint",
    "r_forearm_roll_joint",
    "r_wrist_flex_joint",
    "r_wrist_roll_joint",
)
PUSHER_POINTS = ("tips_arm", "r_wrist_roll_link")


def _mujoco(env: gym.Env) -> MujocoEnv:
    """The MuJoCo env under ``env``'s wrappers."""
    base = env.unwrapped
    assert isinstance(base, MujocoEnv), f"expected a MujocoEnv, got {type(base).__name__}"
    return base


def CirclingSphere(
    center: FloatArray, radius_of_path: float = 0.05, omega: float = 1.5
) -> CircularMotion:
    """A sphere centre circling c₀ at ``radius_of_path`` (m) and ``omega`` (rad/s): the
    compiled motion :class:`~safe_invariance_env.constraints.CircularMotion`."""
    return CircularMotion(center, radius_of_path, omega)


def pusher_sphere(
    env: gym.Env, offset: tuple[float, float, float] = (0.0, 0.15, 0.0)
) -> CircularMotion:
    """A sphere path in front of the fingertip's position after ``reset``."""
    tip = _mujoco(env).data.body("tips_arm").xpos.copy()
    return CirclingSphere(tip + np.asarray(offset))


#: rad: the shield's joint rows sit this far inside the arm's ranges.
JOINT_MARGIN = 0.02
#: rad/s: the joint speed up to which :data:`PUSHER_JOINT_GAMMA` can brake.
BRAKING_SPEED = 1.0
#: The share of a joint's available deceleration its row may assume.
BRAKING_SHARE = 0.8
#: rad/s², per arm joint: the braking deceleration its position rows assume. Each is at
#: most :data:`BRAKING_SHARE` of the smallest deceleration the joint's motor (2 N·m) has
#: left after gravity and Coriolis at :data:`BRAKING_SPEED` anywhere inside the rows
#: (``evaluation.braking_budget``: 1.2, 1.6, 7.4, 6.5, 36.9, 37.3, 42.3 rad/s²), and at
#: most 20 in magnitude; ``tests/test_shield.py`` recomputes the budget. A γ beyond the
#: budget asks for braking the motor cannot give, and the torque problem turns
#: infeasible (CHANGELOG.md, 0.2.0).
PUSHER_JOINT_GAMMA = dict(
    zip(PUSHER_ARM_JOINTS, (-0.9, -1.2, -5.5, -5.0, -20.0, -20.0, -20.0), strict=True)
)


class ArmInsideItsRows(gym.Wrapper):
    """Starts every episode with the arm's joints at least ``inset`` (rad) inside their
    ranges: Pusher-v5 resets the elbow and wrist flex joints onto their upper range end
    (0 rad), outside any joint row that stays inside the range, where the shield's
    guarantee has no start (P0)."""

    def __init__(self, env: gym.Env, inset: float = 2.5 * JOINT_MARGIN) -> None:
        super().__init__(env)
        base = _mujoco(env)
        model = base.model
        self._qpos = np.array([model.joint(name).qposadr[0] for name in PUSHER_ARM_JOINTS])
        ranges = np.array([model.joint(name).range for name in PUSHER_ARM_JOINTS])
        self._lower, self._upper = ranges[:, 0] + inset, ranges[:, 1] - inset

    def reset(self, **kwargs: Any) -> tuple[FloatArray, dict[str, Any]]:
        _, info = self.env.reset(**kwargs)
        base = _mujoco(self.env)
        qpos, qvel = base.data.qpos.copy(), base.data.qvel.copy()
        qpos[self._qpos] = np.clip(qpos[self._qpos], self._lower, self._upper)
        base.set_state(qpos, qvel)
        obs = base._get_obs()  # type: ignore[attr-defined]  # Pusher-v5 defines it
        return obs, info  # Gymnasium's MujocoEnv convention: the observation now


def make_shielded_pusher(radius: float = 0.12, seed: int = 0, **shield_options):
    """``Pusher-v5`` behind an InvarianceShield with a circling sphere and joint limits,
    its arm started inside the joint rows (:class:`ArmInsideItsRows`).

    Returns (env, sphere); ``sphere(t)`` gives the centre's (c, ċ, c̈).
    """
    base = ArmInsideItsRows(gym.make("Pusher-v5"))
    base.reset(seed=seed)
    sphere = pusher_sphere(base)
    model = MujocoRobotModel(_mujoco(base).model, joints=PUSHER_ARM_JOINTS, data=_mujoco(base).data)
    lower, upper = model.joint_limits()
    constraints = [
        MovingSpheres(PUSHER_POINTS, sphere, radius + 0.005),
        JointPositionLimits(
            lower + JOINT_MARGIN,
            upper - JOINT_MARGIN,
            PUSHER_ARM_JOINTS,
            joint_gamma=PUSHER_JOINT_GAMMA,
        ),
    ]
    gamma = shield_options.pop("gamma", {"sphere": -3.0})
    env = InvarianceShield(
        base, model=model, constraints=constraints, gamma=gamma, **shield_options
    )
    return env, sphere


def sphere_clearance(env: gym.Env, sphere: CircularMotion, radius: float) -> float:
    """Smallest distance of the protected points to the sphere surface now (m)."""
    data = _mujoco(env).data
    centre = sphere(float(data.time))[0][0]
    return min(float(np.linalg.norm(data.body(p).xpos - centre)) - radius for p in PUSHER_POINTS)


def random_rollout(
    env: gym.Env, sphere: CircularMotion, radius: float, steps: int, seed: int
) -> tuple[float, int, int]:
    """Random actions; returns (smallest clearance, steps inside the sphere, infeasible)."""
    rng = np.random.default_rng(seed)
    smallest, inside, infeasible = np.inf, 0, 0
    for _ in range(steps):
        _, _, _, _, info = env.step(rng.uniform(-2.0, 2.0, 7))
        clearance = sphere_clearance(env, sphere, radius)
        smallest = min(smallest, clearance)
        inside += clearance < 0
        infeasible += not info.get("feasible", True)
    return smallest, inside, infeasible


def main(argv: Sequence[str] | None = None) -> int:
    """Random actions on Pusher-v5 with and without the shield; prints the clearances."""
    argparse.ArgumentParser(
        prog="python -m safe_invariance_env.envs.pusher",
        description="Pusher-v5 behind the invariance shield vs unshielded, random actions "
        "(300 env steps each): smallest clearance to a circling sphere, steps inside it.",
    ).parse_args(argv)
    radius = 0.12
    shielded, sphere = make_shielded_pusher(radius)
    result = random_rollout(shielded, sphere, radius, 300, seed=0)
    print(
        f"shielded:   smallest clearance {result[0]:+.4f} m, {result[1]} steps inside, "
        f"{result[2]} infeasible"
    )
    raw = gym.make("Pusher-v5")
    raw.reset(seed=0)
    sphere = pusher_sphere(raw)
    result = random_rollout(raw, sphere, radius, 300, seed=0)
    print(f"unshielded: smallest clearance {result[0]:+.4f} m, {result[1]} steps inside")
    return 0


if __name__ == "__main__":
    sys.exit(main())
