"""PPO-Lagrangian on Stable-Baselines3: the standard safe-RL baseline the shield is compared to.

:class:`LagrangianPPO` is SB3's PPO with a cost critic and a Lagrange multiplier λ ≥ 0,
following OmniSafe's ``PPOLag`` (``omnisafe/algorithms/on_policy/naive_lagrange/ppo_lag.py``
and ``omnisafe/common/lagrange.py``; defaults from ``omnisafe/configs/on-policy/PPOLag.yaml``).
OmniSafe itself is not used: its ``pyproject.toml`` pins ``pandas == 2.0.3`` and
``scikit_learn == 1.3.2``, releases built for numpy 1, beside our numpy 2 and Gymnasium 1.x.

* the cost of an env step is the env's ``info["cost"]`` (PandaHuman: 1 if a physics step of
  it ended inside a human sphere; the Safety-Gymnasium convention);
* before each policy update, λ takes one Adam step (learning rate ``lambda_lr``) on
  −λ (J_c − d), J_c the mean cost of the last ``cost_window`` finished episodes and d the
  ``cost_limit`` per episode, and is clamped to λ ≥ 0 (no update before an episode ends);
* the cost advantage A_c is GAE(γ_c, λ_c) of the cost critic, as SB3 computes the reward
  advantage A_r (a truncated episode bootstraps the cost critic at its last observation,
  as SB3 bootstraps the value); both are standardised over the rollout, and the policy's
  PPO surrogate uses (A_r − λ A_c) / (1 + λ) (SB3's own per-minibatch normalisation is off);
* the cost critic (an MLP like SB3's value net, its own Adam) regresses the cost returns
  for the same epochs and minibatches as the policy.

The cost critic, its optimiser, λ and λ's optimiser are saved in the model zip;
``SB3Policy`` (:func:`load_sb3_model`) loads such a zip as a policy like any PPO's.
"""

from __future__ import annotations

import collections
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from safe_invariance_env.core.validation import InvalidInputError

#: OmniSafe PPOLag's defaults (configs/on-policy/PPOLag.yaml): d per episode, λ₀, λ's rate.
COST_LIMIT, LAMBDA_INIT, LAMBDA_LR = 25.0, 0.001, 0.035
#: The zip member that tells a LagrangianPPO model from a PPO one.
COST_CRITIC_MEMBER = "cost_critic.pth"


