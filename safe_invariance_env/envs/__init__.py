"""The environments: ``SafeInvariance/PandaHuman-v0`` with its human and pushes, and the
shield on Gymnasium's own ``Pusher-v5`` (:mod:`~safe_invariance_env.envs.pusher`).

The shield wrapper and the accounting wrappers live in :mod:`safe_invariance_env.wrappers`.
"""

from safe_invariance_env._compat import forward_names
from safe_invariance_env.envs.human import HumanConfig, MinimumJerkHuman, ReplayHuman
from safe_invariance_env.envs.panda_human import (
    PandaHumanConfig,
    PandaHumanEnv,
    PandaHumanV1Env,
    ResetNeededError,
)
from safe_invariance_env.envs.pushes import PushConfig, PushProcess

__all__ = [
    "HumanConfig",
    "MinimumJerkHuman",
    "PandaHumanConfig",
    "PandaHumanEnv",
    "PandaHumanV1Env",
    "PushConfig",
    "PushProcess",
    "ReplayHuman",
    "ResetNeededError",
]

_WRAPPERS = "safe_invariance_env.wrappers"
__getattr__ = forward_names(
    __name__,
    {
        "ClosedShieldError": f"{_WRAPPERS}.invariance_shield",
        "InvarianceShield": f"{_WRAPPERS}.invariance_shield",
        "SafetyMonitor": f"{_WRAPPERS}.safety_monitor",
        "SafetyTotals": f"{_WRAPPERS}.safety_monitor",
    },
)
