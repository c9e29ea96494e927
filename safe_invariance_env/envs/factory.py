"""Building the (shielded) PandaHuman env the same way for training and evaluation."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym

import safe_invariance_env  # noqa: F401  (registers the env)
from safe_invariance_env.core.validation import InvalidInputError
from safe_invariance_env.envs.invariance_shield import InvarianceShield

ENV_ID = "SafeInvariance/PandaHuman-v0"
#: Shield options a config may give (InvarianceShield keywords), besides ``enabled``.
SHIELD_OPTIONS = ("solver", "mode", "margin", "gamma", "disturbance_bound")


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


class GuaranteeCheck:
    """Per episode: was a constraint violated before the shield's first infeasible sub-step?

    Invariance control promises no violation while the torque problem stays feasible
    (Assumption 6); after an infeasible sub-step the slack fallback may let the arm breach.
    Feed every env step's ``info``; :attr:`violated_while_feasible` must stay False under
    the shield. Without a shield every violation counts.
    """

    def __init__(self) -> None:
        self.infeasible_seen = False
        self.violated_while_feasible = False

    def update(self, info: Mapping[str, Any]) -> None:
        if self.infeasible_seen:
            return
        violation = info.get("first_violation_substep", -1)
        infeasible = info.get("first_infeasible_substep", -1)
        if violation >= 0 and (infeasible < 0 or violation < infeasible):
            self.violated_while_feasible = True
        self.infeasible_seen = infeasible >= 0


def make_env(
    env_options: Mapping[str, Any],
    shield: Mapping[str, Any] | None,
    intervention_penalty: float = 0.0,
    render_mode: str | None = None,
) -> gym.Env:
    """PandaHuman-v0 with ``env_options``, shielded when ``shield["enabled"]``."""
    env = gym.make(ENV_ID, render_mode=render_mode, **dict(env_options))
    if shield and shield.get("enabled", True):
        unknown = sorted(set(shield) - {"enabled", *SHIELD_OPTIONS})
        if unknown:
            raise InvalidInputError(
                f"shield: unknown option(s) {unknown}; valid: {['enabled', *SHIELD_OPTIONS]}"
            )
        options = {k: v for k, v in shield.items() if k in SHIELD_OPTIONS and v is not None}
        env = InvarianceShield(env, **options)
        if intervention_penalty:
            env = InterventionPenalty(env, intervention_penalty)
    return env
