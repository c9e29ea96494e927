"""Joint position limits (relative degree 2) and joint velocity limits (relative degree 1).

Position: y = q_i − q_max,i ≤ 0 and y = q_min,i − q_i ≤ 0, with ÿ = ±q̈_i (c = ±e_i, d = 0).
Velocity: y = q̇_i − v_max,i ≤ 0 and y = −v_max,i − q̇_i ≤ 0, with ẏ = ±q̈_i.
Rows are made only for finite limits.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from safe_invariance_env._jit import kernel
from safe_invariance_env.constraints.base import (
    CompiledRows,
    Constraint,
    Disturbance,
    KinematicRows,
    require_gamma,
)
from safe_invariance_env.core.validation import InvalidInputError, require_vector
from safe_invariance_env.robots.model import RobotState
from safe_invariance_env.type_aliases import BoolArray, FloatArray, IntArray


def _limits(value: ArrayLike, name: str) -> FloatArray:
    return require_vector(value, name, finite=False)


# -- the compiled rows (kernels of the compiled backend, shield.compiled.registry) ---------


@kernel
def _signed_rows(row, ints, values, source, rate, out):
    """y = s x_j − bound, ẏ = s ẋ_j (x = ``source``, ẋ = ``rate``, or 0 where ``rate`` is
    empty), c = s e_j, ċ = 0, d = 0 of a block of signed joint rows."""
    count = ints[0]
    for r in range(count):
        joint, sign, bound = ints[1 + r], values[r], values[count + r]
        for i in range(out.c.shape[1]):
            out.c[row, i] = 0.0
            out.c_dot[row, i] = 0.0
        out.c[row, joint] = sign
        out.y[row] = sign * source[joint] - bound
        out.ydot[row] = sign * rate[joint] if rate.shape[0] else 0.0
        out.d[row] = 0.0
        row += 1


@kernel
def _signed_values(row, ints, values, source, y):
    """y = s x_j − bound of every row of a block of signed joint rows."""
    count = ints[0]
    for r in range(count):
        y[row] = values[r] * source[ints[1 + r]] - values[count + r]
        row += 1


@kernel
def _position_rows(row, ints, values, inputs, out):
    """:meth:`JointPositionLimits.rows` compiled: y = s q_j − bound, ẏ = s q̇_j (r = 2)."""
    _signed_rows(row, ints, values, inputs.q, inputs.qdot, out)


@kernel
def _position_values(row, ints, values, inputs, y):
    _signed_values(row, ints, values, inputs.q, y)


@kernel
def _velocity_rows(row, ints, values, inputs, out):
    """:meth:`JointVelocityLimits.rows` compiled: y = s q̇_j − bound, ẏ = 0 (r = 1)."""
    _signed_rows(row, ints, values, inputs.qdot, inputs.qdot[:0], out)


@kernel
def _velocity_values(row, ints, values, inputs, y):
    _signed_values(row, ints, values, inputs.qdot, y)


class _SignedJointRows(Constraint):
    """Rows s_k (x_j − bound_k) ≤ 0 on joint quantities x (q or q̇)."""

    def __init__(
        self, joints: FloatArray, signs: FloatArray, bounds: FloatArray, labels: Sequence[str]
    ):
        self._joints = joints.astype(np.int64)
        self._signs = signs
        self._bounds = bounds
        self._labels = tuple(labels)
        k = self._joints.shape[0]
        self._zeros = _frozen(np.zeros(k))
        self._degree = _frozen(np.full(k, self.relative_degree, dtype=np.int64))
        self._c_by_n: dict[int, FloatArray] = {}

    #: Per row, how far the guarantee's bound lies beyond the row's (set by a subclass with
    #: a preferred range or speed); None: every row is its own guarantee.
    _room: FloatArray | None = None

    def preference_room(self) -> FloatArray | None:
        """Per row, the guarantee's bound less the preferred one (units of x), or None."""
        return self._room

    @property
    def labels(self) -> tuple[str, ...]:
        return self._labels

    @property
    def joints(self) -> IntArray:
        """Joint index j of each row (read-only)."""
        return _frozen(self._joints.copy())

    @property
    def signs(self) -> FloatArray:
        """Sign s (±1) of each row (read-only)."""
        return _frozen(self._signs.copy())

    @property
    def bounds(self) -> FloatArray:
        """Bound of each row, y = s x_j − bound (read-only; rad, m, rad/s or m/s)."""
        return _frozen(self._bounds.copy())

    def compiled_data(
        self, point_row: Mapping[str, int], first_sphere: int
    ) -> tuple[list[int], list[float]]:
        """ints: k, the k joints; values: the k signs, the k bounds."""
        joints = self._joints.tolist()
        return [len(joints), *joints], [*self._signs.tolist(), *self._bounds.tolist()]

    def disturbance_effect(
        self, state: RobotState, t: float, disturbance: Disturbance
    ) -> FloatArray:
        """y = ±q_j − bound or ±q̇_j − bound is linear in the state, so τ_u raises z_k by
        exactly ±e_jᵀ M̃⁻¹ τ_u ≤ ‖e_jᵀ M̃⁻¹‖₂ δ: no second-order part."""
        return disturbance.first_order(self._c(state.n))

    def _c(self, n: int) -> FloatArray:
        """±e_j rows for n joints; constant, so built once per n (read-only)."""
        c = self._c_by_n.get(n)
        if c is None:
            c = np.zeros((self._joints.shape[0], n))
            c[np.arange(self._joints.shape[0]), self._joints] = self._signs
            c = self._c_by_n[n] = _frozen(c)
        return c


