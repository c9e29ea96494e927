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

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env._jit import kernel
from safe_invariance_env.constraints.base import (
    PRIORITY_LEVELS,
    CompiledRows,
    Constraint,
    Disturbance,
    KinematicRows,
    point_velocity,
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

#: m/s: a point slower than this is at rest (its speed row's direction is undefined).
_AT_REST = 1e-9


def _point_names(points: Sequence[str] | str) -> tuple[str, ...]:
    names = (points,) if isinstance(points, str) else tuple(points)
    if not names:
        raise InvalidInputError("points: expected at least one point name, got none")
    return names


# -- the compiled rows (kernels of the compiled backend, shield.compiled.registry) ---------


@kernel
def _half_space_rows(row, ints, values, inputs, out):
    """:meth:`HalfSpaces.rows` compiled: y = nᵀp − o, c = nᵀJ, d = nᵀJ̇q̇ (relative degree 2)."""
    jacobians, jacobian_dots, positions = inputs.jacobians, inputs.jacobian_dots, inputs.positions
    jdot_qdot, q_dot, c, c_dot = inputs.jdot_qdot, inputs.qdot, out.c, out.c_dot
    n = q_dot.shape[0]
    count_points, count_planes = ints[0], ints[1]
    for pp in range(count_points):
        point = ints[2 + pp]
        for plane in range(count_planes):
            n0, n1, n2 = values[3 * plane], values[3 * plane + 1], values[3 * plane + 2]
            rate = 0.0
            for i in range(n):
                ci = (
                    n0 * jacobians[point, 0, i]
                    + n1 * jacobians[point, 1, i]
                    + n2 * jacobians[point, 2, i]
                )
                c[row, i] = ci
                c_dot[row, i] = (
                    n0 * jacobian_dots[point, 0, i]
                    + n1 * jacobian_dots[point, 1, i]
                    + n2 * jacobian_dots[point, 2, i]
                )
                rate += ci * q_dot[i]
            height = positions[point, 0] * n0 + positions[point, 1] * n1 + positions[point, 2] * n2
            out.y[row] = height - values[3 * count_planes + plane]
            out.ydot[row] = rate
            out.d[row] = (
                jdot_qdot[point, 0] * n0 + jdot_qdot[point, 1] * n1 + jdot_qdot[point, 2] * n2
            )
            row += 1


@kernel
def _half_space_values(row, ints, values, inputs, y):
    """y = nᵀp − o of every row (compiled)."""
    positions, planes = inputs.positions, ints[1]
    for pp in range(ints[0]):
        point = ints[2 + pp]
        for plane in range(planes):
            height = (
                positions[point, 0] * values[3 * plane]
                + positions[point, 1] * values[3 * plane + 1]
                + positions[point, 2] * values[3 * plane + 2]
            )
            y[row] = height - values[3 * planes + plane]
            row += 1


@kernel
def _cylinder_rows(row, ints, values, inputs, out):
    """:meth:`InsideCylinder.rows` compiled: y = (‖Δ‖² − R²)/(2R), c = ΔᵀJ/R,
    d = (ΔᵀJ̇q̇ + ‖Sṗ‖²)/R, Δ = S(p − a)."""
    jacobians, jacobian_dots, positions = inputs.jacobians, inputs.jacobian_dots, inputs.positions
    jdot_qdot, q_dot, c, c_dot = inputs.jdot_qdot, inputs.qdot, out.c, out.c_dot
    n = q_dot.shape[0]
    axis0, axis1, radius = values[0], values[1], values[2]
    scale = 1.0 / radius
    p_dot = np.empty(3)
    for pp in range(ints[0]):
        point = ints[1 + pp]
        point_velocity(jacobians, point, q_dot, p_dot)
        v0, v1 = p_dot[0], p_dot[1]
        delta0 = positions[point, 0] - axis0
        delta1 = positions[point, 1] - axis1
        for i in range(n):
            j0, j1 = jacobians[point, 0, i], jacobians[point, 1, i]
            c[row, i] = (delta0 * j0 + delta1 * j1) * scale
            c_dot[row, i] = (
                (v0 * j0 + v1 * j1)
                + (delta0 * jacobian_dots[point, 0, i] + delta1 * jacobian_dots[point, 1, i])
            ) * scale
        toward = delta0 * jdot_qdot[point, 0] + delta1 * jdot_qdot[point, 1]
        out.d[row] = (toward + (v0 * v0 + v1 * v1)) * scale
        out.y[row] = ((delta0 * delta0 + delta1 * delta1) - radius * radius) * 0.5 * scale
        out.ydot[row] = (delta0 * v0 + delta1 * v1) * scale
        row += 1


@kernel
def _cylinder_values(row, ints, values, inputs, y):
    """y = (‖S(p − a)‖² − R²)/(2R) of every row (compiled)."""
    positions = inputs.positions
    for pp in range(ints[0]):
        point = ints[1 + pp]
        delta0 = positions[point, 0] - values[0]
        delta1 = positions[point, 1] - values[1]
        square, radius = delta0 * delta0 + delta1 * delta1, values[2]
        y[row] = (square - radius * radius) * 0.5 * (1.0 / radius)
        row += 1


@kernel
def _speed_rows(row, ints, values, inputs, out):
    """:meth:`CartesianSpeedLimit.rows` compiled: y = ‖ṗ‖ − v_max, c = ûᵀJ, d = ûᵀJ̇q̇
    (relative degree 1)."""
    jacobians, jdot_qdot, q_dot, c, c_dot = (
        inputs.jacobians, inputs.jdot_qdot, inputs.qdot, out.c, out.c_dot
    )  # fmt: skip
    n = q_dot.shape[0]
    p_dot = np.empty(3)
    for pp in range(ints[0]):
        point = ints[1 + pp]
        point_velocity(jacobians, point, q_dot, p_dot)
        speed = np.sqrt(p_dot[0] * p_dot[0] + p_dot[1] * p_dot[1] + p_dot[2] * p_dot[2])
        scale = speed if speed >= _AT_REST else 1.0
        moving = speed >= _AT_REST
        u0 = p_dot[0] / scale if moving else 0.0
        u1 = p_dot[1] / scale if moving else 0.0
        u2 = p_dot[2] / scale if moving else 0.0
        for i in range(n):
            c[row, i] = (
                u0 * jacobians[point, 0, i]
                + u1 * jacobians[point, 1, i]
                + u2 * jacobians[point, 2, i]
            )
            c_dot[row, i] = 0.0
        out.d[row] = u0 * jdot_qdot[point, 0] + u1 * jdot_qdot[point, 1] + u2 * jdot_qdot[point, 2]
        out.y[row] = speed - values[0]
        out.ydot[row] = 0.0
        row += 1


@kernel
def _speed_values(row, ints, values, inputs, y):
    """y = ‖J(q⁺) v⁺‖ − v_max of every row (compiled)."""
    p_dot = np.empty(3)
    for pp in range(ints[0]):
        point_velocity(inputs.jacobians, ints[1 + pp], inputs.qdot, p_dot)
        speed = np.sqrt(p_dot[0] * p_dot[0] + p_dot[1] * p_dot[1] + p_dot[2] * p_dot[2])
        y[row] = speed - values[0]
        row += 1


class HalfSpaces(Constraint):
    """Keep every point in ``points`` on the allowed side of planes nᵢᵀp ≤ oᵢ (m)."""

    kind = "half_space"
    priority = "workspace"
    default_gamma = -6.0  # m/s²
    compiled_rows = CompiledRows(_half_space_rows, _half_space_values)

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

    def disturbance_effect(
        self, state: RobotState, t: float, disturbance: Disturbance
    ) -> FloatArray:
        """y = nᵀp − o with ‖n‖ = 1: d²y/ds² = nᵀ∇²p[e, e], |dy/ds| ≤ ‖J e‖ (Disturbance)."""
        planes = self.normals.shape[0]
        first = disturbance.first_order(self.rows(state, t + disturbance.dt).c)
        bend = np.repeat(disturbance.bend(self.points), planes)
        motion = np.repeat(disturbance.motion(self.points), planes)
        return first + disturbance.remainder(bend, motion)

    def compiled_data(
        self, point_row: Mapping[str, int], first_sphere: int
    ) -> tuple[list[int], list[float]]:
        """ints: P, K, the P point rows; values: the K unit normals (3 each), the K offsets."""
        rows = [point_row[p] for p in self.points]
        planes = self.normals.shape[0]
        return [len(rows), planes, *rows], [*self.normals.ravel().tolist(), *self.offsets.tolist()]

    @classmethod
    def example(cls, points: Sequence[str], lower: FloatArray, upper: FloatArray) -> Constraint:
        """A table below and a slanted wall beside the arm."""
        return cls(points, [[0.0, 0.0, -1.0], [1.0, 1.0, 0.0]], [-0.2, 0.9])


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

    @classmethod
    def example(cls, points: Sequence[str], lower: FloatArray, upper: FloatArray) -> Constraint:
        """A box with one open side around the arm."""
        return cls(points, [-0.9, -0.9, 0.05], [0.9, np.inf, 1.2])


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
    compiled_rows = CompiledRows(_cylinder_rows, _cylinder_values)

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

    def disturbance_effect(
        self, state: RobotState, t: float, disturbance: Disturbance
    ) -> FloatArray:
        """y = (‖s‖² − R²)/(2R), s = S(p − a): d²y/ds² = (‖S J e‖² + s·S∇²p[e, e])/R and
        |dy/ds| ≤ ‖s‖ ‖J e‖/R, with ‖s‖ ≤ ‖s(q⁺)‖ + ‖J e‖ on the segment (Disturbance)."""
        motion, bend = disturbance.motion(self.points), disturbance.bend(self.points)
        offset = state.positions[state.point_rows(self.points), :2] - self.axis
        far = np.linalg.norm(offset, axis=1) + motion
        first = disturbance.first_order(self.rows(state, t + disturbance.dt).c)
        return first + disturbance.remainder(
            (motion * motion + far * bend) / self.radius, far * motion / self.radius
        )

    def compiled_data(
        self, point_row: Mapping[str, int], first_sphere: int
    ) -> tuple[list[int], list[float]]:
        """ints: P, the P point rows; values: axis x, axis y, radius."""
        rows = [point_row[p] for p in self.points]
        return [len(rows), *rows], [*self.axis.tolist(), self.radius]

    @classmethod
    def example(cls, points: Sequence[str], lower: FloatArray, upper: FloatArray) -> Constraint:
        """A cylinder beside the base axis."""
        return cls(points, 0.5, (0.1, -0.05))


class CartesianSpeedLimit(Constraint):
    """‖ṗ‖ ≤ v_max (m/s) for each point, relative degree 1."""

    kind = "speed"
    priority = "speed"
    relative_degree = 1
    default_gamma = -10.0  # m/s²
    compiled_rows = CompiledRows(_speed_rows, _speed_values, next_jacobians=True)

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
        moving = speed >= _AT_REST
        u = np.where(moving[:, None], p_dot / np.where(moving, speed, 1.0)[:, None], 0.0)
        return KinematicRows(
            y=speed - self.max_speed,
            ydot=np.zeros(len(self.points)),
            c=np.einsum("pj,pjn->pn", u, J),
            d=np.einsum("pj,pj->p", u, jdot_qdot),
            relative_degree=np.ones(len(self.points), dtype=np.int64),
        )

    def disturbance_effect(
        self, state: RobotState, t: float, disturbance: Disturbance
    ) -> FloatArray:
        """Relative degree 1, z = (y⁺ − y)/Δt with y = ‖J(q) v‖ − v_max: τ_u adds e/Δt to
        v⁺ and e to q⁺, and ‖J(q⁺ + e)(v⁺ + e/Δt)‖ − ‖J(q⁺) v⁺‖ ≤ ‖J(q⁺) e‖/Δt +
        ‖(J(q⁺ + e) − J(q⁺))(v⁺ + e/Δt)‖, in z units ‖J_p M̃⁻¹‖₂ δ + ēᵀΛ(|v⁺| + ē/Δt)/Δt
        (Disturbance)."""
        J = state.jacobians[state.point_rows(self.points)]
        w = np.abs(state.qdot) + disturbance.reach / disturbance.dt
        twist = disturbance.twist(self.points, w)
        return disturbance.point_first_order(J) + twist / disturbance.dt

    def compiled_data(
        self, point_row: Mapping[str, int], first_sphere: int
    ) -> tuple[list[int], list[float]]:
        """ints: P, the P point rows; values: v_max."""
        rows = [point_row[p] for p in self.points]
        return [len(rows), *rows], [self.max_speed]

    @classmethod
    def example(cls, points: Sequence[str], lower: FloatArray, upper: FloatArray) -> Constraint:
        """A speed limit of 0.4 m/s."""
        return cls(points, 0.4)
