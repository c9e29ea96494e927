"""Gymnasium environments: ``SafeInvariance/PandaHuman-v0``."""

from safe_invariance_env.envs.human import HumanConfig, MinimumJerkHuman, ReplayHuman
from safe_invariance_env.envs.invariance_shield import InvarianceShield
from safe_invariance_env.envs.panda_human import PandaHumanConfig, PandaHumanEnv
from safe_invariance_env.envs.pushes import PushConfig, PushProcess

__all__ = [
    "HumanConfig",
    "InvarianceShield",
    "MinimumJerkHuman",
    "PandaHumanConfig",
    "PandaHumanEnv",
    "PushConfig",
    "PushProcess",
    "ReplayHuman",
]
