"""Constraint objects and their stacking into the rows of the torque problem.

Each constraint turns a :class:`~safe_invariance_env.robots.model.RobotState` and the time
into a block of :class:`KinematicRows`: output values y = h(x, η(t)) ≤ 0, their derivative
ẏ, a relative degree r, and the r-th derivative written as y^(r) = c q̈ + d. With the
robot dynamics q̈ = M⁻¹(τ + τ_ext − (C q̇ + g)) this is the I/O-linearisation (12):

    y^(r) = a τ + b,   a = c M⁻¹,   b = a (τ_ext − C q̇ − g) + d,

i.e. eqs. (14)–(17) with the torque error e_τ = −τ_ext. A bound δ on unmeasured external
joint torque, ‖τ_unmeasured‖₂ ≤ δ, adds the robust margin ‖a‖ δ to b (docs/guarantee.md, P3).
:class:`ConstraintSet` does that for all blocks with one solve against M.
"""

from __future__ import annotations

import functools
from abc import ABC, abstractmethod
from collections import namedtuple
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env._jit import kernel
from safe_invariance_env.core.robust import UnmodelledTorque
from safe_invariance_env.core.torque_problem import LinearRows
from safe_invariance_env.core.validation import (
    InvalidInputError,
    as_vector,
    require_nonnegative_scalar,
    require_real,
)
from safe_invariance_env.robots.model import PointCurvature, RobotState
from safe_invariance_env.type_aliases import FloatArray, IntArray


@dataclass(frozen=True)
class Disturbance:
    """What unmeasured joint torque ‖τ_u‖₂ ≤ δ can do over one Euler step (P3).

    τ_u moves the step's end by v⁺ → v⁺ + e/Δt and q⁺ → q⁺ + e, e = Δt² M̃⁻¹ τ_u, so
    |e_i| ≤ ē_i = Δt² ‖(M̃⁻¹)_i‖₂ δ (:attr:`reach`). A row's
    :meth:`Constraint.disturbance_effect` bounds how much that raises its exact-chain input
    z_k (units y/s^r): a first-order part at the predicted state, ‖∇y(q⁺) M̃⁻¹‖₂ δ (all
    there is for rows linear in q), plus a second-order remainder from a point's
    :class:`~safe_invariance_env.robots.model.PointCurvature`: ‖J e‖ ≤ Lᵀē
    (:meth:`motion`) and ‖∇²p[e, e]‖ ≤ ēᵀΛē (:meth:`bend`) on the whole segment q⁺ + s e
    (docs/guarantee.md, P3).

    A model error adds τ_u within a set (``model_error``, a
    :class:`~safe_invariance_env.core.robust.UnmodelledTorque`, docs/guarantee.md P1′),
    whose effect on a row a = c M̃⁻¹ it bounds itself (``row_effect``, ``block_effect``);
    the reach and the first-order parts add both.

    Attributes:
        delta: δ, N·m. dt: Δt, s. mass_inverse: M̃⁻¹ (n, n) of the step (the model's
        M + Δt D at q_k). curvature: each robot point's PointCurvature. model_error: the
        model error's set, None without one.
    """

    delta: float
    dt: float
    mass_inverse: FloatArray
    curvature: Mapping[str, PointCurvature]
    model_error: UnmodelledTorque | None = None

    @functools.cached_property
    def reach(self) -> FloatArray:
        """ē (n,), rad: |e_i| ≤ Δt² (‖(M̃⁻¹)_i‖₂ δ + the model error's on row i of M̃⁻¹)."""
        inverse = self.mass_inverse
        out = self.delta * np.sqrt((inverse * inverse).sum(axis=1))
        if self.model_error is not None:
            out = out + self.model_error.row_effect(inverse)
        return self.dt * self.dt * out

    def first_order(self, c: FloatArray) -> FloatArray:
        """‖c_i M̃⁻¹‖₂ δ plus the model error's effect on c_i M̃⁻¹, per row c_i of ``c``."""
        product = c @ self.mass_inverse
        out = np.sqrt((product**2).sum(axis=1)) * self.delta
        if self.model_error is not None:
            out = out + self.model_error.row_effect(product)
        return out

    def point_first_order(self, jacobians: FloatArray) -> FloatArray:
        """‖J_p M̃⁻¹‖₂ δ plus the model error's on J_p M̃⁻¹ per point (any direction of the
        point's motion)."""
        blocks = [J @ self.mass_inverse for J in jacobians]
        out = np.array([np.linalg.norm(block, 2) for block in blocks]) * self.delta
        if self.model_error is not None:
            out = out + np.array([self.model_error.block_effect(block) for block in blocks])
        return out

    def motion(self, points: Sequence[str]) -> FloatArray:
        """Per point, Lᵀē ≥ ‖p(q⁺ + e) − p(q⁺)‖ and ≥ ‖J(q) e‖ on the segment (m)."""
        reach = self.reach
        return np.array([self.curvature[p].lengths @ reach for p in points])

    def bend(self, points: Sequence[str]) -> FloatArray:
        """Per point, ēᵀΛē ≥ ‖∇²p(q)[e, e]‖ on the segment (m)."""
        reach = self.reach
        return np.array([reach @ self.curvature[p].spread @ reach for p in points])

    def twist(self, points: Sequence[str], w: FloatArray) -> FloatArray:
        """Per point, ēᵀΛ|w| ≥ ‖(J(q⁺ + e) − J(q⁺)) w‖ (m/s for w in rad/s)."""
        reach, size = self.reach, np.abs(w)
        return np.array([reach @ self.curvature[p].spread @ size for p in points])

    def remainder(self, second: FloatArray, first: FloatArray) -> FloatArray:
        """A position row's remainder y(q⁺ + e) − y(q⁺) − ∇y(q⁺)·e in z units (y/s²):
        min(½ ``second``, 2 ``first``)/Δt², ``second`` bounding |d²y/ds²| along q⁺ + s e
        and ``first`` bounding |dy/ds| (Taylor, or |Δy| + |∇y·e| where the curvature has
        no useful bound, e.g. near a sphere's centre)."""
        return np.minimum(0.5 * second, 2.0 * first) / (self.dt * self.dt)


