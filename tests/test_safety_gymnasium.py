"""The Safety-Gymnasium step API: ``(obs, reward, cost, terminated, truncated, info)``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from controllers import CONTROLLERS

from safe_invariance_env import InvarianceShield
from safe_invariance_env.errors import InvalidInputError
from safe_invariance_env.wrappers import SafetyGymnasiumStep

ENV_ID = "SafeInvariance/PandaHuman-v1"
#: The human walks into the arm in every episode, with no pushes.
CONFLICT = {"conflict_probability": 1.0, "pushes": {"rate": 0.0}}


def _costs(env: gym.Env, steps: int) -> list[float]:
    """The costs of ``steps`` env steps of the adversarial controller (full torque toward
    the nearest human sphere)."""
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=3)
    costs = []
    for _ in range(steps):
        action = CONTROLLERS["adversarial"](env.unwrapped, obs, rng)
        obs, reward, cost, terminated, truncated, info = env.step(action)
        assert isinstance(cost, float) and cost == float(info["cost"])
        assert isinstance(terminated, bool) and isinstance(truncated, bool)
        assert isinstance(reward, float) and env.observation_space.contains(obs)
        costs.append(cost)
    return costs


def test_the_cost_is_the_envs_and_the_shield_keeps_it_at_zero() -> None:
    """Full torque at a human that walks at the arm: unshielded some env steps cost 1,
    shielded none; the cost is info["cost"] either way."""
    assert max(_costs(SafetyGymnasiumStep(gym.make(ENV_ID, **CONFLICT)), 150)) == 1.0
    shielded = SafetyGymnasiumStep(InvarianceShield(gym.make(ENV_ID, **CONFLICT)))
    assert max(_costs(shielded, 150)) == 0.0


def test_a_missing_cost_key_is_named() -> None:
    env = SafetyGymnasiumStep(gym.make(ENV_ID), cost_key="danger")
    env.reset(seed=0)
    with pytest.raises(InvalidInputError, match=r"no 'danger'"):
        env.step(np.zeros(7))
    with pytest.raises(InvalidInputError, match="cost_key: expected"):
        SafetyGymnasiumStep(gym.make(ENV_ID), cost_key="")
