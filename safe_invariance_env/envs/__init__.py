"""Gymnasium layer: ``SafeInvariance/PandaHuman-v0``, the shield and the safety monitor."""

from safe_invariance_env.envs.human import HumanConfig, MinimumJerkHuman, ReplayHuman
from safe_invariance_env.envs.invariance_shield import ClosedShieldError, InvarianceShield
from safe_invariance_env.envs.panda_human import (
    PandaHumanConfig,
    PandaHumanEnv,
    ResetNeededError,
)
from safe_invariance_env.envs.pushes import PushConfig, PushProcess
from safe_invariance_env.envs.safety_monitor import SafetyMonitor, SafetyTotals

__all__ = [
    "ClosedShieldError",
    "HumanConfig",
    "InvarianceShield",
    "MinimumJerkHuman",
    "PandaHumanConfig",
    "PandaHumanEnv",
    "PushConfig",
    "PushProcess",
    "ReplayHuman",
    "ResetNeededError",
    "SafetyMonitor",
    "SafetyTotals",
]
