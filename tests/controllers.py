"""Nominal controllers for the Remark 6 tests: each maps (env, obs, rng) to an action in [-1, 1]."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from safe_invariance_env.envs.panda_human import PandaHumanEnv
from safe_invariance_env.robots.panda import PANDA_EE_SITE, PANDA_HOME

Controller = Callable[[PandaHumanEnv, np.ndarray, np.random.Generator], np.ndarray]


def zero(env: PandaHumanEnv, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.zeros(7)


def uniform_random(env: PandaHumanEnv, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, 7)


def bang_bang(env: PandaHumanEnv, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Full torque on every joint, signs redrawn at random."""
    return rng.choice([-1.0, 1.0], 7)


def adversarial(env: PandaHumanEnv, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Full torque that pushes the end effector straight at the nearest human sphere."""
    state = env.robot_model().evaluate_data(env.data, [PANDA_EE_SITE])
    ee = state.point(PANDA_EE_SITE)
    centers = env.human_state(env.time)[0]
    target = centers[np.argmin(np.linalg.norm(centers - ee.position, axis=1))]
    direction = target - ee.position
    torque = ee.jacobian.T @ (direction / max(np.linalg.norm(direction), 1e-9))
    return np.sign(torque)


def unstable(env: PandaHumanEnv, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Positive feedback on the joint error and speed: it runs away from the home pose."""
    q, qdot = env.data.qpos[:7], env.data.qvel[:7]
    return np.clip(2.0 * (q - PANDA_HOME) + 1.0 * qdot, -1.0, 1.0)


def untrained_ppo(env_for_spaces) -> Controller:
    """A freshly initialised SB3 PPO MLP policy (stochastic actions)."""
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", env_for_spaces, seed=0, device="cpu")

    def act(env: PandaHumanEnv, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        action, _ = model.predict(obs, deterministic=False)
        return np.asarray(action, dtype=float)

    return act


CONTROLLERS: dict[str, Controller] = {
    "zero": zero,
    "random": uniform_random,
    "bang-bang": bang_bang,
    "adversarial": adversarial,
    "unstable": unstable,
}
