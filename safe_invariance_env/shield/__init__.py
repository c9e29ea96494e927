"""The shield without gym: robot model + constraints + invariance control → τ_c."""

from safe_invariance_env.shield.torque_shield import (
    GammaOverride,
    LyapunovRow,
    ShieldStep,
    TorqueShield,
)

__all__ = ["GammaOverride", "LyapunovRow", "ShieldStep", "TorqueShield"]