def _frozen(array: NDArray) -> NDArray:
    array.flags.writeable = False
    return array


#: rad (or m): a joint this close to its physical stop counts as held by it.
AT_STOP = 1e-3


class JointPositionLimits(_SignedJointRows):
    """q_min ≤ q ≤ q_max (rad or m), one row per finite bound, relative degree 2.

    ``gamma`` (rad/s² or m/s²) is the braking deceleration every row assumes;
    ``joint_gamma`` maps joint names to their own, for joints whose torque budget differs
    (docs/guarantee.md §5: the Panda's shoulder carries the arm's weight). ``stops``
    (lower, upper) are the joints' physical range ends, where the simulator or the robot
    stops the joint whatever the torque (the rows sit inside them by a margin): a row whose
    joint is within :data:`AT_STOP` of its stop is :meth:`rows_at_stop`, and an infeasible
    step's fallback plans with that joint held there (:meth:`physical_bounds`).
    ``preferred`` (lower, upper), inside ``lower``/``upper``, puts the rows there as a
    preference: the shield keeps the joints inside it while it can, and where that leaves
    no torque for more important rows (a human sphere) the fallback lets them use the room
    up to ``lower``/``upper``, the guarantee (:meth:`preference_room`).
    """

    kind = "joint_position"
    priority = "joint_position"
    compiled_rows = CompiledRows(_position_rows, _position_values, unit_rows=True)
    #: rad/s²; at −8 the Panda's shoulder joints often lack the torque to brake in time.
    default_gamma = -4.0

    def __init__(
        self,
        lower: ArrayLike,
        upper: ArrayLike,
        joint_names: Sequence[str] | None = None,
        *,
        gamma: float | None = None,
        joint_gamma: Mapping[str, float] | None = None,
        stops: tuple[ArrayLike, ArrayLike] | None = None,
        preferred: tuple[ArrayLike, ArrayLike] | None = None,
    ):
        self.gamma = gamma
        low, high = _limits(lower, "lower"), _limits(upper, "upper")
        if low.shape != high.shape:
            raise InvalidInputError(
                f"lower/upper: expected equal shapes, got {low.shape} and {high.shape}"
            )
        if (low > high).any():
            bad = np.flatnonzero(low > high)
            raise InvalidInputError(
                f"joint position limits: lower > upper at joints {bad.tolist()} "
                f"(lower={low[bad].tolist()}, upper={high[bad].tolist()})"
            )
        names = list(joint_names) if joint_names is not None else [str(i) for i in range(low.size)]
        up, down = np.flatnonzero(np.isfinite(high)), np.flatnonzero(np.isfinite(low))
        signs = np.concatenate([np.ones(up.size), -np.ones(down.size)])
        guarantee = np.concatenate([high[up], -low[down]])
        bounds = guarantee
        if preferred is not None:
            bounds = self._signed_preferred(preferred, low, high, up, down)
        super().__init__(
            joints=np.concatenate([up, down]),
            signs=signs,
            bounds=bounds,
            labels=[f"q_max[{names[j]}]" for j in up] + [f"q_min[{names[j]}]" for j in down],
        )
        room = guarantee - bounds
        self._room = _frozen(room) if (room > 0.0).any() else None
        if joint_gamma is not None and not isinstance(joint_gamma, Mapping):
            raise InvalidInputError(
                f"joint_gamma: expected a mapping joint name → γ < 0, got {joint_gamma!r}"
            )
        unknown = sorted(set(joint_gamma or ()) - set(names))
        if unknown:
            raise InvalidInputError(f"joint_gamma: unknown joint(s) {unknown}; joints: {names}")
        self._joint_gamma = {
            names.index(name): require_gamma(value, f"joint_gamma[{name!r}]")
            for name, value in (joint_gamma or {}).items()
        }
        self._stops = None if stops is None else self._signed_stops(stops, low, high)

    @classmethod
    def example(cls, points: Sequence[str], lower: FloatArray, upper: FloatArray) -> Constraint:
        """Rows a tenth of the range inside the limits, with a preferred range inside them."""
        inset = 0.1 * (upper - lower)
        return cls(lower + inset, upper - inset, preferred=(lower + 2 * inset, upper - 2 * inset))

    @staticmethod
    def _signed_preferred(
        preferred: tuple[ArrayLike, ArrayLike],
        low: FloatArray,
        high: FloatArray,
        up: IntArray,
        down: IntArray,
    ) -> FloatArray:
        """s · preferred bound of each row, checked to lie inside [low, high] and ordered."""
        if not isinstance(preferred, tuple | list) or len(preferred) != 2:
            raise InvalidInputError(f"preferred: expected (lower, upper), got {preferred!r}")
        p_low = require_vector(preferred[0], "preferred[0]", low.size, finite=False)
        p_high = require_vector(preferred[1], "preferred[1]", high.size, finite=False)
        bad = (
            (p_low < low)
            | (p_high > high)
            | (p_low > p_high)
            | (np.isfinite(p_low) != np.isfinite(low))
            | (np.isfinite(p_high) != np.isfinite(high))
        )
        if bad.any():
            raise InvalidInputError(
                f"preferred: expected lower <= preferred lower <= preferred upper <= upper "
                f"(finite where the limits are), limits ({low.tolist()}, {high.tolist()}), "
                f"got ({p_low.tolist()}, {p_high.tolist()})"
            )
        return np.concatenate([p_high[up], -p_low[down]])

    def _signed_stops(
        self, stops: tuple[ArrayLike, ArrayLike], low: FloatArray, high: FloatArray
    ) -> FloatArray:
        """s · stop of each row: the upper stop for q_max rows, −(lower stop) for q_min."""
        if not isinstance(stops, tuple | list) or len(stops) != 2:
            raise InvalidInputError(f"stops: expected (lower, upper), got {stops!r}")
        lower = require_vector(stops[0], "stops[0]", low.size, finite=False)
        upper = require_vector(stops[1], "stops[1]", high.size, finite=False)
        if (lower > low).any() or (upper < high).any():
            raise InvalidInputError(
                f"stops: expected the physical range ends outside the rows' limits, got "
                f"stops ({lower.tolist()}, {upper.tolist()}) for limits "
                f"({low.tolist()}, {high.tolist()})"
            )
        return np.where(self._signs > 0, upper[self._joints], -lower[self._joints])

    def rows_at_stop(self, q: FloatArray) -> BoolArray:
        """Rows whose joint is within :data:`AT_STOP` of its stop (none without ``stops``)."""
        if self._stops is None:
            return np.zeros(self._joints.shape[0], dtype=bool)
        return self._signs * q[self._joints] >= self._stops - AT_STOP

    def physical_bounds(self, q: FloatArray, qdot: FloatArray, dt: float) -> FloatArray:
        """s q̈ ≤ 0 for a joint at its stop: it cannot accelerate past it."""
        return np.where(self.rows_at_stop(q), 0.0, np.inf)

    @property
    def row_gammas(self) -> FloatArray:
        gamma = self.gamma
        return np.array([self._joint_gamma.get(int(j), gamma) for j in self._joints])

    def rows(self, state: RobotState, t: float) -> KinematicRows:
        s, j = self._signs, self._joints
        return KinematicRows(
            y=s * state.q[j] - self._bounds,
            ydot=s * state.qdot[j],
            c=self._c(state.n),
            d=self._zeros,
            relative_degree=self._degree,
        )


