"""Cartesian constraints on robot points: half-spaces and boxes (r = 2), speed limits (r = 1).

Half-space: y = nᵀp − o ≤ 0 for a unit normal n pointing into the forbidden side (a table
top at height z₀ is n = −e_z, o = −z₀). ÿ = nᵀ(J q̈ + J̇q̇): c = nᵀJ, d = nᵀJ̇q̇.

Inside a vertical cylinder of radius R around the axis through a = (x, y):
y = (‖Δ‖² − R²)/(2R) ≤ 0 with Δ = S(p − a), S = diag(1, 1, 0) (the horizontal part). Near
the surface y ≈ ‖Δ‖ − R (m), and unlike ‖Δ‖ − R it is smooth on the axis:
ẏ = Δᵀṗ/R, ÿ = (Δᵀp̈ + ‖Sṗ‖²)/R, so c = ΔᵀJ/R, d = (ΔᵀJ̇q̇ + ‖Sṗ‖²)/R (Δ has no z, so
Δᵀp̈ = Δᵀ S p̈). (With ‖Δ‖ − R, a point that passes near the axis at speed v has
ÿ ∋ v²/‖Δ‖, unbounded; in PandaHuman-v0's census that form left single cylinder rows
that needed up to 14 × the torque box.)

Speed limit (ISO/TS 15066 style): y = ‖ṗ‖ − v_max ≤ 0. With û = ṗ/‖ṗ‖,
ẏ = ûᵀp̈: c = ûᵀJ, d = ûᵀJ̇q̇. At rest (‖ṗ‖ < 1e-9 m/s) û is undefined; the row is
then y = −v_max with c = 0, d = 0 (far from active).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env.constraints.base import (
    PRIORITY_LEVELS,
    Constraint,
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


def _point_names(points: Sequence[str] | str) -> tuple[str, ...]:
    names = (points,) if isinstance(points, str) else tuple(points)
    if not names:
        raise InvalidInputError("points: expected at least one point name, got none")
    return names


class HalfSpaces(Constraint):
    """Keep every point in ``points`` on the allowed side of planes nᵢᵀp ≤ oᵢ (m)."""

    kind = "half_space"
    priority = "workspace"
    default_gamma = -6.0  # m/s²

    def __init__(
        self,
        points: Sequence[str] | str,
        normals: ArrayLike,
        offsets: ArrayLike,
        *,
        gamma: float | None = None,
    ) -> None:
        self.gamma = gamma
        self.points = _point_names(points)
        normal = as_matrix(np.atleast_2d(normals), "normals", cols=3)
        norms = np.linalg.norm(normal, axis=1)
        if (norms < 1e-12).any():
            raise InvalidInputError(f"normals: expected non-zero vectors, got {normal.tolist()}")
        self.normals = normal / norms[:, None]
        self.offsets = as_vector(np.atleast_1d(offsets), "offsets", normal.shape[0]) / norms
        self._labels = tuple(
            f"plane[{k}]@{p}" for p in self.points for k in range(self.normals.shape[0])
        )

    @property
    def labels(self) -> tuple[str, ...]:
        return self._labels

    def rows(self, state: RobotState, t: float) -> KinematicRows:
        index = state.point_rows(self.points)
        p = state.positions[index]  # (P, 3)
        J = state.jacobians[index]  # (P, 3, n)
        jdot_qdot = state.jdot_qdot[index]
        n_hat = self.normals  # (K, 3)
        c = (n_hat @ J).reshape(-1, state.n)  # (P·K, n)
        c_dot = (n_hat @ state.jacobian_dots[index]).reshape(-1, state.n)
        return KinematicRows(
            y=(p @ n_hat.T - self.offsets).ravel(),
            ydot=c @ state.qdot,
            c=c,
            d=(jdot_qdot @ n_hat.T).ravel(),
            relative_degree=np.full(c.shape[0], 2, dtype=np.int64),
            c_dot=c_dot,
        )


class Box(HalfSpaces):
    """Keep every point inside the axis-aligned box lower ≤ p ≤ upper (m); ±inf = open side."""

    def __init__(
        self,
        points: Sequence[str] | str,
        lower: ArrayLike,
        upper: ArrayLike,
        *,
        gamma: float | None = None,
    ) -> None:
        low = np.asarray(lower, dtype=np.float64)
        high = np.asarray(upper, dtype=np.float64)
        if low.shape != (3,) or high.shape != (3,) or np.isnan(low).any() or np.isnan(high).any():
            raise InvalidInputError(
                f"lower/upper: expected two 3-vectors, got {lower!r}, {upper!r}"
            )
        if (low >= high).any():
            raise InvalidInputError(
                f"box: expected lower < upper on every axis, got {low} and {high}"
            )
        eye = np.eye(3)
        normals, offsets = [], []
        for axis in range(3):
            if np.isfinite(high[axis]):
                normals.append(eye[axis])
                offsets.append(high[axis])
            if np.isfinite(low[axis]):
                normals.append(-eye[axis])
                offsets.append(-low[axis])
        if not normals:
            raise InvalidInputError("box: every side is open, so there is nothing to constrain")
        super().__init__(points, normals, offsets, gamma=gamma)


class InsideCylinder(Constraint):
    """Keep every point in ``points`` inside the vertical cylinder of ``radius`` (m) whose
    axis passes through ``axis`` = (x, y) (m): ‖S(p − a)‖ ≤ R, one row per point, as
    y = (‖S(p − a)‖² − R²)/(2R) (module doc; γ in m/s², as for ‖S(p − a)‖ − R at the surface).

    ``priority`` is the fallback level of its rows (:data:`PRIORITY_LEVELS`): ``"workspace"``
    by default; ``"keep_out"`` for a cylinder that keeps points where a human cannot come
    (PandaHuman-v0's retreat rows stand in for those points' sphere rows).
    """

    kind = "cylinder"
    priority = "workspace"
    default_gamma = -6.0  # m/s²

    def __init__(
        self,
        points: Sequence[str] | str,
        radius: float,
        axis: ArrayLike = (0.0, 0.0),
        *,
        gamma: float | None = None,
        priority: str = "workspace",
    ) -> None:
        self.gamma = gamma
        self.points = _point_names(points)
        self.radius = require_real(radius, "radius", low=0.0, low_open=True, unit="m")
        self.axis = as_vector(axis, "axis", 2)
        self.priority = PRIORITY_LEVELS[require_priority(priority, "priority")]
        self._labels = tuple(f"cylinder@{p}" for p in self.points)
        self._degree = np.full(len(self.points), 2, dtype=np.int64)
        self._degree.flags.writeable = False

    @property
    def labels(self) -> tuple[str, ...]:
        return self._labels

    def rows(self, state: RobotState, t: float) -> KinematicRows:
        index = state.point_rows(self.points)
        J = state.jacobians[index, :2]  # (P, 2, n): the horizontal rows
        J_dot = state.jacobian_dots[index, :2]
        delta = state.positions[index, :2] - self.axis  # (P, 2)
        p_dot = J @ state.qdot  # (P, 2)
        scale = 1.0 / self.radius
        c = np.einsum("pj,pjn->pn", delta, J) * scale
        return KinematicRows(
            y=((delta * delta).sum(axis=1) - self.radius**2) * 0.5 * scale,
            ydot=(delta * p_dot).sum(axis=1) * scale,
            c=c,
            d=((delta * state.jdot_qdot[index, :2]).sum(axis=1) + (p_dot * p_dot).sum(axis=1))
            * scale,
            relative_degree=self._degree,
            c_dot=(np.einsum("pj,pjn->pn", p_dot, J) + np.einsum("pj,pjn->pn", delta, J_dot))
            * scale,
        )


class CartesianSpeedLimit(Constraint):
    """‖ṗ‖ ≤ v_max (m/s) for each point, relative degree 1."""

    kind = "speed"
    priority = "speed"
    relative_degree = 1
    default_gamma = -10.0  # m/s²

    def __init__(
        self, points: Sequence[str] | str, max_speed: float, *, gamma: float | None = None
    ) -> None:
        self.gamma = gamma
        self.points = _point_names(points)
        speed = float(max_speed)
        if not np.isfinite(speed) or speed <= 0.0:
            raise InvalidInputError(
                f"max_speed: expected a finite speed > 0 m/s, got {max_speed!r}"
            )
        self.max_speed = speed
        self._labels = tuple(f"speed@{p}" for p in self.points)

    @property
    def labels(self) -> tuple[str, ...]:
        return self._labels

    def rows(self, state: RobotState, t: float) -> KinematicRows:
        index = state.point_rows(self.points)
        J = state.jacobians[index]  # (P, 3, n)
        jdot_qdot = state.jdot_qdot[index]
        p_dot = J @ state.qdot
        speed = np.linalg.norm(p_dot, axis=1)
        moving = speed >= 1e-9
        u = np.where(moving[:, None], p_dot / np.where(moving, speed, 1.0)[:, None], 0.0)
        return KinematicRows(
            y=speed - self.max_speed,
            ydot=np.zeros(len(self.points)),
            c=np.einsum("pj,pjn->pn", u, J),
            d=np.einsum("pj,pj->p", u, jdot_qdot),
            relative_degree=np.ones(len(self.points), dtype=np.int64),
        )
