"""The Safety-Gymnasium step API over any env that reports a cost in ``info``.

Safety-Gymnasium's envs return ``obs, reward, cost, terminated, truncated, info`` from
``step``, and OmniSafe and FSRL train on that. :class:`SafetyGymnasiumStep` gives
PandaHuman (shielded or not) that step, with the cost its ``info`` reports::

    env = SafetyGymnasiumStep(InvarianceShield(gym.make("SafeInvariance/PandaHuman-v1")))
    obs, info = env.reset(seed=0)
    obs, reward, cost, terminated, truncated, info = env.step(env.action_space.sample())

PandaHuman's ``info["cost"]`` is 1.0 for an env step in which a protected robot point was
inside a human sphere of its true radius (docs/panda_human.md, Cost); joint and table
limits count in ``info["limit_violations"]``. A shielded env that is not PandaHuman gets
``cost`` from the shield's own constraints (``wrappers.constraint_safety``).
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym

from safe_invariance_env.errors import InvalidInputError

#: What ``step`` returns: observation, reward, cost, terminated, truncated, info.
SafeStep = tuple[Any, SupportsFloat, float, bool, bool, dict[str, Any]]


class SafetyGymnasiumStep(gym.Wrapper):
    """``step`` → ``(obs, reward, cost, terminated, truncated, info)`` with
    ``cost = float(info[cost_key])`` (default ``"cost"``); ``reset`` as the env's. An env
    step whose ``info`` lacks the key is an error naming it, not a silent cost of 0."""

    def __init__(self, env: gym.Env, cost_key: str = "cost") -> None:
        super().__init__(env)
        if not isinstance(cost_key, str) or not cost_key:
            raise InvalidInputError(f"cost_key: expected an info key (str), got {cost_key!r}")
        self.cost_key = cost_key

    def step(self, action: Any) -> SafeStep:  # type: ignore[override]
        observation, reward, terminated, truncated, info = self.env.step(action)
        if self.cost_key not in info:
            raise InvalidInputError(
                f"cost_key: the env's info has no {self.cost_key!r} (keys: {sorted(info)}); "
                "wrap it in InvarianceShield, which reports one for its constraints, or name "
                "the key that holds the cost"
            )
        return observation, reward, float(info[self.cost_key]), terminated, truncated, info