@dataclass(frozen=True, slots=True)
class KinematicRows:
    """k rows of one constraint: y, ẏ (k,), c (k, n), d (k,), relative degree r (k,).

    ``c_dot`` (k, n) is dc/dt at the current state (None: c is constant), used to carry
    c over one sample of a discrete plant.
    """

    y: FloatArray
    ydot: FloatArray
    c: FloatArray
    d: FloatArray
    relative_degree: IntArray
    c_dot: FloatArray | None = None


@dataclass(frozen=True, slots=True)
class ConstraintRows:
    """Stacked rows y^(r) = a τ + b of all constraints, ready for the math core.

    ``d`` is the part of y^(r) that does not depend on q̈ (the velocity terms of c q̈ + d);
    ``labels[i]`` names row i (e.g. ``"sphere[0]@ee"``).
    """

    y: FloatArray
    ydot: FloatArray
    a: FloatArray
    b: FloatArray
    relative_degree: IntArray
    labels: tuple[str, ...]
    d: FloatArray
    a_dot: FloatArray | None = None
    b_dot: FloatArray | None = None


RowInputs = namedtuple(
    "RowInputs", ["q", "qdot", "positions", "jacobians", "jacobian_dots", "jdot_qdot", "centers"]
)
"""What a compiled rows kernel reads: q, q̇ (n,); the block's robot points' p (k, 3), J and
J̇ (k, 3, n) and J̇q̇ (k, 3); the sphere centres c, ċ, c̈ (3, spheres, 3). A values kernel
gets the same at the predicted next state (J̇ and J̇q̇ then unused, J only where
``CompiledRows.next_jacobians``)."""

RowOutputs = namedtuple("RowOutputs", ["y", "ydot", "c", "c_dot", "d"])
"""Where a compiled rows kernel writes its rows: y, ẏ, d (m,) and c, ċ (m, n) of the stack."""