class JointVelocityLimits(_SignedJointRows):
    """|q̇_i| ≤ v_max,i (rad/s or m/s), two rows per finite limit, relative degree 1.

    ``actuator_limit`` is the speed the motors cannot exceed (the rows sit inside it by a
    margin): an infeasible step's fallback plans no speed beyond it
    (:meth:`physical_bounds`), as a real actuator would not follow such a plan.
    ``preferred_limit`` (≤ ``limit``) puts the rows at those speeds as a preference: the
    shield keeps them while it can, and where that leaves no torque for the other rows the
    fallback relaxes them to ``limit``, the guarantee (:meth:`preference_room`).
    """

    kind = "joint_velocity"
    priority = "speed"
    relative_degree = 1
    compiled_rows = CompiledRows(_velocity_rows, _velocity_values, unit_rows=True)
    #: rad/s² (r = 1: the rate at which an excess speed is removed).
    default_gamma = -20.0

    def __init__(
        self,
        limit: ArrayLike,
        joint_names: Sequence[str] | None = None,
        *,
        gamma: float | None = None,
        actuator_limit: ArrayLike | None = None,
        preferred_limit: ArrayLike | None = None,
    ):
        self.gamma = gamma
        v_max = _limits(limit, "limit")
        if (v_max <= 0.0).any():
            raise InvalidInputError(
                f"limit: expected every velocity limit > 0, got {v_max.tolist()}"
            )
        guarantee = v_max
        if preferred_limit is not None:
            preferred = require_vector(preferred_limit, "preferred_limit", v_max.size, finite=False)
            if (
                (preferred <= 0.0)
                | (preferred > v_max)
                | (np.isfinite(preferred) != np.isfinite(v_max))
            ).any():
                raise InvalidInputError(
                    f"preferred_limit: expected speeds in (0, limit] (finite where the limit "
                    f"is), limit {v_max.tolist()}, got {preferred.tolist()}"
                )
            v_max = preferred
        names = (
            list(joint_names) if joint_names is not None else [str(i) for i in range(v_max.size)]
        )
        finite = np.flatnonzero(np.isfinite(v_max))
        super().__init__(
            joints=np.concatenate([finite, finite]),
            signs=np.concatenate([np.ones(finite.size), -np.ones(finite.size)]),
            bounds=np.concatenate([v_max[finite], v_max[finite]]),
            labels=[f"v_max[{names[j]}]" for j in finite] + [f"v_min[{names[j]}]" for j in finite],
        )
        room = (guarantee - v_max)[self._joints]
        self._room = _frozen(room) if (room > 0.0).any() else None
        self._actuator = None
        if actuator_limit is not None:
            actuator = require_vector(actuator_limit, "actuator_limit", v_max.size, finite=False)
            if (actuator < guarantee).any():
                raise InvalidInputError(
                    f"actuator_limit: expected speeds ≥ the rows' limits {guarantee.tolist()}, "
                    f"got {actuator.tolist()}"
                )
            self._actuator = actuator[self._joints]

    @classmethod
    def example(cls, points: Sequence[str], lower: FloatArray, upper: FloatArray) -> Constraint:
        """Speed rows at 1.5 rad/s with a preferred 1 rad/s."""
        return cls(np.full(lower.shape, 1.5), preferred_limit=np.full(lower.shape, 1.0))

    def physical_bounds(self, q: FloatArray, qdot: FloatArray, dt: float) -> FloatArray:
        """s q̈ ≤ (v_act − s q̇)/Δt: no speed beyond the actuator's at the next step."""
        if self._actuator is None:
            return np.full(self._joints.shape[0], np.inf)
        return (self._actuator - self._signs * qdot[self._joints]) / dt

    def rows(self, state: RobotState, t: float) -> KinematicRows:
        s, j = self._signs, self._joints
        return KinematicRows(
            y=s * state.qdot[j] - self._bounds,
            ydot=self._zeros,
            c=self._c(state.n),
            d=self._zeros,
            relative_degree=self._degree,
        )
