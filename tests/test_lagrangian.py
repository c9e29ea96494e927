"""PPO-Lagrangian (``controllers.lagrangian``): the multiplier's update, the cost GAE, the
combined advantage, and saving and loading, on a toy env whose reward and cost agree on
nothing: pushing right pays and costs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import DummyVecEnv

from safe_invariance_env.controllers.lagrangian import (
    LagrangianPPO,
    is_lagrangian,
    load_sb3_model,
)
from safe_invariance_env.core.validation import InvalidInputError

STEPS = 20  # per episode


class PushRight(gym.Env):
    """Reward a, cost 1 when a > 0 (per step; 20 steps an episode, then truncated)."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, cost_key: str = "cost") -> None:
        self.cost_key = cost_key
        self.t = 0

    def _obs(self) -> np.ndarray:
        return np.array([self.t / STEPS, 1.0], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action):
        a = float(np.clip(action[0], -1.0, 1.0))
        self.t += 1
        info = {self.cost_key: float(a > 0.0)}
        return self._obs(), a, False, self.t >= STEPS, info


def _model(limit: float, **kwargs) -> LagrangianPPO:
    env = DummyVecEnv([PushRight, PushRight])
    return LagrangianPPO("MlpPolicy", env, n_steps=40, batch_size=40, n_epochs=2, seed=0,
                         cost_limit=limit, device="cpu", **kwargs)  # fmt: skip


def test_lambda_rises_while_episodes_cost_more_than_the_limit_and_falls_to_zero_below() -> None:
    model = _model(limit=0.0, lambda_lr=0.1)
    model.learn(400)
    assert model.episode_costs and np.mean(model.episode_costs) > 0.0
    assert model.penalty > 0.3  # 10 updates of Adam at 0.1 against a positive J_c − d
    assert model.cost_limit == 0.0
    generous = _model(limit=STEPS + 1.0, lambda_init=0.5, lambda_lr=0.1)
    generous.learn(400)  # every episode costs at most 20 < 21: λ only falls
    assert generous.penalty < 0.5 - 0.3


class _Probe(LagrangianPPO):
    """Keeps what the update starts from: the rollout as collected and the cost GAE."""

    def train(self) -> None:
        buffer = self.rollout_buffer
        self.seen = {
            "observations": buffer.observations.copy(),
            "starts": buffer.episode_starts.copy(),
            "actions": buffer.actions.copy(),
            "costs": self._rollout_costs[0].copy(),
            "last_dones": self._rollout_costs[1].copy(),
            "values": self.cost_values(buffer.observations),
            "last_values": self.cost_values(np.asarray(self._last_obs)),
            "gae": self.cost_advantages(),
        }
        super().train()


def test_the_cost_gae_is_sb3s_gae_of_the_cost_critic() -> None:
    model = _Probe("MlpPolicy", DummyVecEnv([PushRight, PushRight]), n_steps=50, batch_size=50,
                   n_epochs=1, seed=0, device="cpu")  # fmt: skip
    model.learn(100)  # two rollouts: the second starts mid-episode
    seen = model.seen
    costs, starts, values = seen["costs"], seen["starts"], seen["values"]
    gamma, lam = model.gamma, model.gae_lambda
    expected = np.zeros_like(costs)
    for env in range(costs.shape[1]):
        gae = 0.0
        for t in reversed(range(costs.shape[0])):
            final = t == costs.shape[0] - 1
            go_on = 1.0 - (seen["last_dones"][env] if final else starts[t + 1, env])
            after = seen["last_values"][env] if final else values[t + 1, env]
            delta = costs[t, env] + gamma * after * go_on - values[t, env]
            gae = delta + gamma * lam * go_on * gae
            expected[t, env] = gae
    advantages, returns = seen["gae"]
    np.testing.assert_allclose(advantages, expected, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(returns, expected + values, rtol=1e-6, atol=1e-6)
    # the cost is info["cost"] of the step; a truncated episode's last step adds γ_c V_c
    raw = (np.clip(seen["actions"][..., 0], -1.0, 1.0) > 0.0).astype(float)
    ends = np.zeros_like(starts, dtype=bool)
    ends[:-1] = starts[1:] == 1
    ends[-1] = seen["last_dones"]
    assert ends.any() and (~ends).any()
    np.testing.assert_array_equal(costs[~ends], raw[~ends])
    assert not np.array_equal(costs[ends], raw[ends])


def test_the_policy_trades_reward_for_cost_as_lambda_grows() -> None:
    th.manual_seed(0)
    free = PPO("MlpPolicy", DummyVecEnv([PushRight, PushRight]), n_steps=40, batch_size=40,
               seed=0, device="cpu", learning_rate=3e-3)  # fmt: skip
    free.learn(4000)
    held = _model(limit=0.0, lambda_lr=0.2, learning_rate=3e-3)
    held.learn(4000)
    obs = np.array([[t / STEPS, 1.0] for t in range(STEPS)], dtype=np.float32)
    pushes_free = float(np.mean(free.predict(obs, deterministic=True)[0] > 0))
    pushes_held = float(np.mean(held.predict(obs, deterministic=True)[0] > 0))
    assert pushes_free > 0.9 and pushes_held < 0.1, (pushes_free, pushes_held)


def test_a_saved_model_loads_with_its_critic_and_multiplier(tmp_path) -> None:
    model = _model(limit=1.0, lambda_lr=0.1)
    model.learn(200)
    path = tmp_path / "model.zip"
    model.save(path)
    assert is_lagrangian(path)
    loaded = load_sb3_model(path, device="cpu")
    assert isinstance(loaded, LagrangianPPO)
    assert loaded.penalty == pytest.approx(model.penalty)
    assert loaded.cost_limit == 1.0
    obs = np.zeros((3, 2), dtype=np.float32)
    np.testing.assert_allclose(loaded.cost_values(obs), model.cost_values(obs), rtol=1e-6)
    plain = PPO("MlpPolicy", DummyVecEnv([PushRight]), n_steps=32, batch_size=32, device="cpu")
    plain.save(tmp_path / "plain.zip")
    assert not is_lagrangian(tmp_path / "plain.zip")
    assert type(load_sb3_model(tmp_path / "plain.zip", device="cpu")) is PPO


def test_bad_parameters_and_an_env_without_a_cost_are_named() -> None:
    env = DummyVecEnv([PushRight])
    for kwargs, field in (({"cost_limit": -1.0}, "cost_limit"), ({"lambda_init": np.nan},
                          "lambda_init"), ({"lambda_lr": 0.0}, "lambda_lr"),
                          ({"cost_window": 0}, "cost_window")):  # fmt: skip
        with pytest.raises(InvalidInputError, match=field):
            LagrangianPPO("MlpPolicy", env, n_steps=32, batch_size=32, **kwargs)
    silent = LagrangianPPO("MlpPolicy", DummyVecEnv([lambda: PushRight("risk")]), n_steps=32,
                           batch_size=32, device="cpu")  # fmt: skip
    with pytest.raises(InvalidInputError, match="the env's info has no 'cost' key"):
        silent.learn(32)
