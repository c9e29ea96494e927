"""Solvers for the torque problem (36), selected by name, and the infeasible fallback.

``"active_set"`` (default) is our dual active-set method (Goldfarb–Idnani with the
identity Hessian of (36)). Starting from τ_no it adds the most violated row and moves
along the projection (42), τ = A_I⁺(z_I − b_I) + (I − A_I⁺A_I) τ_no, dropping rows whose
multiplier would turn negative — eq. (39)–(42) generalised to several rows and torque
bounds. Every installed qpsolvers back end (clarabel, daqp, …) is registered under its
qpsolvers name.

:func:`solve_torque_problem` never returns NaN and never passes τ_no through unmarked:
if the problem has no solution (Assumption 6 broken, or torque bounds too tight) it
returns the minimum-violation solution of a slack QP with ``feasible=False`` and the
rows that could not be met.
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse
from scipy.linalg.lapack import dposv as _cholesky_solve

from safe_invariance_env.core.torque_problem import TorqueProblem
from safe_invariance_env.errors import InfeasibleProblemError as InfeasibleProblemError
from safe_invariance_env.errors import SolverNotFoundError as SolverNotFoundError
from safe_invariance_env.type_aliases import FloatArray, IntArray

#: Rows are satisfied when G τ − h ≤ FEASIBILITY_TOL · (1 + |h|).
FEASIBILITY_TOL = 1e-9
#: N·m. A Goldfarb–Idnani iterate beyond it has diverged: nearly dependent active rows (a
#: joint's position and speed rows both lie along e_j M̃⁻¹) spoilt (N Nᵀ)⁻¹. The solve then
#: gives up as for an infeasible problem, and the fallback decides.
TORQUE_DIVERGED = 1e9


_EMPTY_IDS = np.zeros(0, dtype=np.int64)
_EMPTY_IDS.flags.writeable = False


@dataclass(frozen=True, slots=True)
class TorqueSolution:
    """Result of :func:`solve_torque_problem`.

    Attributes:
        tau: corrected torque τ_c in N·m (always finite, always within the torque bounds).
        feasible: False when no torque satisfies every row (every preference row relaxed
            to its guarantee, ``TorqueProblem.guarantee``); ``tau`` is then the
            minimum-violation solution of the slack QP.
        solver: name of the solver whose answer ``tau`` is.
        active_rows: ``row_ids`` of rows holding with equality at ``tau`` (the set S_eq, (39)).
        unmet_rows: ``row_ids`` of rows that ``tau`` violates (empty when feasible; a
            preference row counts as violated only beyond its guarantee).
        shortfall: by how much each unmet row is violated, G τ − h, same order.
        iterations: active-set changes made by the solver (0 for external solvers).
        relaxed_rows: ``row_ids`` of the preference rows the fallback relaxed to their
            guarantee (usually none).
    """

    tau: FloatArray
    feasible: bool
    solver: str
    active_rows: IntArray
    unmet_rows: IntArray
    shortfall: FloatArray
    iterations: int = 0
    relaxed_rows: IntArray = dataclasses.field(default_factory=lambda: _EMPTY_IDS)


@dataclass(frozen=True, slots=True)
class StackedRows:
    """(36) as min ½‖τ − τ_no‖² s.t. C τ ≤ d: problem rows first, then finite torque bounds.

    ``tolerance`` is the per-row feasibility tolerance, ``residual`` = C τ_no − d.
    """

    C: FloatArray
    d: FloatArray
    tolerance: FloatArray
    residual: FloatArray
    tau_nominal: FloatArray
    guess: IntArray = dataclasses.field(default_factory=lambda: _NO_ROWS)


@dataclass
class WarmStart:
    """The previous solve's binding rows (indices into :class:`StackedRows`), reused as the
    first guess of the active set. At 1 kHz the active set rarely changes between steps."""

    active: IntArray = dataclasses.field(default_factory=lambda: _NO_ROWS)
    size: int = -1


Solver = Callable[[StackedRows], tuple[FloatArray, FloatArray, int]]
"""A solver maps stacked rows to (τ, C τ − d, iterations) or raises InfeasibleProblemError."""


def stack_rows(problem: TorqueProblem, warm_start: WarmStart | None = None) -> StackedRows:
    """Problem rows and finite torque bounds as one system C τ ≤ d."""
    bound_rows, bound_values = _bound_rows(problem.lower.tobytes(), problem.upper.tobytes())
    if bound_values.shape[0]:
        C = np.concatenate((problem.G, bound_rows))
        d = np.concatenate((problem.h, bound_values))
    else:
        C, d = problem.G, problem.h
    tolerance = FEASIBILITY_TOL * (1.0 + np.abs(d))
    guess = _NO_ROWS
    if warm_start is not None and warm_start.size == d.shape[0]:
        guess = warm_start.active
    return StackedRows(C, d, tolerance, C @ problem.tau_nominal - d, problem.tau_nominal, guess)


def solve_active_set(rows: StackedRows) -> tuple[FloatArray, FloatArray, int]:
    """Active-set solution of min ½‖τ − τ_no‖² s.t. C τ ≤ d (rows and torque bounds).

    First guesses the active set I and applies the paper's analytic solution (42) on it,
    τ = τ_no − A_Iᵀ λ with (A_I A_Iᵀ) λ = A_I τ_no − u_I, dropping rows with λ < 0 and adding
    violated ones for a few rounds. The guesses are, in turn, the previous step's binding
    rows (at 1 kHz the active set rarely changes) and the rows τ_no violates. An answer is
    returned only when the KKT conditions hold (λ ≥ 0, every row met), so it is the
    minimiser. Otherwise it runs the dual active-set method of Goldfarb & Idnani from τ_no,
    which always terminates.

    The two guesses are tried one at a time, not as their union: the union often holds
    more rows than torques, where (42) has no solution, and would hand the solve to
    Goldfarb–Idnani far more often.
    """
    C, d, tolerance, tau_nominal = rows.C, rows.d, rows.tolerance, rows.tau_nominal
    violated = np.flatnonzero(rows.residual > tolerance)
    if violated.size == 0:
        return tau_nominal.copy(), rows.residual, 0
    for guess in (rows.guess, violated):
        if guess.size:
            found = _guessed_active_set(C, d, tolerance, tau_nominal, guess.tolist(), rows.residual)
            if found is not None:
                return found
    return _goldfarb_idnani(C, d, tolerance, tau_nominal)


def _guessed_active_set(
    C: FloatArray,
    d: FloatArray,
    tolerance: FloatArray,
    tau_nominal: FloatArray,
    active: list[int],
    nominal_residual: FloatArray,
) -> tuple[FloatArray, FloatArray, int] | None:
    """(42) on a guessed active set, corrected for a few rounds; None if it does not settle.

    ``nominal_residual`` is C τ_no − d (so the excess of the active rows is read, not
    recomputed). The Gram matrix A_I A_Iᵀ is solved by Cholesky; rows that are (nearly)
    dependent make it fail, and the caller then runs the exact method instead.
    """
    n = tau_nominal.shape[0]
    for rounds in range(1, 2 * n + 2):
        if not active or len(active) > n:
            return None
        N = C[active]
        excess = nominal_residual[active]
        if len(active) == 1:
            norm2 = float(N[0] @ N[0])
            if norm2 == 0.0:  # a row no torque moves (a point the joints cannot move)
                return None
            lam = excess / norm2
        else:
            _, lam, info = _cholesky_solve(N @ N.T, excess)
            if info != 0:
                return None
        k = int(lam.argmin())
        if lam[k] < 0.0:
            del active[k]
            continue
        tau = tau_nominal - lam @ N
        residual = C @ tau - d
        p = int((residual - tolerance).argmax())
        if residual[p] <= tolerance[p]:
            return tau, residual, rounds
        active.append(p)
    return None


def _goldfarb_idnani(
    C: FloatArray, d: FloatArray, tolerance: FloatArray, tau_nominal: FloatArray
) -> tuple[FloatArray, FloatArray, int]:
    """Dual active-set method (Goldfarb & Idnani 1983) for the identity Hessian.

    Each step moves τ along the projection of the entering row c_p onto the null space of
    the active rows N, τ ← τ − t (c_p − Nᵀ r), and their multipliers along
    r = (N Nᵀ)⁻¹ N c_p; (N Nᵀ)⁻¹ is updated by a bordered inverse when a row enters and a
    Schur downdate when one leaves. Raises InfeasibleProblemError when a violated row
    cannot be met together with the active ones (exact primal infeasibility test).
    """
    tau = tau_nominal.copy()
    active: list[int] = []
    multipliers = np.zeros(0)
    gram_inv = np.zeros((0, 0))
    iterations = 0
    limit = 4 * (C.shape[0] + C.shape[1]) + 10
    while True:
        if not np.all(np.abs(tau) <= TORQUE_DIVERGED):
            raise InfeasibleProblemError(f"active set diverged (|τ| > {TORQUE_DIVERGED:g} N·m)")
        residual = C @ tau - d
        p = int((residual - tolerance).argmax())
        if residual[p] <= tolerance[p]:
            return tau, residual, iterations
        row = C[p]
        row_norm2 = float(row @ row)
        lam_p = 0.0
        while True:
            iterations += 1
            if iterations > limit:
                raise InfeasibleProblemError(
                    f"active set did not settle in {limit} iterations (degenerate rows)"
                )
            if active:
                N = C[active]
                r = gram_inv @ (N @ row)
                direction = row - r @ N
            else:
                r = multipliers
                direction = row
            curvature = float(direction @ direction)
            full_step = np.inf
            if curvature > 1e-12 * row_norm2:
                full_step = (float(row @ tau) - d[p]) / curvature
            k, partial_step = -1, np.inf
            if active:
                blocking = r > 1e-12
                if blocking.any():
                    ratios = np.where(blocking, multipliers, np.inf) / np.where(blocking, r, 1.0)
                    k = int(ratios.argmin())
                    partial_step = float(ratios[k])
            if full_step == np.inf and partial_step == np.inf:
                raise InfeasibleProblemError(f"row {p} cannot be met together with rows {active}")
            if full_step <= partial_step:
                tau -= full_step * direction
                multipliers = np.append(multipliers - full_step * r, lam_p + full_step)
                gram_inv = _bordered_inverse(gram_inv, r, curvature)
                active.append(p)
                break
            tau -= partial_step * direction
            multipliers = np.delete(multipliers - partial_step * r, k)
            gram_inv = _inverse_without(gram_inv, k)
            lam_p += partial_step
            del active[k]


def _bordered_inverse(inverse: FloatArray, u: FloatArray, schur: float) -> FloatArray:
    """Inverse of [[S, v], [vᵀ, s]] from S⁻¹, u = S⁻¹v and the Schur complement s − vᵀu."""
    k = u.shape[0]
    if k == 0:
        return np.array([[1.0 / schur]])
    out = np.empty((k + 1, k + 1))
    out[:k, :k] = inverse + np.outer(u, u) / schur
    out[:k, k] = out[k, :k] = -u / schur
    out[k, k] = 1.0 / schur
    return out


def _inverse_without(inverse: FloatArray, k: int) -> FloatArray:
    """Inverse of a symmetric matrix with row and column k removed, from its full inverse."""
    keep = np.delete(np.arange(inverse.shape[0]), k)
    column = inverse[keep, k]
    return inverse[np.ix_(keep, keep)] - np.outer(column, column) / inverse[k, k]


@functools.lru_cache(maxsize=16)
def _bound_rows(lower_bytes: bytes, upper_bytes: bytes) -> tuple[FloatArray, FloatArray]:
    """Rows e_jᵀ τ ≤ upper_j and −e_jᵀ τ ≤ −lower_j for the finite bounds (cached)."""
    lower = np.frombuffer(lower_bytes)
    upper = np.frombuffer(upper_bytes)
    eye = np.eye(lower.shape[0])
    up = np.isfinite(upper)
    low = np.isfinite(lower)
    rows = np.vstack([eye[up], -eye[low]])
    values = np.concatenate([upper[up], -lower[low]])
    rows.flags.writeable = values.flags.writeable = False
    return rows, values


def _qpsolvers_solver(name: str) -> Solver:
    """Adapter for one qpsolvers back end; finite torque bounds are passed as rows."""
    options: dict[str, Any] = {}  # the back end's own keyword options
    sparse = name in qpsolvers.sparse_solvers
    if name == "clarabel":
        options = {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10}

    def solve(rows: StackedRows) -> tuple[FloatArray, FloatArray, int]:
        C, d = rows.C, rows.d
        P = np.eye(rows.tau_nominal.shape[0])
        if sparse:
            P, C = scipy.sparse.csc_matrix(P), scipy.sparse.csc_matrix(C)
        qp = qpsolvers.Problem(
            P=P,
            q=-rows.tau_nominal,
            G=C if d.shape[0] else None,
            h=d if d.shape[0] else None,
        )
        with warnings.catch_warnings():  # infeasibility is reported by our result instead
            warnings.simplefilter("ignore", UserWarning)
            solution = qpsolvers.solve_problem(qp, solver=name, **options)
        if not solution.found or solution.x is None or not np.all(np.isfinite(solution.x)):
            raise InfeasibleProblemError(f"{name} found no solution")
        tau = np.asarray(solution.x, dtype=np.float64)
        return tau, rows.C @ tau - rows.d, 0

    solve.__name__ = f"solve_{name}"
    return solve


def _registry() -> dict[str, Solver]:
    solvers: dict[str, Solver] = {"active_set": solve_active_set}
    for name in qpsolvers.available_solvers:
        solvers[name] = _qpsolvers_solver(name)
    return solvers


SOLVERS: dict[str, Solver] = _registry()
DEFAULT_SOLVER = "active_set"
#: The solver used for the slack QP of the infeasible fallback.
FALLBACK_SOLVER = "clarabel"
#: Relative room (· (1 + |h|)) a row that needed slack keeps in later fallback stages.
SLACK_ROOM = 1e-6


def available_solvers() -> tuple[str, ...]:
    """Names accepted by :func:`get_solver` on this installation."""
    return tuple(SOLVERS)


def get_solver(name: str) -> Solver:
    """Return the solver registered as ``name``.

    Raises SolverNotFoundError listing the available names (and how to install a
    qpsolvers back end that is known but missing).
    """
    try:
        return SOLVERS[name]
    except (KeyError, TypeError):
        pass
    hint = ""
    close = difflib.get_close_matches(str(name), SOLVERS, n=1)
    if close:
        hint = f" Did you mean {close[0]!r}?"
    elif str(name) in qpsolvers.solvers.__all__ or f"{name}_solve_qp" in dir(qpsolvers):
        hint = f" {name!r} is a qpsolvers back end that is not installed: pip install {name}"
    raise SolverNotFoundError(f"unknown solver {name!r}; available: {', '.join(SOLVERS)}.{hint}")


def solve_torque_problem(
    problem: TorqueProblem, solver: str = DEFAULT_SOLVER, warm_start: WarmStart | None = None
) -> TorqueSolution:
    """Solve (36) with ``solver``; fall back to the minimum-violation slack QP if infeasible.

    If τ_no already meets every row and bound it is the minimiser and is returned without
    calling a solver. A solver's answer is accepted only after checking it: within the
    torque bounds and every row met to :data:`FEASIBILITY_TOL`. A failed or wrong answer
    is never returned; the slack QP then decides whether the problem is feasible at all.
    ``warm_start`` carries the binding rows from one call to the next (a control loop).
    """
    solve = get_solver(solver)
    rows = stack_rows(problem, warm_start)
    m = problem.h.shape[0]
    if (rows.residual <= rows.tolerance).all():  # τ_no is the minimiser
        binding = rows.residual[:m] >= -rows.tolerance[:m]
        if warm_start is not None:
            warm_start.active, warm_start.size = _NO_ROWS, rows.d.shape[0]
        return TorqueSolution(
            problem.tau_nominal.copy(),
            True,
            solver,
            problem.row_ids[binding],
            _NO_ROWS,
            _NO_SHORTFALL,
            0,
        )
    try:
        tau, residual, iterations = solve(rows)
    except InfeasibleProblemError:
        return minimum_violation_solution(problem)
    if not (residual <= rows.tolerance).all():
        return minimum_violation_solution(problem)
    if warm_start is not None:
        warm_start.active = np.flatnonzero(residual >= -rows.tolerance)
        warm_start.size = rows.d.shape[0]
    binding = residual[:m] >= -rows.tolerance[:m]
    return TorqueSolution(
        tau, True, solver, problem.row_ids[binding], _NO_ROWS, _NO_SHORTFALL, iterations
    )


_NO_ROWS: IntArray = np.zeros(0, dtype=np.int64)
_NO_ROWS.flags.writeable = False
_NO_SHORTFALL = np.zeros(0)
_NO_SHORTFALL.flags.writeable = False


#: ``row_ids`` of a problem's physical rows inside :func:`minimum_violation_solution`
#: (below every caller's id: rows are ≥ 0, extra rows −1 − j).
_PHYSICAL_ID = -1_000_000


#: ``row_ids`` of the preference copies inside :func:`minimum_violation_solution` (between
#: the extra rows' ids and the physical rows').
_PREFERENCE_ID = -500_000


def minimum_violation_solution(problem: TorqueProblem) -> TorqueSolution:
    """Fallback for infeasible (36): :func:`_lexicographic`, planning with the problem's
    ``physical`` rows (joint stops, actuator speeds) as a level before every other: the
    plan asks only for motions the arm can make, and a row it cannot meet that way is
    reported unmet instead of being met in a plan the arm cannot follow. The physical
    rows are not reported (the world enforces them whatever the torque). Preference rows
    (``TorqueProblem.guarantee``) take part twice: at their level with their guarantee's
    bound, and after every level with their own; the problem is feasible if every row
    meets its guarantee; the preferences it relaxed are its ``relaxed_rows``."""
    if problem.guarantee is not None:
        preferred = np.flatnonzero(problem.guarantee > problem.h)
        if preferred.size:
            return _relaxing_preferences(problem, preferred)
    physical = problem.physical
    if physical is None or physical.G.shape[0] == 0:
        return _lexicographic(problem)
    k, m = physical.G.shape[0], problem.G.shape[0]
    own = np.zeros(m, dtype=np.int64) if problem.priority is None else problem.priority
    ids = _PHYSICAL_ID - np.arange(k)
    solution = _lexicographic(
        TorqueProblem(
            problem.tau_nominal,
            np.vstack([problem.G, physical.G]),
            np.concatenate([problem.h, physical.h]),
            problem.lower,
            problem.upper,
            np.concatenate([problem.row_ids, ids]),
            np.concatenate([own + 1, np.zeros(k, dtype=np.int64)]),
        )
    )
    unmet = solution.unmet_rows > _PHYSICAL_ID
    return dataclasses.replace(
        solution,
        feasible=not bool(unmet.any()),
        active_rows=solution.active_rows[solution.active_rows > _PHYSICAL_ID],
        unmet_rows=solution.unmet_rows[unmet],
        shortfall=solution.shortfall[unmet],
    )


def _relaxing_preferences(problem: TorqueProblem, preferred: IntArray) -> TorqueSolution:
    """:func:`minimum_violation_solution` of ``problem`` with its rows ``preferred`` met at
    their guarantee's bound at their own level and, as copies, at their own bound after
    every other level."""
    assert problem.guarantee is not None
    k, m = preferred.size, problem.G.shape[0]
    levels = np.zeros(m, dtype=np.int64) if problem.priority is None else problem.priority
    copies = _PREFERENCE_ID - np.arange(k)
    solution = minimum_violation_solution(
        TorqueProblem(
            problem.tau_nominal,
            np.vstack([problem.G, problem.G[preferred]]),
            np.concatenate([problem.guarantee, problem.h[preferred]]),
            problem.lower,
            problem.upper,
            np.concatenate([problem.row_ids, copies]),
            np.concatenate([levels, np.full(k, int(levels.max(initial=0)) + 1)]),
            problem.physical,
        )
    )
    original = problem.row_ids[preferred]

    def named(ids: IntArray) -> IntArray:  # a copy's id → its row's
        copy = (ids <= _PREFERENCE_ID) & (ids > _PHYSICAL_ID)
        return np.where(copy, original[np.clip(_PREFERENCE_ID - ids, 0, k - 1)], ids)

    unmet = solution.unmet_rows
    relaxed = (unmet <= _PREFERENCE_ID) & (unmet > _PHYSICAL_ID)
    return dataclasses.replace(
        solution,
        feasible=not bool((~relaxed).any()),
        active_rows=np.unique(named(solution.active_rows)),
        unmet_rows=unmet[~relaxed],
        shortfall=solution.shortfall[~relaxed],
        relaxed_rows=named(unmet[relaxed]),
    )


def _lexicographic(problem: TorqueProblem) -> TorqueSolution:
    """The rows met level by level, then closest to τ_no.

    The levels of ``problem.priority`` (one level if None) are taken most important first.
    Level k needs no slack if its rows and those of earlier levels (relaxed by the slack
    they needed) can be met within the torque bounds; otherwise a slack QP finds the
    smallest ‖s_k‖₂ with G_k τ ≤ h_k + s_k, s_k ≥ 0, earlier levels and the torque bounds
    hard (they are physical), later levels ignored. So a row is never given up while a less
    important one could be given up instead (lexicographic slack). Last, the torque closest
    to τ_no that needs no more slack than found. If no level needed slack, the problem was
    feasible after all and the result is marked so.
    """
    m = problem.G.shape[0]
    levels = problem.priority if problem.priority is not None else np.zeros(m, dtype=np.int64)
    tolerance = FEASIBILITY_TOL * (1.0 + np.abs(problem.h))
    allowed = problem.h.copy()  # h of each decided row, plus the slack its level needed
    # The same with SLACK_ROOM for rows given up: the later stages' second try.
    roomy = allowed.copy()
    decided = np.zeros(m, dtype=bool)
    tau = np.clip(problem.tau_nominal, problem.lower, problem.upper)
    for level in np.unique(levels):
        current = levels == level
        rows = decided | current
        meeting = _meeting_torque(_subproblem(problem, rows, roomy))
        if meeting is not None:
            tau = meeting
        else:
            # Earlier levels exactly as decided; with room if that is a sliver too thin
            # for the interior-point solver; if both fail, the last stage's τ meets them.
            staged = _least_slack(problem, current, decided, allowed)
            if staged is None:
                staged = _least_slack(problem, current, decided, roomy)
            tau = tau if staged is None else staged
            slack = np.maximum(problem.G[current] @ tau - problem.h[current], 0.0)
            allowed[current] += slack
            room = np.where(slack > 0.0, SLACK_ROOM * (1.0 + np.abs(problem.h[current])), 0.0)
            roomy[current] = allowed[current] + room
        decided = rows
    relaxed = _subproblem(problem, decided, allowed)
    try:
        closest, _, _ = solve_active_set(stack_rows(relaxed))
        closest = np.clip(closest, problem.lower, problem.upper)
        if np.all(relaxed.row_residual(closest) <= FEASIBILITY_TOL * (1.0 + np.abs(relaxed.h))):
            tau = closest
    except InfeasibleProblemError:  # numerically at the edge: keep the last stage's τ
        pass
    residual = problem.row_residual(tau)
    unmet = residual > tolerance
    return TorqueSolution(
        tau=tau,
        feasible=not bool(np.any(unmet)),
        solver=f"{FALLBACK_SOLVER}-slack",
        active_rows=problem.row_ids[np.abs(residual) <= tolerance],
        unmet_rows=problem.row_ids[unmet],
        shortfall=residual[unmet],
        iterations=0,
    )


def irreducible_infeasible_rows(problem: TorqueProblem) -> IntArray:
    """``row_ids`` of an irreducible infeasible subset of the rows (within the torque box).

    No torque in the box meets all of them, but one does as soon as any one is removed: the
    rows that together ask more than the robot can do (a deletion filter, one feasibility
    check per row). Empty if the problem is feasible.
    """
    keep = np.ones(problem.G.shape[0], dtype=bool)
    if _meeting_torque(problem) is not None:
        return problem.row_ids[~keep]
    for row in range(keep.shape[0]):
        keep[row] = False
        if _meeting_torque(_subproblem(problem, keep, problem.h)) is not None:
            keep[row] = True
    return problem.row_ids[keep]


def torque_scale_needed(problem: TorqueProblem) -> float:
    """The smallest σ ≥ 0 such that a torque τ = c + u with |u_j| ≤ σ (upper_j − lower_j)/2
    (c the box's centre) meets every row: σ ≤ 1 iff the problem is feasible, σ − 1 is the
    fraction of the box that was missing, and ``inf`` means no torque of any size meets the
    rows (they conflict kinematically: no joint acceleration satisfies them all). Joints
    with an infinite bound are left free. A linear programme (scipy's HiGHS); for analysis,
    not for the hot path.
    """
    from scipy.optimize import linprog

    n = problem.G.shape[1]
    joints = np.flatnonzero(np.isfinite(problem.lower) & np.isfinite(problem.upper))
    centre, half = np.zeros(n), np.zeros(n)
    centre[joints] = 0.5 * (problem.lower[joints] + problem.upper[joints])
    half[joints] = 0.5 * (problem.upper[joints] - problem.lower[joints])
    box = np.zeros((2 * joints.size, n + 1))
    box[np.arange(joints.size), joints] = 1.0
    box[joints.size + np.arange(joints.size), joints] = -1.0
    box[:, n] = -np.concatenate([half[joints], half[joints]])
    rows = np.hstack([problem.G, np.zeros((problem.G.shape[0], 1))])
    result = linprog(
        np.r_[np.zeros(n), 1.0],
        A_ub=np.vstack([rows, box]),
        b_ub=np.concatenate([problem.h - problem.G @ centre, np.zeros(2 * joints.size)]),
        bounds=[(None, None)] * n + [(0.0, None)],
        method="highs",
    )
    if result.status == 2:  # infeasible: the rows alone contradict each other
        return float("inf")
    if result.status != 0:
        raise InfeasibleProblemError(f"torque_scale_needed: linprog failed: {result.message}")
    return float(result.x[n])


def _subproblem(problem: TorqueProblem, rows: np.ndarray, h: FloatArray) -> TorqueProblem:
    """The rows ``rows`` of ``problem`` with right-hand sides ``h[rows]``."""
    return TorqueProblem(
        problem.tau_nominal,
        problem.G[rows],
        h[rows],
        problem.lower,
        problem.upper,
        problem.row_ids[rows],
    )


def _meeting_torque(problem: TorqueProblem) -> FloatArray | None:
    """The torque closest to τ_no that meets every row within the bounds, None if none does."""
    rows = stack_rows(problem)
    try:
        tau, residual, _ = solve_active_set(rows)
    except InfeasibleProblemError:
        return None
    return tau if bool((residual <= rows.tolerance).all()) else None


def _least_slack(
    problem: TorqueProblem,
    soft: np.ndarray,
    hard: np.ndarray,
    allowed: FloatArray,
) -> FloatArray | None:
    """τ of min ½‖s‖² + ε/2 ‖τ − τ_no‖² s.t. G_soft τ ≤ h_soft + s, s ≥ 0,
    G_hard τ ≤ allowed_hard, torque bounds (ε = 1e-8 keeps the QP strictly convex).

    An answer is taken when it meets the hard rows (also when clarabel stops at "almost
    solved"); None when there is none.
    """
    n, k = problem.n, int(soft.sum())
    lower_rows = np.isfinite(problem.lower)
    upper_rows = np.isfinite(problem.upper)
    eps = 1e-8
    P = np.diag(np.concatenate([np.full(n, eps), np.ones(k)]))
    q = np.concatenate([-eps * problem.tau_nominal, np.zeros(k)])
    eye_n, eye_k = np.eye(n), np.eye(k)
    G = np.vstack(
        [
            np.hstack([problem.G[soft], -eye_k]),
            np.hstack([np.zeros((k, n)), -eye_k]),
            np.hstack([problem.G[hard], np.zeros((int(hard.sum()), k))]),
            np.hstack([eye_n[upper_rows], np.zeros((int(upper_rows.sum()), k))]),
            np.hstack([-eye_n[lower_rows], np.zeros((int(lower_rows.sum()), k))]),
        ]
    )
    h = np.concatenate(
        [
            problem.h[soft],
            np.zeros(k),
            allowed[hard],
            problem.upper[upper_rows],
            -problem.lower[lower_rows],
        ]
    )
    with warnings.catch_warnings():  # the caller reports what was met and what not
        warnings.simplefilter("ignore", UserWarning)
        result = qpsolvers.solve_problem(
            qpsolvers.Problem(P=scipy.sparse.csc_matrix(P), q=q, G=scipy.sparse.csc_matrix(G), h=h),
            solver=FALLBACK_SOLVER,
            tol_gap_abs=1e-10,
            tol_gap_rel=1e-10,
            tol_feas=1e-10,
        )
    if result.x is None or not np.all(np.isfinite(result.x)):
        return None
    tau = np.clip(result.x[:n], problem.lower, problem.upper)
    limit = allowed[hard] + FEASIBILITY_TOL * (1.0 + np.abs(allowed[hard]))
    return tau if np.all(problem.G[hard] @ tau <= limit) else None
