"""A training config's ``ppo`` section as SB3 PPO keywords: which names may be set there,
and the bounds PPO's annotations do not state.

:func:`check_ppo_options` checks the section with the library's
:func:`~safe_invariance_env.cli.config.check_keywords` (names against the signature,
values against the annotated types), so a bad value fails before a run folder exists.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated, Any

from safe_invariance_env.cli.config import (
    Fraction,
    NonNegativeFloat,
    PositiveFloat,
    PositiveInt,
    Range,
    check_keywords,
)

__all__ = [
    "POLICY_NARROWED",
    "POLICY_RESERVED",
    "PPO_NARROWED",
    "PPO_RESERVED",
    "check_ppo_options",
]

#: PPO keywords train() sets itself.
PPO_RESERVED = (
    "policy",
    "env",
    "seed",
    "device",
    "tensorboard_log",
    "verbose",
    "_init_setup_model",
)
#: Bounds PPO's annotations do not state (schedules cannot come from a YAML file).
PPO_NARROWED: dict[str, Any] = {
    "learning_rate": PositiveFloat,
    "n_steps": Annotated[int, Range(low=2)],  # SB3 needs a rollout of more than 1 sample
    "batch_size": Annotated[int, Range(low=2)],  # and minibatches of more than 1
    "n_epochs": PositiveInt,
    "gamma": Fraction,
    "gae_lambda": Fraction,
    "clip_range": PositiveFloat,
    "clip_range_vf": PositiveFloat | None,
    "ent_coef": NonNegativeFloat,
    "vf_coef": NonNegativeFloat,
    "max_grad_norm": PositiveFloat,
    "sde_sample_freq": Annotated[int, Range(low=-1)],
    "target_kl": PositiveFloat | None,
    "stats_window_size": PositiveInt,
}
#: Policy keywords PPO passes itself.
POLICY_RESERVED = ("observation_space", "action_space", "lr_schedule", "use_sde")
#: Bounds of ``policy_kwargs`` its MlpPolicy's annotations do not state.
POLICY_NARROWED: dict[str, Any] = {
    "net_arch": list[PositiveInt] | dict[str, list[PositiveInt]] | None,
}


def check_ppo_options(options: Mapping[str, Any]) -> dict[str, Any]:
    """``options`` checked as SB3 PPO keywords (and ``policy_kwargs`` as its MlpPolicy's):
    names against the signatures, values against their annotated types and bounds."""
    from stable_baselines3 import PPO

    checked = check_keywords("ppo", options, PPO.__init__, PPO_RESERVED, PPO_NARROWED)
    if checked.get("policy_kwargs") is not None:
        checked["policy_kwargs"] = check_keywords(
            "ppo.policy_kwargs",
            checked["policy_kwargs"],
            PPO.policy_aliases["MlpPolicy"].__init__,
            POLICY_RESERVED,
            POLICY_NARROWED,
        )
    return checked