@dataclass(frozen=True)
class CompiledRows:
    """A constraint type's rows as compiled kernels, for the compiled shield backend.

    ``rows(first_row, ints, values, inputs, out)`` writes the block's rows of
    :class:`RowOutputs` from :class:`RowInputs`, as the type's numpy ``rows`` does;
    ``values(first_row, ints, values, inputs, y)`` writes only y, at the predicted state of
    the exact-chain check (``Constraint.next_values``). ``ints`` and ``values`` start at the
    block's own data, laid out by ``Constraint.compiled_data``. ``unit_rows``: every row's
    c is ±e_j of joint ``ints[1 + r]`` and ċ = 0 (the stacking then skips the product with
    M⁻¹). ``next_jacobians``: ``values`` needs J at the predicted state. ``sphere_centers``:
    the block reads sphere centres (its data then names its first sphere, see
    ``MovingSpheres.compiled_data``). The types that have compiled rows are listed in
    ``shield.compiled.registry``.
    """

    rows: Callable[..., None]
    values: Callable[..., None]
    unit_rows: bool = False
    next_jacobians: bool = False
    sphere_centers: bool = False


@kernel
def point_velocity(jacobians: Any, point: int, qdot: Any, out: Any) -> None:
    """ṗ = J q̇ of robot point ``point`` (m/s) into ``out`` (3,) (for compiled kernels)."""
    for j in range(3):
        total = 0.0
        for i in range(qdot.shape[0]):
            total += jacobians[point, j, i] * qdot[i]
        out[j] = total


#: Priority levels of the infeasible fallback, most important first: when no torque meets
#: every row, the fallback meets the levels in this order and gives up the least important
#: rows first (``core.solvers.minimum_violation_solution``, ``docs/guarantee.md`` §5).
PRIORITY_LEVELS: tuple[str, ...] = ("keep_out", "workspace", "joint_position", "speed")
#: The level of rows added beside the invariance rows (the Theorem 3 boundedness row).
EXTRA_ROW_PRIORITY = len(PRIORITY_LEVELS)


def require_priority(value: object, name: str) -> int:
    """A priority level's index from its name in :data:`PRIORITY_LEVELS`."""
    if isinstance(value, str) and value in PRIORITY_LEVELS:
        return PRIORITY_LEVELS.index(value)
    raise InvalidInputError(
        f"{name}: expected one of {list(PRIORITY_LEVELS)} (most important first), got {value!r}"
    )


def require_gamma(value: object, name: str) -> float:
    """γ as a float: any real number type (numpy scalars too), finite and < 0 (units y/s^r)."""
    return require_real(value, name, high=0.0, high_open=True, unit="y/s^r")


