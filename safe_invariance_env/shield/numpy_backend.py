"""The shield's readable reference: one step in numpy, and the exact-chain check.

:class:`NumpyBackend` is what ``backend="numpy"`` runs, and what the compiled backend
(:mod:`~safe_invariance_env.shield.compiled`) mirrors kernel by kernel and hands the steps
it does not take (``ShieldStep.python_reason``).
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env.constraints.base import ConstraintRows, ConstraintSet, Disturbance
from safe_invariance_env.core.controller import InvarianceController, InvarianceStep
from safe_invariance_env.core.invariance import (
    EXACT_CHAIN_TOLERANCE,
    euler_pseudo_input,
    secant_extra,
)
from safe_invariance_env.core.solvers import (
    FEASIBILITY_TOL,
    TorqueSolution,
    solve_torque_problem,
)
from safe_invariance_env.core.torque_problem import assemble_unchecked
from safe_invariance_env.robots.model import PointCurvature, RobotModel, RobotState
from safe_invariance_env.shield.step import LyapunovRow, ShieldStep
from safe_invariance_env.type_aliases import BoolArray, FloatArray

if TYPE_CHECKING:
    from safe_invariance_env.core.robust import UnmodelledTorque
    from safe_invariance_env.shield.model_error import ModelErrorBound


class ChainHistory(Protocol):
    """Where the exact chain keeps (t_{k−1}, y_{k−1}) of the last checked step."""

    chain_history: tuple[float, FloatArray] | None


class NumpyBackend:
    """One shield step in numpy (:meth:`step`) and the exact-chain check
    (:meth:`exact_chain_step`), for the TorqueShield that owns the arguments.

    Args:
        model, constraints, controller: the shield's robot model, stacked constraints and
            invariance controller (γ, degrees, law, bounds, solver).
        dt: Δt (s); disturbance_bound: δ (N·m); lyapunov: the Theorem 3 row or None.
        model_error: the set a stated model error allows the unmodelled torque at a state
            and torque (``shield.model_error``), or None: the model is the plant (P1).
            Without the exact chain the rows carry the set over the whole torque box; with
            it (``checks_torque_bound``, set by the shield that checks the chain) the set at
            the nominal torque, and the check holds each torque it tries to that torque's
            own set, re-solving if needed.
        euler: the sampled law on the Euler plant (the chain of :meth:`euler_chain`).
        tau_reach: max(|τ_min|, |τ_max|) (N·m).
        chain_iterations: re-solves the exact-chain check may make.
    """

    def __init__(
        self,
        model: RobotModel,
        constraints: ConstraintSet,
        controller: InvarianceController,
        *,
        dt: float,
        disturbance_bound: float,
        lyapunov: LyapunovRow | None,
        euler: bool,
        tau_reach: FloatArray,
        chain_iterations: int,
        model_error: ModelErrorBound | None = None,
    ) -> None:
        self.model, self.constraints, self.controller = model, constraints, controller
        self.dt, self.disturbance_bound, self.lyapunov = dt, disturbance_bound, lyapunov
        self.model_error = model_error
        self.checks_torque_bound = False
        #: Each point's curvature bounds, which the exact chain needs when δ > 0 (P3);
        #: set by the shield that checks the chain.
        self.curvature: dict[str, PointCurvature] | None = None
        self._euler = euler
        self._c_lookahead = 2.0 * dt if euler else 0.0
        self._second_order = controller.relative_degree == 2
        self._ydot_shift = np.where(self._second_order, 0.5 * dt, 0.0)
        self._tau_reach = tau_reach
        self.exact_chain_iterations = chain_iterations
        self.chain_history: tuple[float, FloatArray] | None = None
        #: Whose (t, y) history the check continues: this backend's, or the compiled
        #: backend's when its kernels check the chain and hand a step to this one.
        self.history: ChainHistory = self

    @property
    def points(self) -> tuple[str, ...]:
        return self.constraints.points

    def euler_chain(self, rows: ConstraintRows) -> tuple[FloatArray, FloatArray]:
        """(y, ẏ) of the discrete chain that a nonlinear output follows under Euler.

        With H = ∇²h, one step gives ẏ⁺ = ẏ + Δt(c q̈ + d) + 2Δt² ċ q̈ (the rows carry
        c + 2Δt ċ, ConstraintSet's ``c_lookahead``) and y⁺ = y + Δt ẏ⁺ − ½Δt² κ − Δt³ ċ q̈,
        κ = d (the velocity terms of ÿ). So y moves by Δt u per step with u = ẏ⁺ − ½Δt κ:
        the chain's velocity is u, not ẏ, and Φ is evaluated on u so that it stays
        consistent over the whole braking manoeuvre, not only one step ahead. κ changes
        along that manoeuvre (for a sphere it falls with the relative speed and changes
        sign), so today's κ is replaced by its magnitude: ẏ + ½Δt |κ| ≥ u never promises a
        shorter stopping distance than a falling κ gives. The τ-dependent Δt³ ċ q̈ is
        bounded over the torque box, |ċ M⁻¹| τ_max + |ċ M⁻¹ (τ_ext − C q̇ − g)|.
        """
        ydot = rows.ydot + self._ydot_shift * np.abs(rows.d)
        y = rows.y
        if rows.a_dot is not None and rows.b_dot is not None:
            reach = np.abs(rows.a_dot) @ self._tau_reach + np.abs(rows.b_dot)
            y = y + np.where(self._second_order, self.dt**3 * reach, 0.0)
        return y, ydot

    def step(
        self,
        state: RobotState,
        t: float,
        tau_nominal: ArrayLike,
        tau_external: ArrayLike | None,
    ) -> ShieldStep:
        """The numpy backend's step (the reference the compiled kernels mirror)."""
        start = time.perf_counter()
        tau_no = np.asarray(tau_nominal, dtype=np.float64)
        unmodelled = self._model_error_bound(state, tau_external, tau_no)
        rows = self.constraints.rows(
            state, t, tau_external, self.disturbance_bound, self._c_lookahead, unmodelled
        )
        extra = None if self.lyapunov is None else self.lyapunov(state, t, tau_no)
        y, ydot = self.euler_chain(rows) if self._euler else (rows.y, rows.ydot)
        physical = self.constraints.physical_rows(state.q, state.qdot, self.dt, rows.a, rows.b)
        control = self.controller(y, ydot, rows.a, rows.b, tau_no, extra, physical)
        step = ShieldStep(control.tau, tau_no, control, rows, time.perf_counter() - start)
        step.unmodelled = unmodelled
        return step

    def _model_error_bound(
        self, state: RobotState, tau_external: ArrayLike | None, tau: FloatArray
    ) -> UnmodelledTorque | None:
        """The model error's set at ``state`` the rows carry (None without one): at ``tau``
        (N·m, clipped to the box) when the exact chain checks each torque against its own,
        else over the whole box."""
        if self.model_error is None:
            return None
        external = None if tau_external is None else np.asarray(tau_external, dtype=float)
        if not self.checks_torque_bound:
            return self.model_error(state, external)
        assert self.controller._bounds is not None, "a TorqueShield always has torque bounds"
        lower, upper = self.controller._bounds
        return self.model_error(state, external, np.clip(tau, lower, upper))

    # -- the exact chain (docs/guarantee.md §4) ----------------------------------------------

    def exact_chain_step(
        self,
        state: RobotState,
        t: float,
        tau_external: ArrayLike | None,
        step: ShieldStep,
        w: FloatArray | None = None,
    ) -> ShieldStep:
        """τ_c checked against the exact discrete chain of every row, re-solved if needed.

        With w_k = (y_k − y_{k−1})/Δt (ẏ at an episode's first step), the Euler plant's next
        state for τ is predicted exactly — q̈ = M̃⁻¹(τ + τ_ext − n), v⁺ = v + Δt q̈,
        q⁺ = q + Δt v⁺ — and y_{k+1} evaluated there at t + Δt. Its chain input
        z_k = (w_{k+1} − w_k)/Δt (degree 2; (y_{k+1} − y_k)/Δt for degree 1) must satisfy
        z_k + D ≤ z_c(y_k, w_k) (``euler_pseudo_input``), which is Lemma 2's condition
        itself; D = 0 for δ = 0, else the bound at the predicted state on what unmeasured
        torque can add to z_k, the rows' curvature included (``Constraint.disturbance_effect``,
        P3). If a row fails, its bound in (36) is lowered by the model error
        e = z_k + D − (a τ + b) (b holds ‖a‖₂ δ) and the problem solved again; if the check
        still fails
        after ``exact_chain_iterations`` re-solves, the step is
        reported infeasible (P4) with the failing rows. An infeasible first solve is
        reported as it is; if its fallback gave up only extra rows (Theorem 3's), its torque
        is still checked and re-solved like a feasible one, against the constraint rows.
        A preference row the fallback relaxed is checked against its guarantee, y − r ≤ 0
        (``preference_room`` r). ``w``: the chain velocities when the compiled kernel has
        already taken them (and moved the history on).
        """
        rows = step.rows
        w = self._chain_velocities(rows, t, w)
        tau_ext = np.zeros(state.n) if tau_external is None else np.asarray(tau_external, float)
        bounds = _ChainBounds.of(rows.y, w, self.controller, self.dt)
        extra = None if self.lyapunov is None else self.lyapunov(state, t, step.tau_nominal)
        external = tau_ext if tau_external is not None else None
        control, tau = step.control, step.tau
        unmodelled: UnmodelledTorque | None = None
        for attempt in range(self.exact_chain_iterations + 1):
            relaxed = np.zeros(rows.y.shape, dtype=bool)
            relaxed[control.solution.relaxed_rows] = True
            # a preference row the fallback relaxed is checked against its guarantee's bound
            checked = np.where(relaxed, bounds.z_g, bounds.z_c)
            tolerance = EXACT_CHAIN_TOLERANCE * (1.0 + np.abs(checked))
            z, after = self._chain_input(state, t, tau, tau_ext, rows.y, w)
            # the model error's set at the torque this attempt applies (P1′)
            if self.model_error is not None:
                unmodelled = self.model_error(state, external, tau)
            effect = (
                self.constraints.disturbance_effect(after, t, self._disturbance(state, unmodelled))
                if self.disturbance_bound or unmodelled is not None
                else 0.0
            )
            shortfall = z + effect - checked
            failing = shortfall > tolerance
            if not failing.any() or not _kept_every_constraint_row(control.solution):
                break
            if attempt == self.exact_chain_iterations:  # the model error did not settle
                unmet = dataclasses.replace(
                    control.solution,
                    feasible=False,
                    unmet_rows=np.flatnonzero(failing),
                    shortfall=shortfall[failing],
                )
                control = dataclasses.replace(control, solution=unmet)
                break
            # the model error of the linear rows a τ + b, whose b holds ‖a‖₂ δ: with δ > 0
            # the check's own bound on τ_u's effect takes that margin's place
            error = z + effect - (rows.a @ tau + rows.b)
            bounds.lower(failing, shortfall, error, checked, tolerance, relaxed, rows.b)
            solution = self._resolve(state, step, bounds, extra)
            control = InvarianceStep(solution, control.phi, bounds.bound, control.z_nominal)
            tau = solution.tau
        if control is step.control:
            step.unmodelled = unmodelled
            return step
        resolved = ShieldStep(control.tau, step.tau_nominal, control, rows, step.solve_time)
        resolved.unmodelled = unmodelled
        return resolved

    def _chain_velocities(self, rows: ConstraintRows, t: float, w: FloatArray | None) -> FloatArray:
        """w_k = (y_k − y_{k−1})/Δt if the history is from t − Δt, else ẏ (degree 1: ẏ), unless
        the compiled kernel took ``w`` already; y_k and t become the history."""
        if w is None:
            dt, history = self.dt, self.history.chain_history
            if history is not None and abs(t - dt - history[0]) <= 1e-9 * max(1.0, abs(t)):
                w = np.where(self._second_order, (rows.y - history[1]) / dt, rows.ydot)
            else:
                w = rows.ydot
        self.history.chain_history = (t, rows.y.copy())
        return w

    def _resolve(
        self, state: RobotState, step: ShieldStep, bounds: _ChainBounds, extra: Any
    ) -> TorqueSolution:
        """(36) again with the exact chain's lowered bounds (and guarantee bounds)."""
        rows, controller = step.rows, self.controller
        assert controller._bounds is not None, "a TorqueShield always has torque bounds"
        lower, upper = controller._bounds
        problem = assemble_unchecked(
            rows.a,
            rows.b,
            bounds.bound,
            step.tau_nominal,
            lower,
            upper,
            extra,
            controller.priority,
            self.constraints.physical_rows(state.q, state.qdot, self.dt, rows.a, rows.b),
            None if controller.preference_room is None else bounds.guarantee,
        )
        return solve_torque_problem(problem, controller.solver)

    def _chain_input(
        self,
        state: RobotState,
        t: float,
        tau: FloatArray,
        tau_ext: FloatArray,
        y: FloatArray,
        w: FloatArray,
    ) -> tuple[FloatArray, RobotState]:
        """z_k of every row's exact chain if τ is applied over the next Euler step, and the
        predicted state at t + Δt."""
        dt = self.dt
        qddot = np.linalg.solve(state.mass_matrix, tau + tau_ext - state.bias)
        v_next = state.qdot + dt * qddot
        q_next = state.q + dt * v_next
        after = self.model.evaluate(q_next, v_next, self.points)
        y_next = self.constraints.next_values(after, t, dt)
        z = np.where(self._second_order, ((y_next - y) / dt - w) / dt, (y_next - y) / dt)
        return z, after

    def _disturbance(self, state: RobotState, unmodelled: UnmodelledTorque | None) -> Disturbance:
        """What unmeasured torque within δ and a model error's set can do over the step
        from ``state`` (P3, P1′)."""
        assert self.curvature is not None, "δ > 0 or a model error needs the curvature"
        inverse = state.solve_mass(np.eye(state.n))  # the state's cached M̃⁻¹
        return Disturbance(self.disturbance_bound, self.dt, inverse, self.curvature, unmodelled)


@dataclasses.dataclass
class _ChainBounds:
    """The exact chain's bounds over its re-solves: z_c(y_k, w_k) per row and z_g at a
    preference row's guarantee (y − r), the bounds of (36) and of the guarantee rows now,
    and each row's bound and shortfall one attempt ago (for :func:`secant_extra`)."""

    z_c: FloatArray
    z_g: FloatArray
    preferred: BoolArray
    bound: FloatArray
    guarantee: FloatArray
    previous_bound: FloatArray
    previous_shortfall: FloatArray
    previously_relaxed: BoolArray

    @classmethod
    def of(
        cls, y: FloatArray, w: FloatArray, controller: InvarianceController, dt: float
    ) -> _ChainBounds:
        """The bounds of the first check (Δt = ``dt``, s)."""
        gamma, degree = controller.gamma, controller.relative_degree
        z_c = euler_pseudo_input(y, w, gamma, degree, dt)
        room = controller.preference_room
        preferred = np.zeros(z_c.shape, dtype=bool) if room is None else room > 0.0
        z_g = z_c if room is None else euler_pseudo_input(y - room, w, gamma, degree, dt)
        z_g = np.maximum(z_g, z_c)
        unknown = np.full(z_c.shape, np.nan)
        return cls(z_c, z_g, preferred, z_c, z_g, z_c, unknown, np.zeros(z_c.shape, dtype=bool))

    def lower(
        self,
        failing: BoolArray,
        shortfall: FloatArray,
        error: FloatArray,
        checked: FloatArray,
        tolerance: FloatArray,
        relaxed: BoolArray,
        b: FloatArray,
    ) -> None:
        """Lower every failing row's bound for the next re-solve.

        A failing row's bound is lowered by its model error e, by the check's own tolerance
        (so that the next τ lands inside rather than on the edge the nonlinearity moves) and
        by what the solver of (36) may leave on a row, FEASIBILITY_TOL (1 + |h|) with
        h = z − b. A row that meets the check keeps its bound: its e is round-off of the
        finite differences (ulp(q)/Δt²), which would only move the solution; the next check
        covers it at the new τ. From the second re-solve on, a row that failed twice is
        lowered further along the secant of its shortfall over its bound (secant_extra), as
        e itself grows with the lowering. A relaxed preference row's checked bound is its
        guarantee's.
        """
        current = np.where(relaxed, self.guarantee, self.bound)
        self.previous_shortfall[relaxed != self.previously_relaxed] = np.nan
        secant = secant_extra(shortfall, self.previous_shortfall, current, self.previous_bound)
        target = checked - error - tolerance - secant
        lowered = target - FEASIBILITY_TOL * (1.0 + np.abs(target - b))
        self.previous_bound, self.previously_relaxed = current, relaxed
        self.previous_shortfall = np.where(failing, shortfall, np.nan)
        current = np.where(failing, np.minimum(current, lowered), current)
        self.bound = np.where(relaxed, np.minimum(self.bound, current), current)
        keep = relaxed | ~self.preferred
        self.guarantee = np.where(keep, current, np.maximum(self.guarantee, self.bound))


def _kept_every_constraint_row(solution: TorqueSolution) -> bool:
    """Whether the torque meets every constraint row in its plan: a feasible one, or a
    fallback that gave up extra rows only (Theorem 3's, negative ids) — the exact-chain
    check then still holds it to the constraint rows."""
    if solution.feasible:
        return True
    unmet = solution.unmet_rows
    return unmet.size > 0 and bool((unmet < 0).all())
