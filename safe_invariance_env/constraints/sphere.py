"""Moving spheres around robot points, eq. (44)–(46): y = c_r − ‖p − c_m(t)‖ ≤ 0.

Every listed robot point is kept outside every sphere (P points × S spheres rows), as the
paper suggests for covering a whole human body with several spheres. With
Δ = p − c_m, ρ = ‖Δ‖, u = Δ/ρ and w = ṗ − ċ_m:

    ẏ = −uᵀw,    ÿ = −uᵀ(p̈ − c̈_m) − (‖w‖² − (uᵀw)²)/ρ,   p̈ = J q̈ + J̇q̇,

so c = −uᵀJ and d = −uᵀ(J̇q̇ − c̈_m) − (‖w‖² − (uᵀw)²)/ρ (relative degree 2).

At p = c_m (ρ < 1e-9 m) the direction is undefined; the row then uses u = +z and drops
the curvature term, and y = c_r reports the deepest possible violation.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env._jit import kernel
from safe_invariance_env.constraints.base import (
    CompiledRows,
    Constraint,
    Disturbance,
    KinematicRows,
    point_velocity,
)
from safe_invariance_env.constraints.motions import StaticCenters
from safe_invariance_env.core.validation import InvalidInputError, as_vector, require_real
from safe_invariance_env.robots.model import RobotState
from safe_invariance_env.type_aliases import FloatArray

SphereCenters = Callable[[float], tuple[ArrayLike, ArrayLike, ArrayLike]]
"""t ↦ (c, ċ, c̈), each of shape (S, 3) (or (3,) for one sphere), in m, m/s, m/s²."""

_COINCIDENT = 1e-9
_UP = np.array([0.0, 0.0, 1.0])


#: Two times closer than this (relative, s) are one time for note_centers.
_SAME_TIME = 1e-12
#: Two answers for one time differing by less than this (relative, m) are the same.
_ROUND_OFF = 1e-9


def static_centers(centers: ArrayLike) -> SphereCenters:
    """Sphere centres that do not move (a :class:`~.motions.StaticCenters`, which compiled
    env steps evaluate without returning to Python)."""
    return StaticCenters(centers)


def _optional_bound(value: float | None, name: str, unit: str) -> float | None:
    if value is None:
        return None
    return require_real(value, name, low=0.0, low_open=True, what="None or a bound", unit=unit)


def _cylinder(value: ArrayLike) -> FloatArray:
    cylinder = as_vector(value, "free_cylinder", 3)
    if cylinder[2] <= 0.0:
        raise InvalidInputError(
            f"free_cylinder: expected (x, y, R) in m with R > 0, got {cylinder.tolist()}"
        )
    cylinder.flags.writeable = False
    return cylinder


#: Where the exact-chain check takes a sphere's centres one physics step ahead from.
PREDICTIONS = ("model", "measured")


class MovingSpheres(Constraint):
    """Keep robot ``points`` outside spheres of ``radii`` whose centres follow ``centers``.

    ``max_speed`` (m/s) and ``max_acceleration`` (m/s²) declare bounds on every centre's
    ‖ċ‖ and ‖c̈‖ that the guarantee assumes (docs/guarantee.md); the shield's premise
    monitor reports a centre that exceeds them or jumps between physics steps. None: not
    declared, not monitored.

    ``free_cylinder`` = (x, y, R) (m) declares that the spheres never enter the vertical
    cylinder of radius R around the axis through (x, y): ‖S(c_s − a)‖ ≥ R + r_s for every
    sphere s at all times (S the horizontal projection). Points that an
    :class:`~safe_invariance_env.constraints.InsideCylinder` keeps inside it are then
    clear of every sphere without rows of their own (docs/guarantee.md §5); the premise
    monitor reports a sphere that enters it (``"human_in_cylinder"``). None: not declared.

    ``prediction`` says where the exact-chain check (docs/guarantee.md §4) takes the centres
    one physics step ahead from: ``"model"`` (default) calls ``centers(t + Δt)``, for a
    simulated or replayed motion whose future is known (premise P5′); ``"measured"`` never
    asks ``centers`` for a time ahead — a sensor has only the present — and bounds the next
    output instead: with ‖c̈‖ ≤ a = ``max_acceleration`` over the step,
    ‖c(t + Δt) − c − Δt ċ‖ ≤ ½ a Δt², and y = r − ‖p − c‖ is 1-Lipschitz in c, so
    y(t + Δt) ≤ r − ‖p⁺ − (c + Δt ċ)‖ + ½ a Δt² (it needs ``max_acceleration``).
    """

    kind = "sphere"
    priority = "keep_out"
    #: m/s². The paper uses −18 for its one sphere; the Panda's torque limits cannot produce
    #: that Cartesian deceleration in most poses while a human also accelerates.
    default_gamma = -6.0

    def __init__(
        self,
        points: Sequence[str],
        centers: SphereCenters,
        radii: ArrayLike,
        *,
        gamma: float | None = None,
        max_speed: float | None = None,
        max_acceleration: float | None = None,
        prediction: str = "model",
        free_cylinder: ArrayLike | None = None,
    ) -> None:
        self.gamma = gamma
        self.max_speed = _optional_bound(max_speed, "max_speed", "m/s")
        self.max_acceleration = _optional_bound(max_acceleration, "max_acceleration", "m/s²")
        if prediction not in PREDICTIONS:
            raise InvalidInputError(
                f"prediction: expected one of {PREDICTIONS}, got {prediction!r}"
            )
        if prediction == "measured" and self.max_acceleration is None:
            raise InvalidInputError(
                "prediction='measured': the next-step bound needs max_acceleration (m/s²), got None"
            )
        self.prediction = prediction
        if isinstance(points, str) or not points:
            raise InvalidInputError(f"points: expected a non-empty list of names, got {points!r}")
        self.points = tuple(points)
        self.radii = as_vector(np.atleast_1d(radii), "radii")
        if (self.radii <= 0.0).any():
            raise InvalidInputError(
                f"radii: expected every radius > 0 m, got {self.radii.tolist()}"
            )
        if not callable(centers):
            raise InvalidInputError(f"centers: expected a callable t -> (c, ċ, c̈), got {centers!r}")
        self.centers = centers
        self.free_cylinder = None if free_cylinder is None else _cylinder(free_cylinder)
        # The latest answers of ``centers`` (t, c), for the P5′ monitor (note_centers).
        self._answers: list[tuple[float, FloatArray]] = []
        self.answer_changed = False
        count = self.radii.shape[0]
        self._labels = tuple(f"sphere[{s}]@{p}" for p in self.points for s in range(count))
        self._degree = np.full(len(self._labels), 2, dtype=np.int64)
        self._degree.flags.writeable = False

    @property
    def labels(self) -> tuple[str, ...]:
        return self._labels

    def sphere_states(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(c, ċ, c̈) of shape (S, 3) at time t, checked."""
        count = self.radii.shape[0]
        states: Any = self.centers(t)
        if (  # fast path: the checks below, for arrays that already have the right form
            type(states) is tuple
            and len(states) == 3
            and all(
                type(v) is np.ndarray and v.dtype == np.float64 and v.shape == (count, 3)
                for v in states
            )
        ):
            c, c_dot, c_ddot = states
            if np.isfinite(c.sum() + c_dot.sum() + c_ddot.sum()):
                self.note_centers(t, c)
                return c, c_dot, c_ddot
        arrays = tuple(np.asarray(v, dtype=np.float64) for v in states)
        if (
            len(arrays) != 3
            or any(v.size != 3 * count for v in arrays)
            or not np.isfinite(arrays[0].sum() + arrays[1].sum() + arrays[2].sum())
        ):
            raise InvalidInputError(
                f"centers({t}): expected (c, ċ, c̈), each {count} finite 3-vectors, got {states!r}"
            )
        c, c_dot, c_ddot = (v.reshape(count, 3) for v in arrays)
        self.note_centers(t, c)
        return c, c_dot, c_ddot

    def note_centers(self, t: float, c: FloatArray) -> None:
        """Remember what ``centers`` answered for time t (s); with ``prediction="model"``,
        set ``answer_changed`` if it answered the same time differently before — the
        exact-chain check then trusted a c(t + Δt) that was not the motion's (P5′ broken:
        e.g. a sensor that returns the present whatever time it is asked for)."""
        if self.prediction != "model":
            return
        for then, before in self._answers:
            if abs(t - then) <= _SAME_TIME * (1.0 + abs(t)):
                scale = 1.0 + float(np.abs(before).max(initial=0.0))
                if float(np.abs(c - before).max(initial=0.0)) > _ROUND_OFF * scale:
                    self.answer_changed = True
                return
        self._answers = [*self._answers[-1:], (t, c.copy())]

    def forget_centers(self) -> None:
        """Forget the answers (a new episode: the same times come again)."""
        self._answers = []
        self.answer_changed = False

    def next_values(self, state: RobotState, t: float, dt: float) -> FloatArray:
        """y at t + dt (s) for the predicted ``state``; with ``prediction="measured"`` the
        bound r − ‖p⁺ − (c + dt ċ)‖ + ½ a dt² from the centres measured at t (class doc)."""
        if self.prediction == "model":
            return self.rows(state, t + dt).y
        center, center_dot, _ = self.sphere_states(t)
        ahead = center + dt * center_dot
        p = state.positions[state.point_rows(self.points)]
        distance = np.linalg.norm(p[:, None, :] - ahead, axis=2)  # (P, S)
        assert self.max_acceleration is not None  # required for "measured"
        return (self.radii - distance).ravel() + 0.5 * self.max_acceleration * dt * dt

    def disturbance_effect(
        self, state: RobotState, t: float, disturbance: Disturbance
    ) -> FloatArray:
        """y = r − ‖p − c‖: |d²y/ds²| ≤ ‖J e‖²/ρ + ‖∇²p[e, e]‖ along q⁺ + s e, with
        ρ ≥ ‖p⁺ − c‖ − ‖J e‖ there, and |dy/ds| ≤ ‖J e‖; the first-order part is
        ‖∇y(q⁺) M̃⁻¹‖₂ δ, or ‖J_p M̃⁻¹‖₂ δ with ``prediction="measured"``, whose centre at
        t + Δt is known only within a ball (Disturbance)."""
        spheres = self.radii.shape[0]
        motion = np.repeat(disturbance.motion(self.points), spheres)
        bend = np.repeat(disturbance.bend(self.points), spheres)
        if self.prediction == "model":
            rows = self.rows(state, t + disturbance.dt)
            first, y_next = disturbance.first_order(rows.c), rows.y
        else:
            J = state.jacobians[state.point_rows(self.points)]
            first = np.repeat(disturbance.point_first_order(J), spheres)
            y_next = self.next_values(state, t, disturbance.dt)
        near = np.tile(self.radii, len(self.points)) - y_next - motion  # ρ's lower bound
        with np.errstate(divide="ignore"):
            second = np.where(near > 0.0, motion * motion / near, np.inf) + bend
        return first + disturbance.remainder(second, motion)

    def rows(self, state: RobotState, t: float) -> KinematicRows:
        center, center_dot, center_ddot = self.sphere_states(t)
        index = state.point_rows(self.points)
        p = state.positions[index]  # (P, 3)
        J = state.jacobians[index]  # (P, 3, n)
        jdot_qdot = state.jdot_qdot[index]  # (P, 3)
        J_dot = state.jacobian_dots[index]  # (P, 3, n)
        p_dot = J @ state.qdot  # (P, 3)
        delta = p[:, None, :] - center  # (P, S, 3)
        distance = np.sqrt((delta * delta).sum(axis=2))  # (P, S)
        coincident = distance < _COINCIDENT
        if coincident.any():
            distance_safe = np.where(coincident, 1.0, distance)
            u = np.where(coincident[..., None], _UP, delta / distance_safe[..., None])
        else:
            distance_safe = distance
            u = delta / distance[..., None]
        w = p_dot[:, None, :] - center_dot  # (P, S, 3)
        u_w = (u * w).sum(axis=2)
        curvature = ((w * w).sum(axis=2) - u_w * u_w) / distance_safe
        if coincident.any():
            curvature[coincident] = 0.0
        c = -(u @ J)  # (P, S, n)
        u_dot = (w - u_w[..., None] * u) / distance_safe[..., None]  # (P, S, 3)
        c_dot = -(u_dot @ J + u @ J_dot)
        d = -(u * (jdot_qdot[:, None, :] - center_ddot)).sum(axis=2) - curvature
        rows = distance.size
        return KinematicRows(
            y=(self.radii - distance).ravel(),
            ydot=-u_w.ravel(),
            c=c.reshape(rows, state.n),
            d=d.ravel(),
            relative_degree=self._degree,
            c_dot=c_dot.reshape(rows, state.n),
        )

    def compiled_data(
        self, point_row: Mapping[str, int], first_sphere: int
    ) -> tuple[list[int], list[float]]:
        """ints: P, S, the first sphere, the P point rows; values: the S radii."""
        rows = [point_row[p] for p in self.points]
        return [len(rows), self.radii.shape[0], first_sphere, *rows], self.radii.tolist()

    @classmethod
    def example(cls, points: Sequence[str], lower: FloatArray, upper: FloatArray) -> Constraint:
        """Two moving spheres beside the arm."""
        return cls(points, _example_centers, [0.15, 0.1])