class Constraint(ABC):
    """A block of rows h_i(x, η(t)) ≤ 0 (negative inside the admissible set).

    Each constraint owns its γ < 0 (eq. (22)–(23): the deceleration, in units of y/s^r,
    that the invariance function assumes for its rows): the class default
    :attr:`default_gamma`, or the value given to :attr:`gamma` (every built-in
    constructor takes ``gamma=``). A subclass without a default must be given one.
    """

    #: Robot points (bodies, sites or frames) whose kinematics the rows need.
    points: tuple[str, ...] = ()
    #: Constraint type, a name for ``gamma={kind: ...}`` overrides and for reports.
    kind: str = "custom"
    #: Relative degree r of every row of the block (1: depends on q̇, 2: on q only).
    relative_degree: int = 2
    #: γ of this type's rows (units of y/s^r) when the constructor is given none.
    default_gamma: float | None = None
    #: Which rows an infeasible fallback gives up last (a name in :data:`PRIORITY_LEVELS`).
    priority: str = "keep_out"
    #: The type's rows as compiled kernels (None: computed in Python on every backend).
    compiled_rows: ClassVar[CompiledRows | None] = None

    def compiled_data(
        self, point_row: Mapping[str, int], first_sphere: int
    ) -> tuple[list[int], list[float]]:
        """The block's integers and reals for :attr:`compiled_rows` (``point_row``: each
        robot point's row in the kernels' point arrays; ``first_sphere``: where the block's
        spheres start in the centre arrays)."""
        raise NotImplementedError(f"{type(self).__name__} has no compiled rows")

    @classmethod
    def example(cls, points: Sequence[str], lower: FloatArray, upper: FloatArray) -> Constraint:
        """An instance on robot ``points`` of a model with joint limits ``lower``, ``upper``
        (rad), whose rows are neither trivially satisfied nor violated at the middle of the
        range; the parity tests of the compiled rows run on it (types with compiled rows
        must provide one)."""
        raise NotImplementedError(f"{cls.__name__} has no example")

    def preference_room(self) -> FloatArray | None:
        """Per row, how far y may rise above 0 before the true constraint behind the row is
        reached (units of y), or None if every row is its own guarantee. A row with room
        r > 0 is a *preference*: the shield keeps it while it can, and a step whose fallback
        relaxes it is still feasible if y − r ≤ 0 keeps Lemma 2's condition
        (docs/guarantee.md §5). Φ(y − r, ẏ) = Φ(y, ẏ) − r for both relative degrees (22)–(23),
        so the guarantee's invariant set contains the preference's."""
        return None

    @property
    def gamma(self) -> float:
        """γ < 0 of every row of the block (units of y/s^r)."""
        gamma = getattr(self, "_gamma", None)
        if gamma is None:
            gamma = type(self).default_gamma
        if gamma is None:
            name = type(self).__name__
            raise InvalidInputError(
                f"{name} (kind {self.kind!r}): no γ; set the class attribute "
                f"default_gamma = -5.0 (units of y/s^r), assign constraint.gamma = -5.0, "
                f"or pass gamma={{{self.kind!r}: -5.0}} to the shield"
            )
        return require_gamma(gamma, f"{type(self).__name__}.default_gamma")

    @gamma.setter
    def gamma(self, value: object) -> None:
        self._gamma = None if value is None else require_gamma(value, "gamma")

    def physical_bounds(self, q: FloatArray, qdot: FloatArray, dt: float) -> FloatArray:
        """Per row, the bound z_phys on ÿ (or ẏ for r = 1) that the world or the actuator
        enforces whatever the torque at joint positions ``q`` (rad) and speeds ``qdot``
        over a step of ``dt`` (s); ``+inf`` where there is none. None by default; joint
        rows that know their stops or actuator limits give them
        (:class:`~safe_invariance_env.constraints.JointPositionLimits`' ``stops``,
        :class:`~safe_invariance_env.constraints.JointVelocityLimits`' ``actuator_limit``).
        An infeasible step's fallback plans only what they allow."""
        return np.full(len(self.labels), np.inf)

    @property
    def row_gammas(self) -> FloatArray:
        """γ of each row (units of y/s^r): :attr:`gamma` for all, unless a subclass gives
        some rows their own (:class:`~safe_invariance_env.constraints.JointPositionLimits`'
        ``joint_gamma``)."""
        return np.full(len(self.labels), self.gamma)

    @property
    @abstractmethod
    def labels(self) -> tuple[str, ...]:
        """One name per row, fixed for the constraint's lifetime."""

    @abstractmethod
    def rows(self, state: RobotState, t: float) -> KinematicRows:
        """Rows at the robot state ``state`` and time ``t`` (s)."""

    def next_values(self, state: RobotState, t: float, dt: float) -> FloatArray:
        """y of every row one physics step ahead, for the exact-chain check
        (docs/guarantee.md §4): ``state`` is the predicted state at t + dt (s). By default
        the rows at t + dt; a constraint that cannot know its own future exactly returns an
        upper bound (e.g. :class:`~safe_invariance_env.constraints.sphere.MovingSpheres`
        with ``prediction="measured"``)."""
        return self.rows(state, t + dt).y

    @property
    def bounds_disturbance(self) -> bool:
        """Whether :meth:`disturbance_effect` is stated for this constraint."""
        return type(self).disturbance_effect is not Constraint.disturbance_effect

    def disturbance_effect(
        self, state: RobotState, t: float, disturbance: Disturbance
    ) -> FloatArray:
        """Per row, how much unmeasured torque within δ can raise the exact chain's input
        z_k over the step from t to t + Δt (units y/s^r; ``state``: the predicted state at
        t + Δt, as in :meth:`next_values`). A type without this cannot be used with
        ``disturbance_bound`` > 0: the shield refuses it (docs/guarantee.md, P3)."""
        raise NotImplementedError(f"{type(self).__name__} states no bound on its rows' curvature")


