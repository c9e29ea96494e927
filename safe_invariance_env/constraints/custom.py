"""Constraints written by the user from h(q, q̇, t) and its derivatives.

Supply a function of (state, t) that returns y, ẏ and the two terms of y^(r) = c q̈ + d.
Example — keep the end effector below z = 1.2 m (r = 2), h = p_z − 1.2::

    def below_ceiling(state, t):
        ee = state.point("ee")
        y = ee.position[2] - 1.2
        ydot = ee.jacobian[2] @ state.qdot
        return [y], [ydot], ee.jacobian[2:3], [ee.jdot_qdot[2]]

    ceiling = FunctionConstraint(below_ceiling, relative_degree=2, points=["ee"])

For r = 1, h depends on q̇ and c = ∂h/∂q̇, d = ∂h/∂q q̇ + ∂h/∂t; for r = 2, h depends on q
and c = ∂h/∂q, d = q̇ᵀ(∂²h/∂q²)q̇ + 2 ∂²h/∂q∂t q̇ + ∂²h/∂t² (eqs. (14)–(17) without M).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env.constraints.base import (
    PRIORITY_LEVELS,
    Constraint,
    Disturbance,
    KinematicRows,
    require_priority,
)
from safe_invariance_env.core.validation import (
    InvalidInputError,
    as_matrix,
    as_vector,
    require_real,
)
from safe_invariance_env.robots.model import RobotState
from safe_invariance_env.type_aliases import FloatArray

RowFunction = Callable[[RobotState, float], tuple[ArrayLike, ArrayLike, ArrayLike, ArrayLike]]


class FunctionConstraint(Constraint):
    """Rows (y, ẏ, c, d) from a user function; all rows share one relative degree.

    ``labels`` names the rows (default: one row called ``name``); the function must
    return that many rows every time. ``priority`` (a name in ``PRIORITY_LEVELS``) says
    when an infeasible fallback may give the rows up; by default they are kept as long as
    a keep-out row is. ``curvature`` H̄ ≥ ‖∇²_q y_i(q, t)‖₂ for every row, q and t (units of
    y per rad²) lets rows of relative degree 2 be used with ``disturbance_bound`` > 0
    (docs/guarantee.md, P3); without it a shield with δ > 0 refuses them.
    """

    kind = "custom"
    default_gamma = -5.0  # units of y/s^r

    def __init__(
        self,
        function: RowFunction,
        relative_degree: int,
        points: Sequence[str] = (),
        labels: Sequence[str] | None = None,
        name: str = "custom",
        *,
        gamma: float | None = None,
        priority: str = "keep_out",
        curvature: float | None = None,
    ) -> None:
        self.gamma = gamma
        self.curvature = (
            None if curvature is None else require_real(curvature, "curvature", low=0.0)
        )
        self.priority = PRIORITY_LEVELS[require_priority(priority, f"{name}: priority")]
        if relative_degree not in (1, 2):
            raise InvalidInputError(f"relative_degree: expected 1 or 2, got {relative_degree!r}")
        if not callable(function):
            raise InvalidInputError(f"function: expected a callable, got {function!r}")
        self.function = function
        self.relative_degree = relative_degree
        self.points = tuple(points)
        self._labels = tuple(labels) if labels is not None else (name,)
        if not self._labels:
            raise InvalidInputError(f"{name}: labels: expected one name per row, got none")
        self.name = name

    @property
    def labels(self) -> tuple[str, ...]:
        return self._labels

    @property
    def bounds_disturbance(self) -> bool:
        """Rows of relative degree 2 with a stated ``curvature``."""
        return self.curvature is not None and self.relative_degree == 2

    def disturbance_effect(
        self, state: RobotState, t: float, disturbance: Disturbance
    ) -> FloatArray:
        """‖c(q⁺) M̃⁻¹‖₂ δ + ½ H̄ ‖ē‖²/Δt² (Disturbance; H̄ the stated ``curvature``)."""
        if not self.bounds_disturbance:
            raise InvalidInputError(f"{self.name}: no curvature stated for disturbance_bound > 0")
        assert self.curvature is not None
        reach = disturbance.reach
        first = disturbance.first_order(self.rows(state, t + disturbance.dt).c)
        second = np.full(first.shape, self.curvature * float(reach @ reach))
        return first + disturbance.remainder(second, np.full(first.shape, np.inf))

    def rows(self, state: RobotState, t: float) -> KinematicRows:
        y, ydot, c, d = self.function(state, t)
        y_arr = as_vector(np.atleast_1d(y), f"{self.name}: y")
        k = y_arr.shape[0]
        if len(self._labels) != k:
            raise InvalidInputError(
                f"{self.name}: expected {len(self._labels)} row(s) (one per label), got {k}"
            )
        return KinematicRows(
            y=y_arr,
            ydot=as_vector(np.atleast_1d(ydot), f"{self.name}: ydot", k),
            c=as_matrix(np.atleast_2d(c), f"{self.name}: c", k, state.n),
            d=as_vector(np.atleast_1d(d), f"{self.name}: d", k),
            relative_degree=np.full(k, self.relative_degree, dtype=np.int64),
        )
