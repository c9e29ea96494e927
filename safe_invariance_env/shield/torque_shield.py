"""The shield without gym: robot model + constraints + invariance control → τ_c.

    tau_c = shield(t, q, q̇, τ_nominal, τ_ext_measured).tau

Per call: one model evaluation, one stacking of all constraint rows (y, ẏ, a, b), the
pseudo-input bounds z_c (sampled or paper law), and one torque problem (36) with the
torque bounds. Nothing here knows about Gymnasium.

What the result guarantees, under which premises, and which terms are bounds or still
approximations: ``docs/guarantee.md``.

This module is the readable reference (``backend="numpy"``). The default
``backend="compiled"`` runs the same step as numba kernels (``shield/compiled/``), with the
same answers to round-off; see ``shield/backends.py``.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env.constraints.base import (
    Constraint,
    ConstraintRows,
    ConstraintSet,
    require_gamma,
)
from safe_invariance_env.core.controller import InvarianceController, InvarianceStep
from safe_invariance_env.core.invariance import (
    EXACT_CHAIN_ITERATIONS,
    EXACT_CHAIN_TOLERANCE,
    Mode,
    Plant,
    euler_pseudo_input,
    secant_extra,
)
from safe_invariance_env.core.solvers import (
    DEFAULT_SOLVER,
    FEASIBILITY_TOL,
    TorqueSolution,
    solve_torque_problem,
)
from safe_invariance_env.core.torque_problem import assemble_unchecked
from safe_invariance_env.core.validation import (
    InvalidInputError,
    require_bool,
    require_nonnegative_scalar,
)
from safe_invariance_env.robots.model import RobotModel, RobotState
from safe_invariance_env.shield.backends import resolve_backend
from safe_invariance_env.shield.step import LyapunovRow, ShieldStep
from safe_invariance_env.type_aliases import FloatArray, IntArray

if TYPE_CHECKING:
    import mujoco

GammaOverride = float | Mapping[str, float] | None
"""γ for every row (a real number < 0), or constraint kind → γ, overriding the constraints' own."""


