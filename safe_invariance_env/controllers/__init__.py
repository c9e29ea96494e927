"""Nominal controllers (layer 6): impedance eq. (7), zero, random, adversarial, trained SB3.

All share one interface: ``controller(obs) -> action`` and SB3's ``predict``.
"""

from safe_invariance_env.controllers.nominal import (
    AdversarialController,
    ImpedanceController,
    NominalController,
    RandomController,
    ZeroController,
)
from safe_invariance_env.controllers.sb3 import CONTROLLERS, SB3Policy, make_controller

__all__ = [
    "CONTROLLERS",
    "AdversarialController",
    "ImpedanceController",
    "NominalController",
    "RandomController",
    "SB3Policy",
    "ZeroController",
    "make_controller",
]
