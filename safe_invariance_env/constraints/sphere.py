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

from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env.constraints.base import Constraint, KinematicRows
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
    """Sphere centres that do not move."""
    c = np.atleast_2d(np.asarray(centers, dtype=np.float64))
    zeros = np.zeros_like(c)
    return lambda t: (c, zeros, zeros)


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
        states = self.centers(t)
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
        states = tuple(np.asarray(v, dtype=np.float64) for v in states)
        if (
            len(states) != 3
            or any(v.size != 3 * count for v in states)
            or not np.isfinite(states[0].sum() + states[1].sum() + states[2].sum())
        ):
            raise InvalidInputError(
                f"centers({t}): expected (c, ċ, c̈), each {count} finite 3-vectors, got {states!r}"
            )
        c, c_dot, c_ddot = (v.reshape(count, 3) for v in states)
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
