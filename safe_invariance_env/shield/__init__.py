"""The shield without gym: robot model + constraints + invariance control → τ_c."""

from safe_invariance_env.shield.model_error import ModelError
from safe_invariance_env.shield.settings import ShieldSettings
from safe_invariance_env.shield.torque_shield import (
    GammaOverride,
    LyapunovRow,
    ShieldStep,
    TorqueShield,
)

__all__ = [
    "GammaOverride",
    "LyapunovRow",
    "ModelError",
    "ShieldSettings",
    "ShieldStep",
    "TorqueShield",
]
