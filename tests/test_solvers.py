"""The torque problem (36) with bounds: analytic/active-set solver vs clarabel, fallback."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from safe_invariance_env.core import (
    InvalidInputError,
    SolverNotFoundError,
    TorqueProblem,
    available_solvers,
    build_torque_problem,
    get_solver,
    solve_torque_problem,
)

N_TORQUES = 7


def problem_with_known_solution(
    seed: int, n: int, active_rows: int, inactive_rows: int, active_bounds: int
) -> tuple[TorqueProblem, np.ndarray]:
    """Build (36) from its KKT conditions so that the minimiser τ* is known exactly.

    τ* lies on ``active_rows`` rows and ``active_bounds`` bounds with positive multipliers;
    τ_no = τ* + Gₐᵀλ + (bound multipliers), every other row and bound holds with slack.
    """
    rng = np.random.default_rng(seed)
    tau_star = rng.uniform(-5.0, 5.0, n)
    bound_joints = rng.choice(n, size=active_bounds, replace=False)
    upper_side = rng.random(active_bounds) < 0.5
    lower = tau_star - rng.uniform(0.5, 5.0, n)
    upper = tau_star + rng.uniform(0.5, 5.0, n)
    lower[bound_joints[~upper_side]] = tau_star[bound_joints[~upper_side]]
    upper[bound_joints[upper_side]] = tau_star[bound_joints[upper_side]]
    G_active = rng.normal(size=(active_rows, n))
    # Keep active rows and bound normals linearly independent (a unique KKT point).
    basis = np.vstack([G_active, np.eye(n)[bound_joints]])
    if basis.shape[0] and np.linalg.matrix_rank(basis) < basis.shape[0]:
        G_active = G_active + rng.normal(size=G_active.shape)
    G_inactive = rng.normal(size=(inactive_rows, n))
    G = np.vstack([G_active, G_inactive])
    h = np.concatenate(
        [
            G_active @ tau_star,
            G_inactive @ tau_star + rng.uniform(0.1, 3.0, inactive_rows),
        ]
    )
    row_multipliers = rng.uniform(0.1, 2.0, active_rows)
    bound_push = np.zeros(n)
    bound_push[bound_joints] = np.where(upper_side, 1.0, -1.0) * rng.uniform(
        0.1, 2.0, active_bounds
    )
    tau_nominal = tau_star + G_active.T @ row_multipliers + bound_push
    order = rng.permutation(G.shape[0])
    problem = build_torque_problem(
        G[order], np.zeros(G.shape[0]), h[order], tau_nominal, lower, upper
    )
    return problem, tau_star


cases = st.tuples(
    st.integers(0, 2**31),  # seed
    st.integers(0, 5),  # active rows
    st.integers(0, 15),  # inactive rows
    st.integers(0, 2),  # active bounds
)


@settings(max_examples=1500)
@given(case=cases)
def test_active_set_equals_clarabel_and_the_known_minimiser(
    case: tuple[int, int, int, int],
) -> None:
    seed, active, inactive, bounds = case
    problem, tau_star = problem_with_known_solution(seed, N_TORQUES, active, inactive, bounds)
    ours = solve_torque_problem(problem, "active_set")
    reference = solve_torque_problem(problem, "clarabel")
    assert ours.feasible and reference.feasible
    assert ours.solver == "active_set"
    np.testing.assert_allclose(ours.tau, tau_star, atol=1e-6)
    np.testing.assert_allclose(ours.tau, reference.tau, atol=1e-6)
    assert len(ours.active_rows) >= active


@settings(max_examples=1000)
@given(seed=st.integers(0, 2**31), rows=st.integers(1, 40), box=st.floats(0.5, 50.0))
def test_active_set_equals_clarabel_on_random_feasible_problems(
    seed: int, rows: int, box: float
) -> None:
    """Generic rows through a known feasible point, symmetric torque box, aggressive τ_no."""
    rng = np.random.default_rng(seed)
    feasible_point = rng.uniform(-0.5 * box, 0.5 * box, N_TORQUES)
    G = rng.normal(size=(rows, N_TORQUES))
    h = G @ feasible_point + rng.exponential(1.0, rows)
    tau_nominal = rng.normal(scale=2.0 * box, size=N_TORQUES)
    problem = build_torque_problem(G, np.zeros(rows), h, tau_nominal, -box, box)
    ours = solve_torque_problem(problem, "active_set")
    reference = solve_torque_problem(problem, "clarabel")
    assert ours.feasible and reference.feasible
    np.testing.assert_allclose(ours.tau, reference.tau, atol=1e-6 * (1 + box))


@pytest.mark.parametrize("solver", available_solvers())
def test_every_solver_finds_the_known_minimiser(solver: str) -> None:
    for seed in range(50):
        problem, tau_star = problem_with_known_solution(seed, N_TORQUES, 3, 10, 2)
        result = solve_torque_problem(problem, solver)
        assert result.feasible
        np.testing.assert_allclose(result.tau, tau_star, atol=1e-6)


def test_nominal_torque_is_returned_when_it_is_admissible() -> None:
    problem = build_torque_problem(np.eye(2), [0.0, 0.0], [1.0, 1.0], [0.5, -3.0], -5, 5)
    result = solve_torque_problem(problem)
    assert result.feasible and result.iterations == 0
    np.testing.assert_array_equal(result.tau, [0.5, -3.0])
    assert result.active_rows.size == 0


def test_single_row_is_the_papers_projection_42() -> None:
    """One active row: τ_c = A⁺(z_c − b) + (I − A⁺A) τ_no."""
    a = np.array([[1.0, 2.0, -1.0]])
    b, z_c = np.array([0.3]), np.array([-0.2])
    tau_no = np.array([2.0, 1.0, 0.0])
    pinv = np.linalg.pinv(a)
    expected = pinv @ (z_c - b) + (np.eye(3) - pinv @ a) @ tau_no
    result = solve_torque_problem(build_torque_problem(a, b, z_c, tau_no))
    np.testing.assert_allclose(result.tau, expected, atol=1e-12)
    assert result.active_rows.tolist() == [0]


def test_rows_with_infinite_bound_are_left_out_and_ids_kept() -> None:
    problem = build_torque_problem(np.eye(3), np.zeros(3), [np.inf, 1.0, np.inf], np.full(3, 4.0))
    assert problem.row_ids.tolist() == [1]
    result = solve_torque_problem(problem)
    np.testing.assert_allclose(result.tau, [4.0, 1.0, 4.0])
    assert result.active_rows.tolist() == [1]


# --- infeasible problems: defined fallback, never NaN, never unmarked τ_no -----------------


@pytest.mark.parametrize("solver", available_solvers())
def test_contradicting_rows_give_minimum_violation_and_say_so(solver: str) -> None:
    """τ₁ ≤ −1 and −τ₁ ≤ −1 (τ₁ ≥ 1) cannot both hold: least-squares split is τ₁ = 0."""
    problem = build_torque_problem(
        [[1.0, 0.0], [-1.0, 0.0]], [0.0, 0.0], [-1.0, -1.0], [3.0, 2.0], -10, 10
    )
    result = solve_torque_problem(problem, solver)
    assert not result.feasible
    assert np.all(np.isfinite(result.tau))
    np.testing.assert_allclose(result.tau, [0.0, 2.0], atol=1e-6)
    assert sorted(result.unmet_rows.tolist()) == [0, 1]
    np.testing.assert_allclose(result.shortfall, [1.0, 1.0], atol=1e-6)


def test_torque_bounds_too_tight_for_the_row() -> None:
    """A row asking for τ ≥ 20 with |τ| ≤ 12: bounds hold, the row is short by 8."""
    problem = build_torque_problem([[-1.0]], [0.0], [-20.0], [0.0], -12.0, 12.0)
    result = solve_torque_problem(problem)
    assert not result.feasible
    np.testing.assert_allclose(result.tau, [12.0], atol=1e-7)
    assert result.unmet_rows.tolist() == [0]
    np.testing.assert_allclose(result.shortfall, [8.0], atol=1e-6)
    assert result.solver.endswith("slack")


@settings(max_examples=100)
@given(seed=st.integers(0, 2**31))
def test_fallback_is_never_nan_and_within_bounds(seed: int) -> None:
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(12, N_TORQUES))
    h = rng.normal(scale=5.0, size=12) - 20.0  # mostly infeasible inside the box
    problem = build_torque_problem(G, np.zeros(12), h, rng.normal(size=N_TORQUES) * 50, -5.0, 5.0)
    result = solve_torque_problem(problem)
    assert np.all(np.isfinite(result.tau))
    assert np.all(result.tau <= 5.0 + 1e-9) and np.all(result.tau >= -5.0 - 1e-9)
    residual = problem.row_residual(result.tau)
    if result.feasible:
        assert residual.max() <= 1e-8 * (1 + np.abs(h).max())
    else:
        assert result.unmet_rows.size and np.all(result.shortfall > 0)
        np.testing.assert_allclose(
            result.shortfall, residual[np.isin(problem.row_ids, result.unmet_rows)]
        )


def test_priority_keeps_the_important_row_and_gives_up_the_other() -> None:
    """τ₁ ≤ −1 (level 0) and τ₁ ≥ 1 (level 1) conflict: level 0 holds exactly, level 1
    takes the whole shortfall of 2 — without priorities both would be short by 1."""
    problem = build_torque_problem(
        [[1.0, 0.0], [-1.0, 0.0]], [0.0, 0.0], [-1.0, -1.0], [3.0, 2.0], -10, 10, priority=[0, 1]
    )
    result = solve_torque_problem(problem)
    assert not result.feasible
    np.testing.assert_allclose(result.tau, [-1.0, 2.0], atol=1e-6)
    assert result.unmet_rows.tolist() == [1]
    np.testing.assert_allclose(result.shortfall, [2.0], atol=1e-6)
    swapped = build_torque_problem(
        [[1.0, 0.0], [-1.0, 0.0]], [0.0, 0.0], [-1.0, -1.0], [3.0, 2.0], -10, 10, priority=[1, 0]
    )
    assert solve_torque_problem(swapped).unmet_rows.tolist() == [0]


def test_a_problem_that_only_a_preference_leaves_without_solution_is_feasible() -> None:
    """τ₁ ≤ −1 (level 0) against the preference τ₁ ≥ 1 (level 1) whose guarantee is
    τ₁ ≥ −2: the preference is relaxed to its guarantee, τ₁ = −1 comes as close to it as
    level 0 allows, and the step is feasible and names the row relaxed. With no room
    (guarantee = preference), or a guarantee that level 0 excludes too (τ₁ ≥ 0.5), it is
    not."""
    rows = ([[1.0, 0.0], [-1.0, 0.0]], [0.0, 0.0], [-1.0, -1.0], [3.0, 2.0], -10, 10)

    def solved(guarantee: list[float]):
        problem = build_torque_problem(*rows, priority=[0, 1], guarantee_bound=guarantee)
        return solve_torque_problem(problem)

    result = solved([-1.0, 2.0])
    assert result.feasible and result.unmet_rows.size == 0
    np.testing.assert_allclose(result.tau, [-1.0, 2.0], atol=1e-6)
    assert result.relaxed_rows.tolist() == [1]
    assert not solved([-1.0, -1.0]).feasible
    short = solved([-1.0, -0.5])
    assert not short.feasible and short.unmet_rows.tolist() == [1]
    assert short.relaxed_rows.tolist() == [1]
    np.testing.assert_allclose(short.shortfall, [1.5], atol=1e-6)  # beyond its guarantee


@settings(max_examples=60)
@given(seed=st.integers(0, 2**31))
def test_preferences_never_cost_a_guarantee(seed: int) -> None:
    """On random problems with room on some rows: the problem is feasible exactly when the
    one with those rows at their guarantee is, and then every row meets its guarantee and
    only preference rows are named relaxed."""
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(12, N_TORQUES))
    h = rng.normal(scale=5.0, size=12) - 12.0
    room = np.where(rng.random(12) < 0.5, rng.exponential(10.0, 12), 0.0)
    tau_no = rng.normal(size=N_TORQUES) * 50
    priority = rng.integers(0, 3, size=12)
    args = (G, np.zeros(12), h, tau_no, -5.0, 5.0)
    preferred = solve_torque_problem(
        build_torque_problem(*args, priority=priority, guarantee_bound=h + room)
    )
    relaxed = solve_torque_problem(
        build_torque_problem(G, np.zeros(12), h + room, tau_no, -5.0, 5.0, priority=priority)
    )
    assert preferred.feasible == relaxed.feasible
    assert np.all(np.abs(preferred.tau) <= 5.0 + 1e-9)
    if preferred.feasible:
        tol = 1e-6 * (1 + np.abs(h + room).max())
        assert (G @ preferred.tau - (h + room)).max() <= tol
        assert preferred.unmet_rows.size == 0
        assert np.all(room[preferred.relaxed_rows] > 0)  # only preferences are relaxed


def test_guarantee_bounds_are_checked() -> None:
    """guarantee_bound must be (m,) values ≥ z_max: the error names the field."""
    rows = ([[1.0], [-1.0]], [0.0, 0.0], [1.0, 1.0], [0.0], -1, 1)
    for wrong in ([0.0, 2.0], [2.0], [np.nan, 2.0]):
        with pytest.raises(InvalidInputError, match=r"guarantee_bound: expected \(2,\)"):
            build_torque_problem(*rows, guarantee_bound=wrong)


def test_a_level_that_the_torque_box_cannot_meet_still_gets_its_least_slack() -> None:
    """Level 0 asks τ₁ ≥ 20 with |τ| ≤ 12 (short by 8, τ₁ = 12); level 1 asks τ₁ ≤ 0 and
    gives way entirely rather than pull level 0 further from its bound."""
    problem = build_torque_problem(
        [[-1.0], [1.0]], [0.0, 0.0], [-20.0, 0.0], [0.0], -12, 12, priority=[0, 1]
    )
    result = solve_torque_problem(problem)
    np.testing.assert_allclose(result.tau, [12.0], atol=1e-6)
    np.testing.assert_allclose(result.shortfall, [8.0, 12.0], atol=1e-6)


@settings(max_examples=60)
@given(seed=st.integers(0, 2**31))
def test_prioritised_fallback_is_lexicographic(seed: int) -> None:
    """On random infeasible problems with three levels: the most important level's total
    shortfall is no larger than the plain least-squares fallback gives it, and every level
    that the rows of earlier levels leave feasible is met exactly."""
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(12, N_TORQUES))
    h = rng.normal(scale=5.0, size=12) - 15.0
    tau_no = rng.normal(size=N_TORQUES) * 50
    priority = rng.integers(0, 3, size=12)
    plain = build_torque_problem(G, np.zeros(12), h, tau_no, -5.0, 5.0)
    ranked = build_torque_problem(G, np.zeros(12), h, tau_no, -5.0, 5.0, priority=priority)
    plain_result, ranked_result = solve_torque_problem(plain), solve_torque_problem(ranked)
    assert np.all(np.abs(ranked_result.tau) <= 5.0 + 1e-9)
    tol = 1e-6 * (1 + np.abs(h).max())

    def shortfall(result, level: int) -> float:
        residual = np.maximum(plain.row_residual(result.tau), 0.0)
        return float(np.linalg.norm(residual[priority == level]))

    assert shortfall(ranked_result, 0) <= shortfall(plain_result, 0) + tol
    if shortfall(ranked_result, 0) <= tol:  # level 0 met: is level 0 ∪ 1 feasible too?
        both = build_torque_problem(
            G[priority <= 1],
            np.zeros(int((priority <= 1).sum())),
            h[priority <= 1],
            tau_no,
            -5.0,
            5.0,
        )
        if solve_torque_problem(both).feasible:
            assert shortfall(ranked_result, 1) <= tol


def test_irreducible_infeasible_rows_name_the_rows_that_conflict() -> None:
    """τ₁ ≤ −1 and τ₁ ≥ 1 conflict; τ₂ ≤ 5 and τ₁ + τ₂ ≤ 100 are bystanders."""
    from safe_invariance_env.core.solvers import irreducible_infeasible_rows

    G = [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [1.0, 1.0]]
    problem = build_torque_problem(G, np.zeros(4), [-1.0, 5.0, -1.0, 100.0], [0.0, 0.0], -10, 10)
    assert irreducible_infeasible_rows(problem).tolist() == [0, 2]
    box = build_torque_problem([[-1.0]], [0.0], [-20.0], [0.0], -12.0, 12.0)
    assert irreducible_infeasible_rows(box).tolist() == [0]  # one row against the box
    feasible = build_torque_problem([[1.0]], [0.0], [1.0], [0.0], -12.0, 12.0)
    assert irreducible_infeasible_rows(feasible).size == 0


def test_torque_scale_needed_is_the_box_fraction_the_rows_ask_for() -> None:
    """τ₁ ≥ 15 in a ±12 N·m box needs 1.25 of it; τ₁ ≥ 6 needs 0.5; τ₁ ≥ 6 with τ₁ ≤ −1
    needs any torque at all (inf); an unbounded second joint stays free (the row
    τ₁ + τ₂ ≥ 30 costs nothing then)."""
    from safe_invariance_env.core.solvers import torque_scale_needed

    assert torque_scale_needed(
        build_torque_problem([[-1.0]], [0.0], [-15.0], [0.0], -12.0, 12.0)
    ) == pytest.approx(1.25)
    assert torque_scale_needed(
        build_torque_problem([[-1.0]], [0.0], [-6.0], [0.0], -12.0, 12.0)
    ) == pytest.approx(0.5)
    conflict = build_torque_problem([[-1.0], [1.0]], [0.0, 0.0], [-6.0, -1.0], [0.0], -12, 12)
    assert torque_scale_needed(conflict) == np.inf
    free = build_torque_problem(
        [[-1.0, 0.0], [-1.0, -1.0]],
        [0, 0],
        [-6.0, -30.0],
        [0.0, 0.0],
        [-12, -np.inf],
        [12, np.inf],
    )
    assert torque_scale_needed(free) == pytest.approx(0.5)
    shifted = build_torque_problem([[-1.0]], [0.0], [-15.0], [0.0], 5.0, 15.0)  # centre 10
    assert torque_scale_needed(shifted) == pytest.approx(1.0)


def test_priority_must_be_nonnegative_integers_one_per_row() -> None:
    with pytest.raises(InvalidInputError, match=r"priority: expected \(2,\) non-negative"):
        build_torque_problem([[1.0], [-1.0]], [0, 0], [1, 1], [0.0], priority=[0.5, 1])
    with pytest.raises(InvalidInputError, match="priority"):
        build_torque_problem([[1.0], [-1.0]], [0, 0], [1, 1], [0.0], priority=[0])


# --- registry ------------------------------------------------------------------------------


def test_registry_has_the_analytic_solver_and_installed_qpsolvers_backends() -> None:
    names = available_solvers()
    assert names[0] == "active_set"
    assert {"clarabel", "daqp"} <= set(names)


def test_unknown_solver_lists_the_available_ones() -> None:
    with pytest.raises(
        SolverNotFoundError, match=r"unknown solver 'gurobi'; available: active_set, "
    ):
        get_solver("gurobi")
    with pytest.raises(SolverNotFoundError, match="Did you mean 'clarabel'"):
        get_solver("clarabell")


def test_the_fallback_plans_with_physical_rows_held() -> None:
    """τ₁ ≥ 5 (level 0, a keep-out row) conflicts with τ₁ ≤ 2 (level 1). Without physical
    rows the plan keeps level 0 (τ₁ = 5); with the world holding τ₁ ≤ 0 (a joint at its
    stop) no plan the arm can follow keeps it, and the fallback says so: row 0 unmet, row 1
    met, the physical row not reported."""
    from safe_invariance_env.core.solvers import minimum_violation_solution
    from safe_invariance_env.core.torque_problem import LinearRows, TorqueProblem

    G = np.array([[-1.0, 0.0], [1.0, 0.0]])
    h = np.array([-5.0, 2.0])
    box = np.full(2, 10.0)
    plain = TorqueProblem(np.zeros(2), G, h, -box, box, np.arange(2), np.array([0, 1]))
    solution = minimum_violation_solution(plain)
    assert solution.tau[0] == pytest.approx(5.0, abs=1e-6)
    assert solution.unmet_rows.tolist() == [1]
    held = dataclasses.replace(plain, physical=LinearRows(np.array([[1.0, 0.0]]), np.zeros(1)))
    solution = minimum_violation_solution(held)
    assert solution.tau[0] <= 1e-6
    assert solution.unmet_rows.tolist() == [0]
    assert not solution.feasible
    assert solution.shortfall[0] == pytest.approx(5.0, abs=1e-5)
