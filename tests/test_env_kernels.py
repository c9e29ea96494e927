"""PandaHuman-v0's compiled per-physics-step code gives bitwise the numpy code's results."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import safe_invariance_env  # noqa: F401  (registers the env)
from safe_invariance_env.robots.mujoco_model import compute_gravity

pytest.importorskip("numba")

ENV_ID = "SafeInvariance/PandaHuman-v0"


@pytest.fixture(scope="module")
def recorded():
    """States of a rollout with the human heading for the arm, pushes on."""
    env = gym.make(ENV_ID, conflict_probability=1.0, pushes={"rate": 1.0}).unwrapped
    if not env._compiled:
        pytest.skip("the env runs its numpy code (SAFE_INVARIANCE_BACKEND=numpy)")
    env.reset(seed=4)
    rng = np.random.default_rng(4)
    states = []
    for _ in range(80):
        env.step(rng.uniform(-1.0, 1.0, 7))
        states.append((env.time, env.data.qpos.copy(), env.data.qvel.copy()))
    yield env, states
    env.close()


def _set(env, qpos, qvel) -> None:
    env.data.qpos[:], env.data.qvel[:] = qpos, qvel
    mujoco.mj_kinematics(env.model, env.data)


def test_safety_telemetry_is_the_numpy_codes(recorded) -> None:
    env, states = recorded
    rng = np.random.default_rng(0)
    for t, qpos, qvel in states:
        for scale in (0.0, 1.0):  # the recorded state, and one pushed beyond the limits
            _set(env, qpos + scale * rng.normal(0.0, 1.0, 7), qvel * (1.0 + 5.0 * scale))
            assert env._safety(t) == env._safety_numpy(t)


def test_gravity_torque_is_compute_gravitys(recorded) -> None:
    env, states = recorded
    scratch = mujoco.MjData(env.model)
    for _, qpos, qvel in states:
        _set(env, qpos, qvel)
        np.testing.assert_array_equal(
            env.gravity_torque(), compute_gravity(env.model, scratch, env.data.qpos)
        )


def test_minimum_jerk_human_is_the_numpy_codes(recorded) -> None:
    env, states = recorded
    human = env.human
    for t in np.linspace(0.0, states[-1][0] + 3.0, 400):
        ours = human._evaluate(float(t))
        t0, duration, start, end = human._segments[human._last]
        for mine, theirs in zip(
            ours, human._segment_numpy(float(t), t0, duration, start, end), strict=True
        ):
            np.testing.assert_array_equal(mine, theirs)
            assert not mine.flags.writeable
