"""What a shield returns for one physics step (both backends build the same object)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from safe_invariance_env.constraints.base import ConstraintRows
from safe_invariance_env.core.controller import InvarianceStep
from safe_invariance_env.core.torque_problem import LinearRows
from safe_invariance_env.robots.model import RobotState
from safe_invariance_env.type_aliases import FloatArray

LyapunovRow = Callable[[RobotState, float, FloatArray], LinearRows]
"""(state, t, τ_nominal) ↦ the Theorem 3 row, supplied with a nominal controller's V(e)."""


@dataclass(frozen=True, slots=True)
class ShieldStep:
    """What the shield did at one physics step.

    ``tau`` is τ_c; ``corrected`` tells whether it differs from τ_nominal; ``feasible`` is
    False when the torque problem had no solution and the slack fallback was used.
    """

    tau: FloatArray
    tau_nominal: FloatArray
    control: InvarianceStep
    rows: ConstraintRows
    solve_time: float

    @property
    def feasible(self) -> bool:
        return self.control.solution.feasible

    @property
    def corrected(self) -> bool:
        return bool(np.any(self.tau != self.tau_nominal))

    @property
    def phi(self) -> FloatArray:
        return self.control.phi