def _example_centers(t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    c = np.array([[0.45, 0.2 * np.sin(t), 0.45], [0.3, -0.3, 0.7 + 0.1 * t]])
    c_dot = np.array([[0.0, 0.2 * np.cos(t), 0.0], [0.0, 0.0, 0.1]])
    c_ddot = np.array([[0.0, -0.2 * np.sin(t), 0.0], [0.0, 0.0, 0.0]])
    return c, c_dot, c_ddot


@kernel
def _sphere_rows(row, ints, values, inputs, out):
    """:meth:`MovingSpheres.rows` compiled: y = c_r − ‖p − c_m‖, ẏ = −uᵀw, c = −uᵀJ, (44)–(46).

    The 3-vectors are scalars: every array here is a view of one workspace, so values kept
    in arrays would be reloaded after each store to c.
    """
    jacobians, jacobian_dots, positions = inputs.jacobians, inputs.jacobian_dots, inputs.positions
    jdot_qdot, centers, c, c_dot = inputs.jdot_qdot, inputs.centers, out.c, out.c_dot
    n = inputs.qdot.shape[0]
    count_points, count_spheres, first_sphere = ints[0], ints[1], ints[2]
    p_dot = np.empty(3)
    for pp in range(count_points):
        point = ints[3 + pp]
        point_velocity(jacobians, point, inputs.qdot, p_dot)
        v0, v1, v2 = p_dot[0], p_dot[1], p_dot[2]
        for s in range(count_spheres):
            sphere = first_sphere + s
            delta0 = positions[point, 0] - centers[0, sphere, 0]
            delta1 = positions[point, 1] - centers[0, sphere, 1]
            delta2 = positions[point, 2] - centers[0, sphere, 2]
            distance = np.sqrt(delta0 * delta0 + delta1 * delta1 + delta2 * delta2)
            coincident = distance < _COINCIDENT
            if coincident:  # direction undefined: +z, no curvature term
                safe, u0, u1, u2 = 1.0, 0.0, 0.0, 1.0
            else:
                safe = distance
                u0, u1, u2 = delta0 / distance, delta1 / distance, delta2 / distance
            w0 = v0 - centers[1, sphere, 0]
            w1 = v1 - centers[1, sphere, 1]
            w2 = v2 - centers[1, sphere, 2]
            u_w = u0 * w0 + u1 * w1 + u2 * w2
            curvature = 0.0
            if not coincident:
                curvature = ((w0 * w0 + w1 * w1 + w2 * w2) - u_w * u_w) / safe
            ud0, ud1, ud2 = (w0 - u_w * u0) / safe, (w1 - u_w * u1) / safe, (w2 - u_w * u2) / safe
            for i in range(n):
                j0, j1, j2 = jacobians[point, 0, i], jacobians[point, 1, i], jacobians[point, 2, i]
                jd0 = jacobian_dots[point, 0, i]
                jd1 = jacobian_dots[point, 1, i]
                jd2 = jacobian_dots[point, 2, i]
                c[row, i] = -(u0 * j0 + u1 * j1 + u2 * j2)
                c_dot[row, i] = -(
                    (ud0 * j0 + ud1 * j1 + ud2 * j2) + (u0 * jd0 + u1 * jd1 + u2 * jd2)
                )
            toward = (
                u0 * (jdot_qdot[point, 0] - centers[2, sphere, 0])
                + u1 * (jdot_qdot[point, 1] - centers[2, sphere, 1])
                + u2 * (jdot_qdot[point, 2] - centers[2, sphere, 2])
            )
            out.d[row] = -toward - curvature
            out.y[row] = values[s] - distance
            out.ydot[row] = -u_w
            row += 1


@kernel
def _sphere_values(row, ints, values, inputs, y):
    """y = c_r − ‖p − c_m‖ of every row (compiled)."""
    positions, centers = inputs.positions, inputs.centers
    for pp in range(ints[0]):
        point = ints[3 + pp]
        for s in range(ints[1]):
            sphere = ints[2] + s
            delta0 = positions[point, 0] - centers[0, sphere, 0]
            delta1 = positions[point, 1] - centers[0, sphere, 1]
            delta2 = positions[point, 2] - centers[0, sphere, 2]
            y[row] = values[s] - np.sqrt(delta0 * delta0 + delta1 * delta1 + delta2 * delta2)
            row += 1


MovingSpheres.compiled_rows = CompiledRows(_sphere_rows, _sphere_values, sphere_centers=True)