class _CostTap(VecEnvWrapper):
    """Records each vector step's ``info["cost"]``, dones and truncated terminal
    observations while SB3 collects a rollout through it."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.costs: list[np.ndarray] = []
        self.dones: list[np.ndarray] = []
        self.truncated: list[tuple[int, int, np.ndarray]] = []  # (step, env, terminal obs)

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> Any:
        obs, rewards, dones, infos = self.venv.step_wait()
        step = len(self.costs)
        costs = np.empty(len(infos))
        for i, info in enumerate(infos):
            if "cost" not in info:
                raise InvalidInputError(
                    "LagrangianPPO: the env's info has no 'cost' key (expected the cost of "
                    f"the env step, a float; got keys {sorted(info)[:12]})"
                )
            costs[i] = float(info["cost"])
            if dones[i] and info.get("TimeLimit.truncated", False):
                terminal = info.get("terminal_observation")
                if terminal is not None:
                    self.truncated.append((step, i, np.asarray(terminal)))
        self.costs.append(costs)
        self.dones.append(np.asarray(dones, dtype=bool))
        return obs, rewards, dones, infos


class LagrangianPPO(PPO):
    """PPO with a Lagrange multiplier on the episode cost (see the module docstring).

    Args (beyond PPO's):
        cost_limit: d, the episode cost the constraint allows (≥ 0).
        lambda_init: λ's initial value (≥ 0; OmniSafe floors it at 1e-5).
        lambda_lr: λ's Adam learning rate (> 0).
        cost_gamma, cost_gae_lambda: γ_c and λ_c of the cost GAE (default: gamma, gae_lambda).
        cost_window: finished episodes J_c averages over (≥ 1; OmniSafe's window_lens).
    """

    def __init__(
        self,
        *args: Any,
        cost_limit: float = COST_LIMIT,
        lambda_init: float = LAMBDA_INIT,
        lambda_lr: float = LAMBDA_LR,
        cost_gamma: float | None = None,
        cost_gae_lambda: float | None = None,
        cost_window: int = 100,
        **kwargs: Any,
    ) -> None:
        for name, value, low in (
            ("cost_limit", cost_limit, 0.0),
            ("lambda_init", lambda_init, 0.0),
        ):
            if not np.isfinite(value) or value < low:
                raise InvalidInputError(f"LagrangianPPO: {name}: expected a finite number >= "
                                        f"{low:g}, got {value!r}")  # fmt: skip
        if not np.isfinite(lambda_lr) or lambda_lr <= 0.0:
            raise InvalidInputError(f"LagrangianPPO: lambda_lr: expected > 0, got {lambda_lr!r}")
        if int(cost_window) != cost_window or cost_window < 1:
            raise InvalidInputError(
                f"LagrangianPPO: cost_window: expected an integer >= 1, got {cost_window!r}"
            )
        self.cost_limit, self.lambda_init, self.lambda_lr = cost_limit, lambda_init, lambda_lr
        self.cost_gamma, self.cost_gae_lambda = cost_gamma, cost_gae_lambda
        self.cost_window = int(cost_window)
        kwargs["normalize_advantage"] = False  # A_r and A_c are standardised per rollout
        super().__init__(*args, **kwargs)

    # -- model ------------------------------------------------------------------------------

    def _setup_model(self) -> None:
        super()._setup_model()
        features = int(np.prod(self._obs_shape))
        hidden = _value_layers(self.policy.net_arch)
        layers: list[th.nn.Module] = []
        width = features
        for size in hidden:
            layers += [th.nn.Linear(width, size), th.nn.Tanh()]
            width = size
        layers.append(th.nn.Linear(width, 1))
        self.cost_critic = th.nn.Sequential(*layers).to(self.device)
        self.cost_critic_optimizer = th.optim.Adam(
            self.cost_critic.parameters(), lr=self.lr_schedule(1.0)
        )
        self.lagrange_multiplier = th.nn.Parameter(
            th.as_tensor(max(self.lambda_init, 1e-5), dtype=th.float32), requires_grad=True
        )
        self.lambda_optimizer = th.optim.Adam([self.lagrange_multiplier], lr=self.lambda_lr)
        self.episode_costs: collections.deque[float] = collections.deque(maxlen=self.cost_window)
        self._running_cost = np.zeros(self.n_envs)
        self._rollout_costs: tuple[np.ndarray, np.ndarray] | None = None

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "cost_critic",
            "cost_critic_optimizer",
            "lagrange_multiplier",
            "lambda_optimizer",
            "episode_costs",
            "_running_cost",
            "_rollout_costs",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return (
            [*state_dicts, "cost_critic", "cost_critic_optimizer", "lambda_optimizer"],
            [*variables, "lagrange_multiplier"],
        )

    @property
    def _obs_shape(self) -> tuple[int, ...]:
        return tuple(self.observation_space.shape or ())

    @property
    def penalty(self) -> float:
        """λ, the current Lagrange multiplier."""
        return float(self.lagrange_multiplier.item())

    def cost_values(self, observations: np.ndarray) -> np.ndarray:
        """The cost critic's V_c at (already normalised) observations (…, obs_dim)."""
        shape = observations.shape[: observations.ndim - len(self._obs_shape)]
        flat = th.as_tensor(observations.reshape(-1, *self._obs_shape),
                            dtype=th.float32, device=self.device)  # fmt: skip
        with th.no_grad():
            values = self.cost_critic(flat.flatten(1)).squeeze(-1).cpu().numpy()
        return values.reshape(shape)

    # -- rollout ----------------------------------------------------------------------------

    def collect_rollouts(self, env: VecEnv, callback: Any, rollout_buffer: Any,
                         n_rollout_steps: int) -> bool:  # fmt: skip
        tap = _CostTap(env)
        completed = super().collect_rollouts(tap, callback, rollout_buffer, n_rollout_steps)
        raw = np.array(tap.costs) if tap.costs else np.zeros((0, self.n_envs))
        for step in range(raw.shape[0]):  # the episode costs J_c averages (undiscounted)
            self._running_cost += raw[step]
            for ended in np.flatnonzero(tap.dones[step]):
                self.episode_costs.append(float(self._running_cost[ended]))
                self._running_cost[ended] = 0.0
        costs = raw.copy()
        gamma_c = self.gamma if self.cost_gamma is None else self.cost_gamma
        for step, env_index, terminal in tap.truncated:  # a truncated episode goes on in V_c
            costs[step, env_index] += gamma_c * float(self.cost_values(terminal[None])[0])
        last_dones = tap.dones[-1] if tap.dones else np.zeros(self.n_envs, dtype=bool)
        self._rollout_costs = (costs, last_dones)
        return completed

    def cost_advantages(self) -> tuple[np.ndarray, np.ndarray]:
        """(A_c, R_c) of the latest rollout: GAE(γ_c, λ_c) of the cost critic with the
        rollout buffer's episode starts, as SB3's ``compute_returns_and_advantage``."""
        assert self._rollout_costs is not None, "cost_advantages before a rollout"
        costs, last_dones = self._rollout_costs
        buffer = self.rollout_buffer
        gamma_c = self.gamma if self.cost_gamma is None else self.cost_gamma
        lam_c = self.gae_lambda if self.cost_gae_lambda is None else self.cost_gae_lambda
        values = self.cost_values(buffer.observations)
        last_values = self.cost_values(np.asarray(self._last_obs))
        advantages = np.zeros_like(costs)
        running = np.zeros(costs.shape[1])
        for step in reversed(range(costs.shape[0])):
            if step == costs.shape[0] - 1:
                continuing, next_values = 1.0 - last_dones.astype(float), last_values
            else:
                continuing, next_values = 1.0 - buffer.episode_starts[step + 1], values[step + 1]
            delta = costs[step] + gamma_c * next_values * continuing - values[step]
            running = delta + gamma_c * lam_c * continuing * running
            advantages[step] = running
        return advantages, advantages + values

    # -- update -----------------------------------------------------------------------------

    def update_multiplier(self) -> None:
        """One Adam step of λ on −λ (J_c − d), then λ ≥ 0 (none before an episode ended)."""
        if not self.episode_costs:
            return
        mean_cost = float(np.mean(self.episode_costs))
        self.lambda_optimizer.zero_grad()
        loss = -self.lagrange_multiplier * (mean_cost - self.cost_limit)
        loss.backward()
        self.lambda_optimizer.step()
        self.lagrange_multiplier.data.clamp_(min=0.0)
        self.logger.record("lagrangian/lambda", self.penalty)
        self.logger.record("lagrangian/episode_cost", mean_cost)

    def train(self) -> None:
        buffer = self.rollout_buffer
        cost_advantages, cost_returns = self.cost_advantages()
        # (steps, envs, …) as the costs; SB3's train() flattens the buffer env by env
        observations = buffer.observations.copy()
        self.update_multiplier()
        penalty = self.penalty
        reward_advantages = _standardised(buffer.advantages)
        buffer.advantages = (reward_advantages - penalty * _standardised(cost_advantages)) / (
            1.0 + penalty
        )
        super().train()
        self._train_cost_critic(observations, cost_returns)

    def _train_cost_critic(self, observations: np.ndarray, cost_returns: np.ndarray) -> None:
        """The cost critic's MSE on the cost returns (both (steps, envs, …)), ``n_epochs``
        passes of ``batch_size``."""
        inputs = th.as_tensor(
            observations.reshape(-1, *self._obs_shape), dtype=th.float32, device=self.device
        ).flatten(1)
        targets = th.as_tensor(cost_returns.reshape(-1), dtype=th.float32, device=self.device)
        size = targets.shape[0]
        losses = []
        for _ in range(self.n_epochs):
            order = th.randperm(size, device=self.device)
            for start in range(0, size, self.batch_size or size):
                index = order[start : start + (self.batch_size or size)]
                loss = th.nn.functional.mse_loss(
                    self.cost_critic(inputs[index]).squeeze(-1), targets[index]
                )
                self.cost_critic_optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(self.cost_critic.parameters(), self.max_grad_norm)
                self.cost_critic_optimizer.step()
                losses.append(float(loss.item()))
        self.logger.record("lagrangian/cost_value_loss", float(np.mean(losses)))


def _value_layers(net_arch: Any) -> list[int]:
    """The hidden sizes of SB3's value net for a policy's ``net_arch`` (a dict with "vf",
    a list shared by both nets, or None: SB3's default [64, 64])."""
    if isinstance(net_arch, dict):
        return list(net_arch.get("vf", [64, 64]))
    if isinstance(net_arch, list | tuple) and net_arch:
        return [int(size) for size in net_arch]
    return [64, 64]


def _standardised(values: np.ndarray) -> np.ndarray:
    """(x − mean) / (std + 1e-8) over all entries (OmniSafe's standardized_*_adv)."""
    return (values - values.mean()) / (values.std() + 1e-8)


def is_lagrangian(path: str | Path) -> bool:
    """Whether the SB3 zip at ``path`` holds a :class:`LagrangianPPO` (its cost critic)."""
    with zipfile.ZipFile(path) as archive:
        return COST_CRITIC_MEMBER in archive.namelist()


def load_sb3_model(path: str | Path, **kwargs: Any) -> PPO:
    """``PPO.load`` or ``LagrangianPPO.load``, whichever saved the zip at ``path``."""
    algorithm = LagrangianPPO if is_lagrangian(path) else PPO
    return algorithm.load(path, **kwargs)
