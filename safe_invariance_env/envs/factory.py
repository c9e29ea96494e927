"""PandaHuman built the same way for training, evaluation and tests: shield, monitor, penalty."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym

from safe_invariance_env.core.validation import InvalidInputError
from safe_invariance_env.shield.settings import ShieldSettings
from safe_invariance_env.wrappers.invariance_shield import InvarianceShield
from safe_invariance_env.wrappers.safety_monitor import SafetyMonitor

ENV_ID = "SafeInvariance/PandaHuman-v1"


class InterventionPenalty(gym.Wrapper):
    """reward −= weight · ``shield_active`` (the fraction of physics steps the shield corrected).

    Teaches a policy to need the shield less; ``info["reward_intervention"]`` holds the term.
    """

    def __init__(self, env: gym.Env, weight: float) -> None:
        super().__init__(env)
        if not weight >= 0:
            raise InvalidInputError(f"intervention_penalty: expected a weight >= 0, got {weight!r}")
        self.weight = float(weight)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        penalty = -self.weight * float(info.get("shield_active", 0.0))
        info["reward_intervention"] = penalty
        return observation, float(reward) + penalty, terminated, truncated, info


def make_env(
    env_options: Mapping[str, Any],
    shield: Mapping[str, Any] | None,
    intervention_penalty: float = 0.0,
    render_mode: str | None = None,
    env_id: str = ENV_ID,
    model: Any | None = None,
) -> gym.Env:
    """PandaHuman (``env_id``, default v1) with ``env_options``, shielded when
    ``shield["enabled"]`` (its other keys are
    :class:`~safe_invariance_env.shield.settings.ShieldSettings` fields; ``model``: the
    shield's robot model, None: the env's), and always a :class:`SafetyMonitor` (its totals
    in ``info["safety_episode"]`` at each episode end)."""
    env = gym.make(env_id, render_mode=render_mode, **dict(env_options))
    shielded = shield is not None and bool(shield) and shield.get("enabled", True)
    if shielded:
        assert shield is not None
        settings = ShieldSettings.from_mapping({k: v for k, v in shield.items() if k != "enabled"})
        env = InvarianceShield(env, settings, model=model)
    env = SafetyMonitor(env)
    if shielded and intervention_penalty:
        env = InterventionPenalty(env, intervention_penalty)
    return env


def find_wrapper(env: gym.Env, kind: type[gym.Wrapper]) -> Any:
    """The outermost wrapper of type ``kind`` in ``env``'s stack, or None."""
    while isinstance(env, gym.Wrapper):
        if isinstance(env, kind):
            return env
        env = env.env
    return None
