"""The shield without gym: robot model + constraints + invariance control → τ_c.

    tau_c = shield(t, q, q̇, τ_nominal, τ_ext_measured).tau

Per call: one model evaluation, one stacking of all constraint rows (y, ẏ, a, b), the
pseudo-input bounds z_c (sampled or paper law), and one torque problem (36) with the
torque bounds. Nothing here knows about Gymnasium.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from safe_invariance_env.constraints.base import Constraint, ConstraintRows, ConstraintSet
from safe_invariance_env.core.controller import InvarianceController, InvarianceStep
from safe_invariance_env.core.invariance import Mode, Plant
from safe_invariance_env.core.solvers import DEFAULT_SOLVER
from safe_invariance_env.core.torque_problem import LinearRows
from safe_invariance_env.core.validation import InvalidInputError, require_nonnegative_scalar
from safe_invariance_env.robots.model import RobotModel, RobotState

FloatArray = NDArray[np.float64]

#: γ per constraint kind (units of y/s^r). The paper uses −18 m/s² for its sphere; the
#: Panda's torque limits cannot produce that Cartesian deceleration in most poses while
#: also following a human that accelerates, so the default is gentler (see README).
DEFAULT_GAMMA: dict[str, float] = {
    "sphere": -6.0,  # m/s²
    "half_space": -6.0,  # m/s²
    "joint_position": -4.0,  # rad/s²; −8 left shoulder joints without the torque to brake
    "joint_velocity": -20.0,  # rad/s² (r = 1: the rate at which an excess speed is removed)
    "speed": -10.0,  # m/s²
    "custom": -5.0,
}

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


class TorqueShield:
    """Invariance control for a robot model and a set of constraints.

    Args:
        model: a robot model (``evaluate(q, q̇, points)``).
        constraints: constraint objects; their ``kind`` selects γ.
        gamma: one γ < 0 for every row, or a mapping kind → γ overriding DEFAULT_GAMMA.
        mode: ``"sampled"`` (default) or ``"paper"``.
        dt: control period Δt in s (the physics step).
        solver: torque-problem solver name.
        tau_min, tau_max: torque bounds in N·m (required: a shield must know its limits).
        disturbance_bound: δ ≥ 0 on unmeasured external joint torque, ‖·‖₂ in N·m.
        drift: bound ρ ≥ 0 on how fast each row's pseudo input changes during a step.
        lyapunov: optional Theorem 3 row from the nominal controller.
        plant: ``"continuous"`` (real robot) or ``"semi_implicit_euler"`` (MuJoCo's Euler).
    """

    def __init__(
        self,
        model: RobotModel,
        constraints: Sequence[Constraint],
        *,
        tau_min: ArrayLike,
        tau_max: ArrayLike,
        gamma: float | Mapping[str, float] | None = None,
        mode: Mode = "sampled",
        dt: float = 1e-3,
        solver: str = DEFAULT_SOLVER,
        disturbance_bound: float = 0.0,
        drift: float = 0.0,
        lyapunov: LyapunovRow | None = None,
        plant: Plant = "continuous",
    ) -> None:
        self.model = model
        self.constraints = ConstraintSet(constraints)
        if not self.constraints.constraints:
            raise InvalidInputError("constraints: a shield needs at least one constraint")
        self.gamma = self._row_gammas(gamma)
        degrees = self._relative_degrees()
        self.controller = InvarianceController(
            self.gamma,
            degrees,
            mode=mode,
            dt=dt,
            solver=solver,
            tau_min=tau_min,
            tau_max=tau_max,
            drift=require_nonnegative_scalar(drift, "drift"),
            plant=plant,
        )
        self.disturbance_bound = require_nonnegative_scalar(disturbance_bound, "disturbance_bound")
        second = self.controller.relative_degree == 2
        euler = plant == "semi_implicit_euler" and mode == "sampled"
        self._lead = 2.0 * dt if euler else 0.0
        self._tau_reach = np.maximum(
            np.abs(np.asarray(tau_min, dtype=float)), np.abs(np.asarray(tau_max, dtype=float))
        )
        self._euler_correction = (
            np.where(second, 0.5 * dt * dt, 0.0)
            if plant == "semi_implicit_euler" and mode == "sampled"
            else None
        )
        self.lyapunov = lyapunov
        self.dt = float(dt)
        # Constants of _euler_chain, computed once: rows keep their degrees for life.
        self._second_order = second
        self._ydot_shift = (
            None if self._euler_correction is None else self._euler_correction / self.dt
        )

    def _row_gammas(self, gamma: float | Mapping[str, float] | None) -> FloatArray:
        table = dict(DEFAULT_GAMMA)
        if isinstance(gamma, Mapping):
            unknown = sorted(set(gamma) - set(table))
            if unknown:
                raise InvalidInputError(
                    f"gamma: unknown constraint kind(s) {unknown}; kinds: {sorted(table)}"
                )
            table.update(gamma)
        values = []
        for constraint in self.constraints.constraints:
            if constraint.kind not in table:
                raise InvalidInputError(
                    f"gamma: no γ for constraint kind {constraint.kind!r}; pass gamma={{...}}"
                )
            value = table[constraint.kind] if not isinstance(gamma, int | float) else gamma
            values.extend([float(value)] * len(constraint.labels))
        return np.array(values)

    def _relative_degrees(self) -> NDArray[np.int64]:
        return np.concatenate(
            [
                np.full(len(c.labels), c.relative_degree, dtype=np.int64)
                for c in self.constraints.constraints
            ]
        )

    def _euler_chain(self, rows: ConstraintRows) -> tuple[FloatArray, FloatArray]:
        """(y, ẏ) of the discrete chain that a nonlinear output follows under Euler.

        With H = ∇²h, one step gives ẏ⁺ = ẏ + Δt(c q̈ + d) + 2Δt² ċ q̈ (the rows carry
        c + 2Δt ċ, ConstraintSet lead) and y⁺ = y + Δt ẏ⁺ − ½Δt² κ − Δt³ ċ q̈, κ = d (the
        velocity terms of ÿ). So y moves by Δt u per step with u = ẏ⁺ − ½Δt κ: the chain's
        velocity is u, not ẏ. Feeding u (and not only a one-step shift of y) keeps the
        invariance function consistent over the whole braking manoeuvre; a y-shift alone let
        the arm drift 1 mm into a sphere while braking at γ. The τ-dependent Δt³ ċ q̈ is
        bounded over the torque box, |ċ M⁻¹| τ_max + |ċ M⁻¹ (τ_ext − C q̇ − g)|.
        """
        assert self._ydot_shift is not None
        # κ changes along the manoeuvre that Φ extrapolates (for a sphere it falls with the
        # relative speed, and changes sign): u = ẏ⁺ − ½Δt κ with today's κ > 0 promises a
        # shorter stopping distance than the arm will have once κ has fallen. Using
        # ẏ + ½Δt |κ| never promises that (found by a failing adversarial episode: κ went
        # 7 → 0 m/s² while braking at γ and the arm ended 1.5 mm inside the shield sphere).
        ydot = rows.ydot + self._ydot_shift * np.abs(rows.d)
        y = rows.y
        if rows.a_dot is not None and rows.b_dot is not None:
            reach = np.abs(rows.a_dot) @ self._tau_reach + np.abs(rows.b_dot)
            y = y + np.where(self._second_order, self.dt**3 * reach, 0.0)
        return y, ydot

    @property
    def points(self) -> tuple[str, ...]:
        """Robot points the constraints need."""
        return self.constraints.points

    def __call__(
        self,
        t: float,
        q: ArrayLike,
        qdot: ArrayLike,
        tau_nominal: ArrayLike,
        tau_external: ArrayLike | None = None,
    ) -> ShieldStep:
        """Corrected torque at time t (s) for the state (q, q̇) and nominal torque (N·m)."""
        state = self.model.evaluate(q, qdot, self.points)
        return self.from_state(state, t, tau_nominal, tau_external)

    def from_state(
        self,
        state: RobotState,
        t: float,
        tau_nominal: ArrayLike,
        tau_external: ArrayLike | None = None,
    ) -> ShieldStep:
        """As :meth:`__call__`, for a state the caller has already evaluated."""
        start = time.perf_counter()
        tau_no = np.asarray(tau_nominal, dtype=np.float64)
        rows = self.constraints.rows(state, t, tau_external, self.disturbance_bound, self._lead)
        extra = None if self.lyapunov is None else self.lyapunov(state, t, tau_no)
        y, ydot = rows.y, rows.ydot
        if self._ydot_shift is not None:
            y, ydot = self._euler_chain(rows)
        control = self.controller(y, ydot, rows.a, rows.b, tau_no, extra)
        return ShieldStep(control.tau, tau_no, control, rows, time.perf_counter() - start)