def required_points(constraints: Sequence[Constraint]) -> tuple[str, ...]:
    """Every point any constraint needs, each once, in first-use order."""
    return tuple(dict.fromkeys(p for constraint in constraints for p in constraint.points))


class ConstraintSet:
    """A fixed list of constraints, stacked into y^(r) = a τ + b once per state.

    Knows the robot points all constraints need (:attr:`points`, each once) and the row
    labels, so a shield evaluates the robot model once and stacks without re-deriving them.
    """

    def __init__(self, constraints: Sequence[Constraint]) -> None:
        self.constraints = tuple(constraints)
        for constraint in self.constraints:
            if not isinstance(constraint, Constraint):
                raise InvalidInputError(
                    f"constraints: expected Constraint objects, got {type(constraint).__name__}"
                )
        self.points = required_points(self.constraints)
        self._labels: tuple[str, ...] | None = None
        self._priorities: IntArray | None = None
        self._room = _stacked_room(self.constraints)

    @property
    def labels(self) -> tuple[str, ...]:
        """One name per stacked row."""
        if self._labels is None:
            self._labels = tuple(label for c in self.constraints for label in c.labels)
        return self._labels

    @property
    def priorities(self) -> IntArray:
        """Each row's priority level: its index in :data:`PRIORITY_LEVELS` (0 = given up last)."""
        if self._priorities is None:
            self._priorities = np.concatenate(
                [
                    np.full(len(c.labels), require_priority(c.priority, f"{c.kind}.priority"))
                    for c in self.constraints
                ]
            ).astype(np.int64)
        return self._priorities

    @property
    def preference_room(self) -> FloatArray | None:
        """Each stacked row's :meth:`Constraint.preference_room` (0 for rows that are their
        own guarantee), or None if no row has room."""
        return self._room

    def physical_rows(
        self, q: FloatArray, qdot: FloatArray, dt: float, a: FloatArray, b: FloatArray
    ) -> LinearRows | None:
        """The stacked rows ÿ = a τ + b that have a physical bound
        (:meth:`Constraint.physical_bounds`) as rows a τ ≤ z_phys − b; None if none has.
        For an infeasible step's fallback (``TorqueProblem.physical``)."""
        bound = np.concatenate([c.physical_bounds(q, qdot, dt) for c in self.constraints])
        rows = np.flatnonzero(np.isfinite(bound))
        return None if rows.size == 0 else LinearRows(a[rows], bound[rows] - b[rows])

    def values(self, state: RobotState, t: float) -> FloatArray:
        """y = h(x, η(t)) of every stacked row at ``state`` and time ``t`` (s)."""
        return np.concatenate([constraint.rows(state, t).y for constraint in self.constraints])

    def next_values(self, state: RobotState, t: float, dt: float) -> FloatArray:
        """Every stacked row's :meth:`Constraint.next_values` (``state`` predicted at t + dt)."""
        return np.concatenate([c.next_values(state, t, dt) for c in self.constraints])

    def disturbance_effect(
        self, state: RobotState, t: float, disturbance: Disturbance
    ) -> FloatArray:
        """Every stacked row's :meth:`Constraint.disturbance_effect`."""
        return np.concatenate(
            [c.disturbance_effect(state, t, disturbance) for c in self.constraints]
        )

    def without_disturbance_bounds(self) -> list[str]:
        """Names of the constraint types that state no :meth:`Constraint.disturbance_effect`."""
        return sorted({type(c).__name__ for c in self.constraints if not c.bounds_disturbance})

    def rows(
        self,
        state: RobotState,
        t: float,
        tau_external: ArrayLike | None = None,
        disturbance_bound: float = 0.0,
        c_lookahead: float = 0.0,
        model_error: UnmodelledTorque | None = None,
    ) -> ConstraintRows:
        """Stack all blocks into y^(r) = a τ + b.

        Args:
            state: robot state evaluated with at least :attr:`points`.
            t: time in s.
            tau_external: measured external joint torque τ_ext (n,), N·m, e.g. Jᵀ f from an
                F/T sensor (None = 0).
            disturbance_bound: δ ≥ 0 bounding ‖unmeasured external joint torque‖₂ (N·m).
            c_lookahead: s; use c + c_lookahead · ċ instead of c, and also return
                a_dot = ċ M⁻¹ and b_dot = a_dot (τ_ext − C q̇ − g). A semi-implicit Euler
                step of Δt moves ẏ by Δt (c q̈ + d) + 2Δt² ċ q̈ + O(Δt³) (c(q⁺) = c + Δt H v⁺,
                H = ∇²h symmetric): c_lookahead = 2Δt makes ẏ⁺ the simulator's own to second
                order.
            model_error: the unmodelled torque a model error allows (``shield.model_error``):
                b grows by its effect on each row's a (``UnmodelledTorque.row_effect``).
        """
        blocks = [constraint.rows(state, t) for constraint in self.constraints]
        n = state.n
        if blocks:
            y = np.concatenate([block.y for block in blocks])
            ydot = np.concatenate([block.ydot for block in blocks])
            d = np.concatenate([block.d for block in blocks])
            degree = np.concatenate([block.relative_degree for block in blocks])
            # c of every block, then (with a look-ahead) ċ of every block: one solve against M.
            matrices = [block.c for block in blocks]
            if c_lookahead:
                matrices += [
                    np.zeros((block.y.shape[0], n)) if block.c_dot is None else block.c_dot
                    for block in blocks
                ]
            c_all = np.concatenate(matrices)
        else:
            y = ydot = d = np.zeros(0)
            c_all = np.zeros((0, n))
            degree = np.zeros(0, dtype=np.int64)
        rows = y.shape[0]
        drive = -state.bias
        if tau_external is not None:
            drive = drive + as_vector(tau_external, "tau_external", n)
        a_dot = b_dot = None
        if not rows:
            a = c_all
        else:
            solved = state.solve_mass(c_all.T).T  # rows c M⁻¹ (M is symmetric)
            a = solved[:rows]
            if c_lookahead:
                a_dot = solved[rows:]
                a = a + c_lookahead * a_dot
                b_dot = a_dot @ drive
        b = a @ drive + d
        if disturbance_bound:
            delta = require_nonnegative_scalar(disturbance_bound, "disturbance_bound")
            b = b + delta * np.sqrt((a * a).sum(axis=1))
        elif disturbance_bound < 0:
            require_nonnegative_scalar(disturbance_bound, "disturbance_bound")
        if model_error is not None and rows:
            b = b + model_error.row_effect(a)
        return ConstraintRows(y, ydot, a, b, degree, self.labels, d, a_dot, b_dot)