class TorqueShield:
    """Invariance control for a robot model and a set of constraints.

    Args:
        model: a robot model (``evaluate(q, q̇, points)``).
        constraints: constraint objects; each carries its γ (``Constraint.gamma``).
        gamma: override: one γ < 0 for every row, or a mapping constraint kind → γ.
        mode: ``"sampled"`` (default) or ``"paper"``.
        dt: control period Δt in s (the physics step).
        solver: torque-problem solver name.
        tau_min, tau_max: torque bounds in N·m (required: a shield must know its limits).
        disturbance_bound: δ ≥ 0 on unmeasured external joint torque, ‖·‖₂ in N·m.
        drift: bound ρ ≥ 0 on how fast each row's pseudo input changes during a step.
        lyapunov: optional Theorem 3 row from the nominal controller.
        plant: ``"continuous"`` (real robot) or ``"semi_implicit_euler"`` (MuJoCo's Euler).
        exact_chain: accept τ_c only after checking the exact discrete chain of every row
            one step ahead (``docs/guarantee.md`` §4; sampled law on the Euler plant only;
            None, the default: on exactly there, so the guarantee is Lemma 2's proof):
            one forward kinematics at the predicted next state per check, compiled on the
            compiled backend (in Python with rows computed in Python, a Theorem 3 row, a
            solver other than ``active_set`` or a model other than ``MujocoRobotModel``).
        exact_chain_iterations: re-solves of (36) the check may make before it reports the
            step infeasible (P4), an integer ≥ 0.
        backend: ``"compiled"`` or ``"numpy"``; None: ``$SAFE_INVARIANCE_BACKEND``, else
            ``"compiled"`` (``"numpy"`` with a warning when numba is missing).
    """

    def __init__(
        self,
        model: RobotModel,
        constraints: Sequence[Constraint],
        *,
        tau_min: ArrayLike,
        tau_max: ArrayLike,
        gamma: GammaOverride = None,
        mode: Mode = "sampled",
        dt: float = 1e-3,
        solver: str = DEFAULT_SOLVER,
        disturbance_bound: float = 0.0,
        drift: float = 0.0,
        lyapunov: LyapunovRow | None = None,
        plant: Plant = "continuous",
        exact_chain: bool | None = None,
        exact_chain_iterations: int = EXACT_CHAIN_ITERATIONS,
        backend: str | None = None,
    ) -> None:
        self.backend = resolve_backend(backend)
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
            priority=self.constraints.priorities,
            preference_room=self.constraints.preference_room,
        )
        self.disturbance_bound = require_nonnegative_scalar(disturbance_bound, "disturbance_bound")
        self.lyapunov = lyapunov
        self.dt = float(dt)
        # The Euler chain of _euler_chain applies to the sampled law on an Euler plant; its
        # constants are computed once, since rows keep their degrees for life.
        self._euler = plant == "semi_implicit_euler" and mode == "sampled"
        self._c_lookahead = 2.0 * self.dt if self._euler else 0.0
        self._second_order = self.controller.relative_degree == 2
        self._ydot_shift = np.where(self._second_order, 0.5 * self.dt, 0.0)
        self._tau_reach = np.maximum(
            np.abs(np.asarray(tau_min, dtype=float)), np.abs(np.asarray(tau_max, dtype=float))
        )
        self.exact_chain = (
            self._euler if exact_chain is None else require_bool(exact_chain, "exact_chain")
        )
        if (
            not isinstance(exact_chain_iterations, (int, np.integer))
            or isinstance(exact_chain_iterations, bool)
            or exact_chain_iterations < 0
        ):
            raise InvalidInputError(
                f"exact_chain_iterations: expected an integer >= 0, got {exact_chain_iterations!r}"
            )
        self.exact_chain_iterations = int(exact_chain_iterations)
        if self.exact_chain and not self._euler:
            raise InvalidInputError(
                "exact_chain: the exact discrete chain is that of the sampled law on the "
                f"semi-implicit Euler plant; got mode={mode!r}, plant={plant!r}"
            )
        self._python_chain_history: tuple[float, FloatArray] | None = None
        self._compiled = None
        if self.backend == "compiled":
            from safe_invariance_env.shield.compiled.compiled_shield import CompiledShield

            self._compiled = CompiledShield(
                model,
                self.constraints,
                self.controller,
                dt=self.dt,
                lookahead=self._c_lookahead,
                tau_reach=self._tau_reach,
                disturbance_bound=self.disturbance_bound,
                lyapunov=lyapunov,
                reference_step=self._reference_step,
                exact_chain=self.exact_chain,
                chain_iterations=self.exact_chain_iterations,
                chain_step=self._exact_chain_step,
            )

    def _row_gammas(self, gamma: GammaOverride) -> FloatArray:
        """γ of every stacked row: the override's if it names the row's kind, else its own."""
        constraints = self.constraints.constraints
        if gamma is None:
            overrides: dict[str, float] = {}
        elif isinstance(gamma, Mapping):
            kinds = sorted({c.kind for c in constraints})
            unknown = sorted(set(gamma) - set(kinds))
            if unknown:
                raise InvalidInputError(
                    f"gamma: unknown constraint kind(s) {unknown}; kinds in this shield: {kinds}"
                )
            overrides = {
                kind: require_gamma(value, f"gamma[{kind!r}]") for kind, value in gamma.items()
            }
        else:
            value = require_gamma(gamma, "gamma")
            overrides = {c.kind: value for c in constraints}
        values = []
        for constraint in constraints:
            value = overrides.get(constraint.kind)
            values.extend(
                constraint.row_gammas if value is None else [value] * len(constraint.labels)
            )
        return np.array(values, dtype=float)

    def _relative_degrees(self) -> IntArray:
        return np.concatenate(
            [
                np.full(len(c.labels), c.relative_degree, dtype=np.int64)
                for c in self.constraints.constraints
            ]
        )

    def _euler_chain(self, rows: ConstraintRows) -> tuple[FloatArray, FloatArray]:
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
        if self._compiled is not None:
            step = self._compiled.from_state(state, t, tau_nominal, tau_external)
            if self._compiled.checks_exact_chain:
                return step
        else:
            step = self._reference_step(state, t, tau_nominal, tau_external)
        return self._exact_chain_step(state, t, tau_external, step) if self.exact_chain else step

    def from_data(
        self,
        data: mujoco.MjData,
        tau_nominal: ArrayLike,
        tau_external: ArrayLike | None = None,
    ) -> ShieldStep:
        """As :meth:`__call__`, for a live ``MjData`` of the model's MjModel after ``mj_step1``
        (or ``mj_forward``) at time ``data.time``: the 1 kHz path of a simulation. Needs a
        ``MujocoRobotModel``; the compiled backend reads MuJoCo from compiled code.
        """
        if self._compiled is not None and (
            not self.exact_chain or self._compiled.checks_exact_chain
        ):
            return self._compiled.from_data(data, tau_nominal, tau_external)
        state = self.model.evaluate_data(data, self.points)  # type: ignore[attr-defined]
        return self.from_state(state, float(data.time), tau_nominal, tau_external)

    def _reference_step(
        self,
        state: RobotState,
        t: float,
        tau_nominal: ArrayLike,
        tau_external: ArrayLike | None,
    ) -> ShieldStep:
        """The numpy backend's step (the reference the compiled kernels mirror)."""
        start = time.perf_counter()
        tau_no = np.asarray(tau_nominal, dtype=np.float64)
        rows = self.constraints.rows(
            state, t, tau_external, self.disturbance_bound, self._c_lookahead
        )
        extra = None if self.lyapunov is None else self.lyapunov(state, t, tau_no)
        y, ydot = self._euler_chain(rows) if self._euler else (rows.y, rows.ydot)
        physical = self.constraints.physical_rows(state.q, state.qdot, self.dt, rows.a, rows.b)
        control = self.controller(y, ydot, rows.a, rows.b, tau_no, extra, physical)
        return ShieldStep(control.tau, tau_no, control, rows, time.perf_counter() - start)

    # -- the exact chain (docs/guarantee.md §4) ----------------------------------------------

    @property
    def _chain_history(self) -> tuple[float, FloatArray] | None:
        """(t_{k−1}, y_{k−1}) of the last checked step: the compiled kernels' when they check
        the chain (a step they hand to the reference is checked here, on the same history)."""
        if self._compiled is not None and self._compiled.checks_exact_chain:
            return self._compiled.chain_history
        return self._python_chain_history

    @_chain_history.setter
    def _chain_history(self, history: tuple[float, FloatArray]) -> None:
        if self._compiled is not None and self._compiled.checks_exact_chain:
            self._compiled.chain_history = history
        else:
            self._python_chain_history = history

    def _exact_chain_step(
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
        z_k + ‖a‖₂ δ ≤ z_c(y_k, w_k) (``euler_pseudo_input``), which is Lemma 2's condition
        itself. If a row fails, its bound in (36) is lowered by the measured model error
        e = z_k − (a τ + b − ‖a‖₂ δ) and the problem solved again; if the check still fails
        after ``exact_chain_iterations`` re-solves, the step is
        reported infeasible (P4) with the failing rows. An infeasible first solve is
        reported as it is; if its fallback gave up only extra rows (Theorem 3's), its torque
        is still checked and re-solved like a feasible one, against the constraint rows.
        A preference row the fallback relaxed is checked against its guarantee, y − r ≤ 0
        (``preference_room`` r). ``w``: the chain velocities when the compiled kernel has
        already taken them (and moved the history on).
        """
        rows = step.rows
        y, dt = rows.y, self.dt
        second = self._second_order
        if w is None:
            history = self._chain_history
            if history is not None and abs(t - dt - history[0]) <= 1e-9 * max(1.0, abs(t)):
                w = np.where(second, (y - history[1]) / dt, rows.ydot)
            else:
                w = rows.ydot
        self._chain_history = (t, y.copy())
        degree = self.controller.relative_degree
        z_c = euler_pseudo_input(y, w, self.gamma, degree, dt)
        robust = np.linalg.norm(rows.a, axis=1) * self.disturbance_bound
        tau_ext = np.zeros(state.n) if tau_external is None else np.asarray(tau_external, float)
        control, tau = step.control, step.tau
        lower, upper = self.controller._bounds
        extra = None if self.lyapunov is None else self.lyapunov(state, t, step.tau_nominal)
        # A preference row the fallback relaxed is checked against its guarantee's bound.
        room = self.controller.preference_room
        preferred = np.zeros(z_c.shape, dtype=bool) if room is None else room > 0.0
        z_g = z_c if room is None else euler_pseudo_input(y - room, w, self.gamma, degree, dt)
        z_g = np.maximum(z_g, z_c)
        bound, guarantee = z_c, z_g
        previous_bound, previous_shortfall = z_c, np.full(z_c.shape, np.nan)
        previously_relaxed = np.zeros(z_c.shape, dtype=bool)
        iterations = self.exact_chain_iterations
        for attempt in range(iterations + 1):
            relaxed = np.zeros(z_c.shape, dtype=bool)
            relaxed[control.solution.relaxed_rows] = True
            checked = np.where(relaxed, z_g, z_c)
            tolerance = EXACT_CHAIN_TOLERANCE * (1.0 + np.abs(checked))
            z = self._chain_input(state, t, tau, tau_ext, y, w)
            shortfall = z + robust - checked
            failing = shortfall > tolerance
            if not failing.any() or not _kept_every_constraint_row(control.solution):
                break
            if attempt == iterations:  # the model error did not settle
                unmet = dataclasses.replace(
                    control.solution,
                    feasible=False,
                    unmet_rows=np.flatnonzero(failing),
                    shortfall=shortfall[failing],
                )
                control = dataclasses.replace(control, solution=unmet)
                break
            # A failing row's bound is lowered by its model error e, by the check's own
            # tolerance (so that the next τ lands inside rather than on the edge the
            # nonlinearity moves) and by what the solver of (36) may leave on a row,
            # FEASIBILITY_TOL (1 + |h|) with h = z − b. A row that meets the check keeps its
            # bound: its e is round-off of the finite differences (ulp(q)/Δt²), which would
            # only move the solution; the next check covers it at the new τ. From the second
            # re-solve on, a row that failed twice is lowered further along the secant of its
            # shortfall over its bound (secant_extra), as e itself grows with the lowering.
            # A relaxed preference row's checked bound is its guarantee's.
            error = z - (rows.a @ tau + rows.b - robust)
            current = np.where(relaxed, guarantee, bound)
            previous_shortfall[relaxed != previously_relaxed] = np.nan
            secant = secant_extra(shortfall, previous_shortfall, current, previous_bound)
            target = checked - error - tolerance - secant
            lowered = target - FEASIBILITY_TOL * (1.0 + np.abs(target - rows.b))
            previous_bound, previously_relaxed = current, relaxed
            previous_shortfall = np.where(failing, shortfall, np.nan)
            current = np.where(failing, np.minimum(current, lowered), current)
            bound = np.where(relaxed, np.minimum(bound, current), current)
            guarantee = np.where(relaxed | ~preferred, current, np.maximum(guarantee, bound))
            problem = assemble_unchecked(
                rows.a,
                rows.b,
                bound,
                step.tau_nominal,
                lower,
                upper,
                extra,
                self.controller.priority,
                self.constraints.physical_rows(state.q, state.qdot, self.dt, rows.a, rows.b),
                None if room is None else guarantee,
            )
            solution = solve_torque_problem(problem, self.controller.solver)
            control = InvarianceStep(solution, control.phi, bound, control.z_nominal)
            tau = solution.tau
        if control is step.control:
            return step
        return ShieldStep(control.tau, step.tau_nominal, control, rows, step.solve_time)

    def _chain_input(
        self,
        state: RobotState,
        t: float,
        tau: FloatArray,
        tau_ext: FloatArray,
        y: FloatArray,
        w: FloatArray,
    ) -> FloatArray:
        """z_k of every row's exact chain if τ is applied over the next Euler step."""
        dt = self.dt
        qddot = np.linalg.solve(state.mass_matrix, tau + tau_ext - state.bias)
        v_next = state.qdot + dt * qddot
        q_next = state.q + dt * v_next
        after = self.model.evaluate(q_next, v_next, self.points)
        y_next = self.constraints.next_values(after, t, dt)
        return np.where(self._second_order, ((y_next - y) / dt - w) / dt, (y_next - y) / dt)


def _kept_every_constraint_row(solution: TorqueSolution) -> bool:
    """Whether the torque meets every constraint row in its plan: a feasible one, or a
    fallback that gave up extra rows only (Theorem 3's, negative ids) — the exact-chain
    check then still holds it to the constraint rows."""
    if solution.feasible:
        return True
    unmet = solution.unmet_rows
    return unmet.size > 0 and bool((unmet < 0).all())