def constraint_rows(
    constraints: Sequence[Constraint],
    state: RobotState,
    t: float,
    tau_external: ArrayLike | None = None,
    disturbance_bound: float = 0.0,
) -> ConstraintRows:
    """One-off :meth:`ConstraintSet.rows`; prefer a ConstraintSet in a control loop."""
    return ConstraintSet(constraints).rows(state, t, tau_external, disturbance_bound)


def _stacked_room(constraints: Sequence[Constraint]) -> FloatArray | None:
    """The constraints' preference room stacked row by row; None if none has any."""
    rooms = [c.preference_room() for c in constraints]
    if all(room is None for room in rooms):
        return None
    for c, room in zip(constraints, rooms, strict=True):
        if room is not None and np.shape(room) != (len(c.labels),):
            raise InvalidInputError(
                f"{type(c).__name__}.preference_room: expected shape ({len(c.labels)},), "
                f"got {np.shape(room)}"
            )
    stacked = np.concatenate(
        [
            np.zeros(len(c.labels)) if room is None else np.asarray(room, dtype=np.float64)
            for c, room in zip(constraints, rooms, strict=True)
        ]
    )
    wrong = np.flatnonzero(~(stacked >= 0.0) | ~np.isfinite(stacked))
    if wrong.size:
        raise InvalidInputError(
            f"preference_room: expected finite room >= 0 per row, got "
            f"{stacked[wrong].tolist()} at rows {wrong.tolist()}"
        )
    return stacked
