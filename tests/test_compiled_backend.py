"""The compiled backend against the numpy reference: per function, per step, per rollout.

Parity is round-off: the kernels repeat the reference's operations, but matrix products
sum in another order than BLAS, so a = c M⁻¹ differs by ~1e-15 relative and a torque
problem passes that on, amplified by its conditioning.
"""

from __future__ import annotations

import collections
import copy
import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from controllers import CONTROLLERS
from test_constraints import below_ceiling

import safe_invariance_env  # noqa: F401  (registers the env)
from safe_invariance_env import InvarianceShield
from safe_invariance_env.constraints import (
    Box,
    CartesianSpeedLimit,
    FunctionConstraint,
    HalfSpaces,
    InsideCylinder,
    JointPositionLimits,
    JointVelocityLimits,
    MovingSpheres,
    static_centers,
)
from safe_invariance_env.core.boundedness import lyapunov_row
from safe_invariance_env.core.invariance import EXACT_CHAIN_TOLERANCE, invariance_function
from safe_invariance_env.core.solvers import (
    InfeasibleProblemError,
    StackedRows,
    WarmStart,
    solve_active_set,
    solve_torque_problem,
    stack_rows,
)
from safe_invariance_env.core.torque_problem import TorqueProblem
from safe_invariance_env.errors import InvalidInputError
from safe_invariance_env.robots import MujocoRobotModel
from safe_invariance_env.robots.panda import PANDA_HOME
from safe_invariance_env.shield import TorqueShield, backends

pytest.importorskip("numba")
kernels = pytest.importorskip("safe_invariance_env.shield.compiled.kernels")

ENV_ID = "SafeInvariance/PandaHuman-v0"
SCENARIO = {"conflict_probability": 1.0, "pushes": {"rate": 1.0}}
TORQUE_TOL = 1e-9  # N·m
#: N·m: a step solved by the slack-QP fallback (an interior-point solver, the same Python
#: code on both backends) passes the backends' round-off on, amplified.
SLACK_TORQUE_TOL = 1e-5


@pytest.fixture(scope="module")
def panda():
    env = gym.make(ENV_ID).unwrapped
    env.reset(seed=3)
    yield env
    env.close()


def _spread_norm(env, point: str) -> float:
    """‖Λ‖₂ of ``point`` on the env's arm: a bound on ‖∇²p_z‖₂ (PointCurvature)."""
    model = MujocoRobotModel(env.model, [f"joint{i}" for i in range(1, 8)])
    return float(np.linalg.eigvalsh(model.point_curvature([point])[point].spread)[-1])


def _every_type(env) -> list:
    """Every built-in constraint type, twice for spheres, with a Python row in between, and
    any other registered compiled type's ``example`` (so a new type is here without an edit);
    the per-type parity of each registered type's own rows is ``tests/test_compiled_rows.py``.

    Some rows are parallel (a joint's position and velocity limits both have c = e_j): a
    guessed set holding both has a singular Gram matrix in (42), and round-off decides
    whether its Cholesky factor exists, so the backends may take different paths (solver
    iterations) to the same minimiser.
    """
    from safe_invariance_env.shield.compiled.registry import COMPILED_TYPES

    points = env.config.protected_points
    rng = np.random.default_rng(5)
    limits = env.limits
    constraints = [
        MovingSpheres(points, env.human_state, env.human_radii + 1e-3),
        # y = p_z − h: ‖∇²y‖₂ ≤ ‖Λ‖₂ of the ee point (PointCurvature), for δ > 0
        FunctionConstraint(
            below_ceiling, relative_degree=2, points=["ee"], curvature=_spread_norm(env, "ee")
        ),
        HalfSpaces(points[:3], [[0.0, 0.0, -1.0], [1.0, 0.2, 0.0]], [0.0, 0.9]),
        MovingSpheres(["ee", "hand"], static_centers(rng.uniform(-0.8, 0.8, (5, 3))), [0.1] * 5),
        Box(points[-1], [-0.9, -0.9, 0.0], [0.9, 0.9, 1.3]),
        JointPositionLimits(limits.position_lower + 0.02, limits.position_upper - 0.02),
        JointVelocityLimits(limits.velocity - 0.01),
        CartesianSpeedLimit(["ee", "hand"], 1.2),
        InsideCylinder(["link3", "link4"], 0.6, (0.02, -0.01)),
    ]
    listed = {type(c) for c in constraints}
    lower, upper = limits.position_lower, limits.position_upper
    constraints += [
        kind.example(points, lower, upper) for kind in COMPILED_TYPES if kind not in listed
    ]
    return constraints


def _pair(env, constraints, **options) -> tuple[TorqueShield, TorqueShield]:
    tau_max = env.limits.torque
    make = lambda backend: TorqueShield(  # noqa: E731
        env.robot_model(),
        constraints,
        tau_min=-tau_max,
        tau_max=tau_max,
        dt=1e-3,
        backend=backend,
        **options,
    )
    return make("numpy"), make("compiled")


def _random_state(env, shield, rng):
    limits = env.limits
    q = rng.uniform(limits.position_lower, limits.position_upper)
    qdot = rng.uniform(-1.0, 1.0, 7) * limits.velocity
    return shield.model.evaluate(q, qdot, shield.points)


def _assert_steps_agree(reference, compiled) -> None:
    for name in ("y", "ydot", "a", "b", "d", "a_dot", "b_dot"):
        ours, theirs = getattr(compiled.rows, name), getattr(reference.rows, name)
        if theirs is None:
            assert ours is None, name
            continue
        scale = 1.0 + np.abs(theirs).max()
        assert np.abs(ours - theirs).max() <= 1e-12 * scale, name
    np.testing.assert_array_equal(compiled.rows.relative_degree, reference.rows.relative_degree)
    assert compiled.rows.labels == reference.rows.labels
    for name in ("phi", "z_max", "z_nominal"):
        ours, theirs = getattr(compiled.control, name), getattr(reference.control, name)
        finite = np.isfinite(theirs)
        np.testing.assert_array_equal(np.isfinite(ours), finite, err_msg=name)
        scale = 1.0 + np.abs(theirs[finite]).max(initial=0.0)
        assert np.abs(ours[finite] - theirs[finite]).max(initial=0.0) <= 1e-11 * scale, name
    assert compiled.feasible == reference.feasible
    slack = reference.control.solution.solver.endswith("-slack")
    assert np.abs(compiled.tau - reference.tau).max() <= (SLACK_TORQUE_TOL if slack else TORQUE_TOL)
    if reference.feasible:
        solution, theirs = compiled.control.solution, reference.control.solution
        np.testing.assert_array_equal(solution.active_rows, theirs.active_rows)
        assert solution.solver == theirs.solver


LAWS = [
    {"plant": "semi_implicit_euler"},
    {"plant": "continuous"},
    {"mode": "paper"},
    {"plant": "semi_implicit_euler", "disturbance_bound": 2.0, "drift": 0.5},
]


@pytest.mark.parametrize("options", LAWS, ids=lambda o: "-".join(map(str, o.values())))
def test_every_constraint_type_matches_the_reference_on_random_states(panda, options) -> None:
    reference, compiled = _pair(panda, _every_type(panda), **options)
    rng = np.random.default_rng(11)
    corrected = 0
    for k in range(60):
        state = _random_state(panda, reference, rng)
        tau_no = rng.uniform(-1.0, 1.0, 7) * panda.limits.torque
        tau_ext = rng.normal(0.0, 3.0, 7) if k % 2 else None
        theirs = reference.from_state(state, 0.01 * k, tau_no, tau_ext)
        ours = compiled.from_state(state, 0.01 * k, tau_no, tau_ext)
        _assert_steps_agree(theirs, ours)
        corrected += theirs.corrected
    assert corrected > 10  # the problems exercised the solver, not only τ_no


@pytest.mark.parametrize("exact_chain", [False, True], ids=["approximate", "exact-chain"])
def test_cylinder_rows_match_the_reference(panda, exact_chain: bool) -> None:
    """InsideCylinder's compiled rows (and its y at q⁺ in the exact chain) against the
    reference, on runs of physics steps inside the cylinder whose links 3 and 4 move
    outwards, so that its rows bind (the other rows as PandaHuman-v0's). A run ends at an
    infeasible step (whose slack QP is the same Python solver on both backends)."""
    cylinder = InsideCylinder(["link3", "link4"], 0.249, (0.01, -0.02), priority="keep_out")
    constraints = [*panda.shield_constraints(), cylinder]
    reference, compiled = _pair(
        panda, constraints, plant="semi_implicit_euler", exact_chain=exact_chain
    )
    limits = panda.limits
    rng = np.random.default_rng(8)
    binding = 0
    for run in range(12):
        q = rng.uniform(limits.position_lower + 0.3, limits.position_upper - 0.3)
        q[1] = rng.choice([-1.0, 1.0]) * rng.uniform(0.6, 0.8)  # link 3 at 0.18-0.23 m
        qdot = rng.uniform(-0.5, 0.5, 7) * limits.velocity
        qdot[1] = np.sign(q[1]) * rng.uniform(0.5, 1.5)  # outwards
        state = reference.model.evaluate(q, qdot, reference.points)
        for k in range(25):
            tau_no = rng.uniform(-1.0, 1.0, 7) * limits.torque
            t = 0.01 * run + 1e-3 * k
            theirs = reference.from_state(state, t, tau_no, None)
            ours = compiled.from_state(state, t, tau_no, None)
            assert ours.feasible == theirs.feasible
            if not theirs.feasible:  # a corner of the random start (P4): the next run
                break
            _assert_steps_agree(theirs, ours)
            labels = np.array(theirs.rows.labels)[theirs.control.solution.active_rows]
            binding += any(label.startswith("cylinder@") for label in labels)
            drive = theirs.tau - state.bias
            qdot = state.qdot + 1e-3 * np.linalg.solve(state.mass_matrix, drive)
            state = reference.model.evaluate(state.q + 1e-3 * qdot, qdot, reference.points)
    assert binding > 20, binding


@pytest.mark.parametrize("python_row", [False, True], ids=["compiled-check", "python-check"])
def test_exact_chain_on_every_constraint_type_matches_the_reference(panda, python_row) -> None:
    """docs/guarantee.md §4 on both backends, on every constraint type: runs of physics
    steps that follow the Euler step of the reference's τ_c (so that w_k is the chain's),
    with a velocity kick now and then (a model error the check must catch and re-solve
    for, and with two re-solves on some steps cannot settle: infeasible, P4). With a Python
    row the compiled backend checks the chain in Python."""
    constraints = [
        c for c in _every_type(panda) if python_row or not isinstance(c, FunctionConstraint)
    ]
    # Two re-solves: few enough that some model errors do not settle (infeasible, P4)
    reference, compiled = _pair(
        panda, constraints, plant="semi_implicit_euler", exact_chain=True, exact_chain_iterations=2
    )
    approximate, _ = _pair(panda, constraints, plant="semi_implicit_euler", exact_chain=False)
    assert compiled._compiled.checks_exact_chain is not python_row
    rng = np.random.default_rng(4)
    resolved = corrected = unmet = 0
    for k in range(120):
        if k % 30 == 0:  # a new run (not one physics step after the last: w_k = ẏ)
            state = _random_state(panda, reference, rng)
        tau_no = rng.uniform(-1.0, 1.0, 7) * panda.limits.torque
        tau_ext = rng.normal(0.0, 3.0, 7) if k % 2 else None
        t = 1e-3 * k + 0.1 * (k // 30)
        theirs = reference.from_state(state, t, tau_no, tau_ext)
        ours = compiled.from_state(state, t, tau_no, tau_ext)
        assert ours.feasible == theirs.feasible
        assert np.abs(ours.tau - theirs.tau).max() <= TORQUE_TOL
        if theirs.feasible:
            _assert_steps_agree(theirs, ours)
        else:
            solution, reference_solution = ours.control.solution, theirs.control.solution
            np.testing.assert_array_equal(solution.unmet_rows, reference_solution.unmet_rows)
            shortfall = np.abs(solution.shortfall - reference_solution.shortfall)
            assert shortfall.max() <= EXACT_CHAIN_TOLERANCE  # m/s², the check's own tolerance
        law = approximate.from_state(state, t, tau_no, tau_ext).control.z_max
        resolved += not np.array_equal(law, theirs.control.z_max)
        corrected += theirs.corrected
        unmet += not theirs.feasible
        drive = theirs.tau + (0.0 if tau_ext is None else tau_ext) - state.bias
        qdot = state.qdot + 1e-3 * np.linalg.solve(state.mass_matrix, drive)
        if k % 3 == 0:
            qdot = qdot + rng.normal(0.0, 0.05, 7)
        state = reference.model.evaluate(state.q + 1e-3 * qdot, qdot, reference.points)
    assert corrected > 10 and resolved > 5 and unmet > 0, (corrected, resolved, unmet)


def test_exact_chain_matches_the_reference_along_a_rollout() -> None:
    """A numpy-shielded rollout with ``exact_chain``; at every physics step a compiled
    shield with it, and one without, see the same MjData: the compiled check gives the
    reference's τ_c, and it changes τ_c where the approximate chain alone would not."""
    env = InvarianceShield(gym.make(ENV_ID, **SCENARIO), backend="numpy", exact_chain=True)
    reference = env.shield
    controller = reference.controller
    make = lambda exact_chain: TorqueShield(  # noqa: E731
        reference.model, reference.constraints.constraints, tau_min=controller.tau_min,
        tau_max=controller.tau_max, dt=reference.dt, plant=controller.plant,
        backend="compiled", exact_chain=exact_chain,
    )  # fmt: skip
    exact, approximate = make(True), make(False)
    assert exact._compiled.checks_exact_chain
    differences, steps, changed = [], [], 0
    shielded_filter = env._filter

    def all_three(model, data, tau_nominal, tau_external):
        nonlocal changed
        tau = shielded_filter(model, data, tau_nominal, tau_external)
        ours = exact.from_data(data, tau_nominal, tau_external)
        plain = approximate.from_data(data, tau_nominal, tau_external)
        differences.append(float(np.abs(ours.tau - tau).max()))
        changed += float(np.abs(ours.tau - plain.tau).max()) > 1e-6
        steps.append((env.last_step, ours))
        return tau

    env.unwrapped.torque_filter = all_three
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(40):
        obs, *_ = env.step(CONTROLLERS["adversarial"](env.unwrapped, obs, rng))
    env.close()
    assert len(steps) > 700 and changed > 10, (len(steps), changed)
    assert max(differences) <= TORQUE_TOL
    for theirs, ours in steps[::5]:
        _assert_steps_agree(theirs, ours)


def test_the_theorem3_row_joins_the_compiled_rows(panda) -> None:
    def lyapunov(state, t, tau_no):
        error = np.concatenate([0.3 - state.q, -state.qdot])
        gradient = error  # V = ½‖e‖²
        G = np.vstack([np.zeros((7, 7)), state.solve_mass(np.eye(7))])
        drift = -np.concatenate([state.qdot, -state.solve_mass(state.bias)])
        return lyapunov_row(-gradient, G, drift, 0.5 * error @ error, 1.0, 2.0, tau_no)

    reference, compiled = _pair(panda, _every_type(panda)[:3], lyapunov=lyapunov)
    rng = np.random.default_rng(2)
    for _k in range(30):
        state = _random_state(panda, reference, rng)
        tau_no = rng.uniform(-1.0, 1.0, 7) * panda.limits.torque
        _assert_steps_agree(
            reference.from_state(state, 0.0, tau_no), compiled.from_state(state, 0.0, tau_no)
        )


@pytest.mark.parametrize("case", ["weak motors", "daqp"])
def test_fallbacks_and_python_solvers_match_the_reference(panda, case) -> None:
    """Infeasible problems take the reference's slack QP; other solvers run in Python."""
    constraints = _every_type(panda)
    if case == "weak motors":  # 3 % of the torque: many steps cannot meet every row
        tau_max = 0.03 * panda.limits.torque
        make = lambda backend: TorqueShield(  # noqa: E731
            panda.robot_model(), constraints, tau_min=-tau_max, tau_max=tau_max, dt=1e-3,
            plant="semi_implicit_euler", backend=backend,
        )  # fmt: skip
        reference, compiled = make("numpy"), make("compiled")
    else:
        reference, compiled = _pair(panda, constraints, solver="daqp")
    rng = np.random.default_rng(8)
    infeasible = 0
    for _ in range(40):
        state = _random_state(panda, reference, rng)
        tau_no = rng.uniform(-1.0, 1.0, 7) * panda.limits.torque
        theirs = reference.from_state(state, 0.0, tau_no)
        ours = compiled.from_state(state, 0.0, tau_no)
        assert ours.control.solution.solver == theirs.control.solution.solver
        assert ours.feasible == theirs.feasible
        infeasible += not theirs.feasible
        if theirs.feasible:
            _assert_steps_agree(theirs, ours)
        else:
            assert np.abs(ours.tau - theirs.tau).max() <= SLACK_TORQUE_TOL
            np.testing.assert_array_equal(
                ours.control.solution.unmet_rows, theirs.control.solution.unmet_rows
            )
    assert infeasible > 5 if case == "weak motors" else infeasible == 0


def _weak_motor_backends(env) -> tuple[TorqueShield, TorqueShield, np.ndarray]:
    """Reference and compiled shields on ``env``'s rows with 20 % of the Panda's torque."""
    tau_max = 0.2 * env.limits.torque
    make = lambda backend: TorqueShield(  # noqa: E731
        env.robot_model(), env.shield_constraints(), tau_min=-tau_max, tau_max=tau_max,
        dt=1e-3, plant="semi_implicit_euler", backend=backend,
    )  # fmt: skip
    reference, compiled = make("numpy"), make("compiled")
    assert compiled._compiled.checks_exact_chain
    return reference, compiled, tau_max


def _same_relaxation(reference, compiled, state, tau_no):
    """Both backends' step: the same feasibility and relaxed rows, τ to the slack QP's
    round-off; returns the reference's."""
    theirs = reference.from_state(state, 0.0, tau_no)
    ours = compiled.from_state(state, 0.0, tau_no)
    assert ours.feasible == theirs.feasible
    np.testing.assert_array_equal(ours.preferences_relaxed, theirs.preferences_relaxed)
    assert np.abs(ours.tau - theirs.tau).max() <= SLACK_TORQUE_TOL
    return theirs


def test_relaxed_speed_preferences_match_the_reference(panda) -> None:
    """PandaHuman-v0's rows (speed rows at 0.8 of the limits, room up to the limits) with
    weak motors (20 % of the torque) and speeds up to the limits: many steps relax the
    preference. The compiled kernel leaves them to the reference's fallback and checks the
    exact chain on its own w; both backends relax the same rows, to the slack QP's
    round-off, and the relaxed steps meet the true speed limits at the next step."""
    reference, compiled, tau_max = _weak_motor_backends(panda)
    limits = panda.limits
    rng = np.random.default_rng(4)
    relaxed = infeasible = 0
    for _ in range(150):
        q = rng.uniform(limits.position_lower + 0.4, limits.position_upper - 0.4)
        qdot = rng.uniform(-0.95, 0.95, 7) * limits.velocity
        state = reference.model.evaluate(q, qdot, reference.points)
        tau_no = rng.uniform(-1.0, 1.0, 7) * tau_max
        theirs = _same_relaxation(reference, compiled, state, tau_no)
        infeasible += not theirs.feasible
        if theirs.feasible and theirs.preferences_relaxed.size:
            relaxed += 1
            qddot = np.linalg.solve(state.mass_matrix, theirs.tau - state.bias)
            assert np.all(np.abs(qdot + 1e-3 * qddot) <= limits.velocity - 0.01 + 1e-9)
    assert relaxed > 5, (relaxed, infeasible)


def test_relaxed_joint_range_preferences_match_the_reference() -> None:
    """PandaHuman-v0 with ``shield_joint_room`` = 0.2 rad (joint rows of relative degree 2
    at 0.2 rad inside their limits, room up to them) and weak motors (20 % of the torque),
    joints inside the room and heading out: many steps relax the preference. Both backends
    relax the same rows, to the slack QP's round-off, and every relaxed step that starts
    with Φ ≤ 0 of the guarantee (the limits) keeps it at the next step."""
    env = gym.make(ENV_ID, shield_joint_room=0.2).unwrapped
    env.reset(seed=3)
    reference, compiled, tau_max = _weak_motor_backends(env)
    limits = env.limits
    room = reference.constraints.preference_room
    assert room is not None and np.isclose(room, 0.2).sum() == 14  # and the speed rows'
    rng = np.random.default_rng(5)
    relaxed = 0
    for _ in range(150):
        side = rng.choice([-1.0, 1.0], 7)
        depth = rng.uniform(0.0, 0.2, 7)  # into the room, from the preferred range's end
        q = np.where(
            side > 0, limits.position_upper - 0.22 + depth, limits.position_lower + 0.22 - depth
        )
        qdot = side * rng.uniform(0.0, 0.5, 7) * limits.velocity
        state = reference.model.evaluate(q, qdot, reference.points)
        tau_no = rng.uniform(-1.0, 1.0, 7) * tau_max
        theirs = _same_relaxation(reference, compiled, state, tau_no)
        if not (theirs.feasible and theirs.preferences_relaxed.size):
            continue
        relaxed += 1
        now = reference.constraints.rows(state, 0.0)
        phi_now = invariance_function(now.y - room, now.ydot, reference.gamma, now.relative_degree)
        qddot = np.linalg.solve(state.mass_matrix, theirs.tau - state.bias)
        qdot_next = qdot + 1e-3 * qddot
        after = reference.constraints.rows(
            reference.model.evaluate(q + 1e-3 * qdot_next, qdot_next, reference.points), 0.0
        )
        phi_next = invariance_function(
            after.y - room, after.ydot, reference.gamma, after.relative_degree
        )
        kept = np.isclose(room, 0.2) & (phi_now <= 0.0)  # joint rows inside their guarantee
        assert phi_next[kept].max() <= 1e-9
    env.close()
    assert relaxed > 5, relaxed


def test_what_the_kernels_leave_to_the_reference(panda) -> None:
    """A mass matrix without a Cholesky factor is solved by LU, a non-finite input raises."""
    reference, compiled = _pair(panda, _every_type(panda))
    state = _random_state(panda, reference, np.random.default_rng(1))
    indefinite = dataclasses.replace(state, mass_matrix=state.mass_matrix - 5.0 * np.eye(7))
    tau_no = np.full(7, 3.0)
    theirs = reference.from_state(indefinite, 0.0, tau_no)
    ours = compiled.from_state(indefinite, 0.0, tau_no)
    np.testing.assert_array_equal(ours.tau, theirs.tau)  # the same code ran
    for bad in (np.array([np.nan, 0, 0, 0, 0, 0, 0.0]), np.zeros(6)):
        with pytest.raises(InvalidInputError) as expected:
            reference.from_state(state, 0.0, bad)
        with pytest.raises(InvalidInputError) as ours_raised:
            compiled.from_state(state, 0.0, bad)
        assert str(ours_raised.value) == str(expected.value)
    with pytest.raises(InvalidInputError):
        compiled.from_state(state, 0.0, tau_no, np.array([np.inf, 0, 0, 0, 0, 0, 0]))


def _random_problem(rng, rows: int, infeasible: bool) -> TorqueProblem:
    n = 7
    G = rng.normal(size=(rows, n))
    tau_no = rng.normal(0.0, 20.0, n)
    h = G @ tau_no - rng.uniform(-5.0, 20.0, rows)  # many rows violated by τ_no
    if infeasible:  # two opposite rows with an empty strip between them
        G[1] = -G[0]
        h[1] = -h[0] - 1.0
    upper = np.full(n, 40.0)
    return TorqueProblem(tau_no, G, h, -upper, upper, np.arange(rows))


def _compiled_solve(problem: TorqueProblem, warm: np.ndarray):
    stacked = stack_rows(problem)
    total, n = stacked.d.shape[0], problem.n
    tau, residual = np.empty(n), np.empty(total)
    status, iterations = kernels.solve_stacked(
        np.ascontiguousarray(stacked.C),
        stacked.d.copy(),
        stacked.tolerance,
        stacked.residual,
        total,
        problem.tau_nominal,
        warm,
        np.empty(n + 2, dtype=np.int64),
        np.empty(total, dtype=np.int64),
        np.empty(3 * (n + 1) ** 2 + 5 * (n + 1)),
        tau,
        residual,
    )
    return status, iterations, tau


def test_the_active_set_qp_matches_the_reference_with_warm_start_and_infeasible() -> None:
    rng = np.random.default_rng(0)
    seen = {"nominal": 0, "guessed": 0, "goldfarb_idnani": 0, "infeasible": 0}
    for k in range(600):
        problem = _random_problem(rng, int(rng.integers(2, 30)), infeasible=k % 5 == 0)
        warm_start = WarmStart()
        stacked = stack_rows(problem, warm_start)
        try:
            theirs, residual, iterations = solve_active_set(stacked)
            feasible = bool((residual <= stacked.tolerance).all())
        except InfeasibleProblemError:
            feasible = False
        status, our_iterations, ours = _compiled_solve(problem, np.full(2 + 60, -1))
        if not feasible:
            assert status == kernels.STATUS_INFEASIBLE
            seen["infeasible"] += 1
            continue
        assert status in (kernels.STATUS_NOMINAL, kernels.STATUS_SOLVED)
        assert np.abs(ours - theirs).max() <= TORQUE_TOL
        assert our_iterations == iterations
        if iterations == 0:
            seen["nominal"] += 1
        elif len(np.flatnonzero(stacked.residual > stacked.tolerance)) > problem.n:
            seen["goldfarb_idnani"] += 1
        else:
            seen["guessed"] += 1
    assert min(seen.values()) > 0, seen


def test_the_warm_start_is_the_references() -> None:
    rng = np.random.default_rng(4)
    reference = WarmStart()
    while True:  # a feasible problem that needs the solver
        problem = _random_problem(rng, 12, infeasible=False)
        solution = solve_torque_problem(problem, "active_set", reference)
        if solution.feasible and solution.iterations:
            break
    warm = np.full(2 + 40, -1)
    _compiled_solve(problem, warm)
    assert warm[0] == reference.size
    np.testing.assert_array_equal(warm[2 : 2 + warm[1]], reference.active)
    nudged = TorqueProblem(
        problem.tau_nominal + 0.01, problem.G, problem.h, problem.lower, problem.upper,
        problem.row_ids,
    )  # fmt: skip
    step = solve_torque_problem(nudged, "active_set", reference)
    _status, iterations, tau = _compiled_solve(nudged, warm)
    assert iterations == step.iterations == 1  # the warm start was the answer
    assert np.abs(tau - step.tau).max() <= TORQUE_TOL


def _shadowed(backend_under_test: str, mode: str, seed: int, env_steps: int):
    """A numpy-shielded rollout; at every physics step a compiled shield sees the same data.

    Both without the exact chain: this is the parity of the rows and of (36)'s solver on
    recorded problems. The exact chain's re-solves take their bounds from a chain input
    (y⁺ − 2y + y⁻)/Δt² whose round-off, ulp(q)/Δt² ≈ 4e-10 m/s², is above what 1e-9 N·m
    allows through some active sets; its parity is
    ``test_exact_chain_matches_the_reference_along_a_rollout``'s.
    """
    exact_chain = False
    env = InvarianceShield(
        gym.make(ENV_ID, **SCENARIO), backend="numpy", mode=mode, exact_chain=exact_chain
    )
    reference = env.shield
    controller = reference.controller
    other = TorqueShield(
        reference.model,
        reference.constraints.constraints,
        tau_min=controller.tau_min,
        tau_max=controller.tau_max,
        mode=mode,
        dt=reference.dt,
        plant=controller.plant,
        exact_chain=exact_chain,
        backend=backend_under_test,
    )
    differences, steps = [], []
    shielded_filter = env._filter

    def both(model, data, tau_nominal, tau_external):
        tau = shielded_filter(model, data, tau_nominal, tau_external)
        ours = other.from_data(data, tau_nominal, tau_external)
        differences.append(float(np.abs(ours.tau - tau).max()))
        steps.append((env.last_step, ours))
        return tau

    env.unwrapped.torque_filter = both
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(env_steps):
        obs, *_ = env.step(CONTROLLERS["adversarial"](env.unwrapped, obs, rng))
    env.close()
    return np.array(differences), steps


def test_recorded_rollout_problems_match_the_reference_step_by_step() -> None:
    differences, steps = _shadowed("compiled", "sampled", seed=0, env_steps=120)
    corrected = sum(theirs.corrected for theirs, _ in steps)
    assert corrected > 100  # the adversarial controller keeps the shield busy
    assert differences.max() <= TORQUE_TOL
    for theirs, ours in steps[::7]:
        _assert_steps_agree(theirs, ours)


def test_lockstep_rollouts_give_the_same_observations() -> None:
    """Both backends drive their own env: the same observations up to round-off growth.

    Not bitwise: per-step τ agree to ``TORQUE_TOL`` (different summation order; the
    per-step parity tests), and while the shield corrects every step the closed loop
    amplifies that round-off. How much, the loop itself says: a third rollout, on the
    reference backend with a torque error of that size (uniform in ±``TORQUE_TOL`` per
    joint) added at every physics step, parts from the reference by round-off growth
    alone. Round-off can also put a rollout on the other side of an edge (an active-set
    choice), where both part from the reference at once. So up to each env step, the
    compiled rollout stays within max(1e-5, that growth) of the nearer of the two
    reference rollouts.
    """
    envs = [
        InvarianceShield(gym.make(ENV_ID, **SCENARIO), backend=name)
        for name in ("numpy", "compiled", "numpy")
    ]
    observations = [env.reset(seed=1)[0] for env in envs]
    nudged = envs[2].unwrapped
    exact_filter, noise = nudged.torque_filter, np.random.default_rng(7)

    def round_off(model, data, tau_nominal, tau_external):
        tau = exact_filter(model, data, tau_nominal, tau_external)
        return tau + noise.uniform(-TORQUE_TOL, TORQUE_TOL, tau.shape)

    nudged.torque_filter = round_off
    rngs = [np.random.default_rng(1) for _ in envs]
    worst = growth = 0.0
    for _ in range(200):
        results = [
            env.step(CONTROLLERS["adversarial"](env.unwrapped, obs, rng))
            for env, obs, rng in zip(envs, observations, rngs, strict=True)
        ]
        observations = [result[0] for result in results]
        reference, compiled, nudged = observations
        apart = min(np.abs(compiled - reference).max(), np.abs(compiled - nudged).max())
        worst = max(worst, float(apart))
        growth = max(growth, float(np.abs(reference - nudged).max()))
        theirs, ours = results[0][4], results[1][4]
        assert ours["active_rows"] == theirs["active_rows"]
        assert ours["infeasible_steps"] == theirs["infeasible_steps"]
        assert ours["cost"] == theirs["cost"]
        assert worst <= max(1e-5, growth), (worst, growth)  # so far, at every env step


def test_exact_chain_in_the_compiled_env_step_is_the_python_loops(monkeypatch) -> None:
    """PandaHuman-v0 with ``exact_chain``: the compiled env step (the check in the kernel,
    the human at t + Δt from the kernel's minimum-jerk motion) gives bitwise the rollout of
    the Python physics loop calling the compiled shield's from_data, which the shadowed
    rollout above matches to the reference step by step (and on which tests/test_shield.py
    checks Lemma 2's invariant). Not against a numpy-driven env in lockstep: the chain input
    (y⁺ − 2y + y⁻)/Δt² turns the envs' 1e-10 round-off apart into 1e-4 m/s², enough to
    decide an edge case differently after a few thousand physics steps."""
    env_kernels = pytest.importorskip("safe_invariance_env.envs.panda_kernels")
    yields = collections.Counter()
    substeps = env_kernels.env_substeps

    def counted(*arrays):
        code = substeps(*arrays)
        yields[int(code)] += 1
        return code

    monkeypatch.setattr(env_kernels, "env_substeps", counted)
    # a 15 m/s human (as in tests/test_shield.py) makes steps infeasible: the fallback path
    too_fast = {"peak_speed": 15.0, "max_acceleration": 1000.0, "pause": [0.0, 0.1]}
    corrected = 0
    for scenario, seed, controller, env_steps in (
        (SCENARIO, 2, "adversarial", 100),
        (SCENARIO, 3, "adversarial", 100),
        (SCENARIO, 5, "random", 500),
        ({"conflict_probability": 1.0, "human": too_fast}, 0, "zero", 100),
    ):
        envs = [
            InvarianceShield(gym.make(ENV_ID, **scenario), backend="compiled", exact_chain=True)
            for _ in range(2)
        ]
        envs[1].unwrapped.shield_loop = None  # its physics steps in Python: from_data per step
        assert envs[0].unwrapped.shield_loop is not None  # the exact chain runs in the env step
        observations = [env.reset(seed=seed)[0] for env in envs]
        rngs = [np.random.default_rng(seed) for _ in envs]
        for _ in range(env_steps):  # seed 5: a whole episode, the human's motion extended
            results = [
                env.step(CONTROLLERS[controller](env.unwrapped, obs, rng))
                for env, obs, rng in zip(envs, observations, rngs, strict=True)
            ]
            observations = [result[0] for result in results]
            np.testing.assert_array_equal(observations[0], observations[1])
            ours, theirs = results[0][4], results[1][4]
            for key in ("active_rows", "infeasible_steps", "premise_ok", "phi_max", "cost"):
                assert ours[key] == theirs[key], key
            corrected += ours["shield_active"] > 0
        for env in envs:
            env.close()
    assert corrected > 20
    assert yields[env_kernels.Y_HUMAN_NEXT] > 0 and yields[env_kernels.Y_FALLBACK] > 0, yields


def test_a_generic_mujoco_env_with_more_dofs_than_the_robot_matches() -> None:
    """Pusher-v5: 7 arm joints of 11 degrees of freedom (the object's are read past)."""
    from safe_invariance_env.envs.pusher import make_shielded_pusher

    envs = [make_shielded_pusher(seed=0, backend=name)[0] for name in ("numpy", "compiled")]
    for env in envs:
        env.reset(seed=0)
    assert envs[1].shield.model.model.nv == 11
    rng = np.random.default_rng(0)
    corrected = 0
    for _ in range(100):
        action = rng.uniform(-1.0, 1.0, envs[0].action_space.shape)
        (theirs, *_, info), (ours, *_) = (env.step(action) for env in envs)
        assert np.abs(ours - theirs).max() <= 1e-9
        corrected += info["shield_active"] > 0
    assert corrected > 20


def test_backend_names_are_checked(panda, monkeypatch) -> None:
    constraints = _every_type(panda)[:1]
    with pytest.raises(InvalidInputError, match="'compiled', 'numpy'"):
        TorqueShield(panda.robot_model(), constraints, tau_min=-1.0, tau_max=1.0, backend="fortran")
    monkeypatch.setenv(backends.BACKEND_VARIABLE, "numpy")
    shield = TorqueShield(panda.robot_model(), constraints, tau_min=-1.0, tau_max=1.0)
    assert shield.backend == "numpy"
    monkeypatch.setenv(backends.BACKEND_VARIABLE, "numbaa")
    with pytest.raises(InvalidInputError, match="SAFE_INVARIANCE_BACKEND"):
        TorqueShield(panda.robot_model(), constraints, tau_min=-1.0, tau_max=1.0)
    monkeypatch.delenv(backends.BACKEND_VARIABLE)
    assert TorqueShield(panda.robot_model(), constraints, tau_min=-1.0, tau_max=1.0).backend == (
        "compiled"
    )


@pytest.mark.parametrize("exact_chain", [False, True])
def test_a_copied_shielded_env_steps_like_the_original(exact_chain: bool) -> None:
    """deepcopy (as vector-env tools and checkpointing do) keeps the kernels' buffers and
    MuJoCo pointers its own (with the exact chain: its scratch MjData and history too)."""
    env = InvarianceShield(
        gym.make(ENV_ID, **SCENARIO), backend="compiled", exact_chain=exact_chain
    )
    obs, _ = env.reset(seed=6)
    rng = np.random.default_rng(6)
    for _ in range(5):
        obs, *_ = env.step(CONTROLLERS["adversarial"](env.unwrapped, obs, rng))
    twin = copy.deepcopy(env)
    twin_rng = copy.deepcopy(rng)
    twin_obs = obs
    for _ in range(20):
        obs, _, _, _, info = env.step(CONTROLLERS["adversarial"](env.unwrapped, obs, rng))
        twin_obs, _, _, _, twin_info = twin.step(
            CONTROLLERS["adversarial"](twin.unwrapped, twin_obs, twin_rng)
        )
        np.testing.assert_array_equal(obs, twin_obs)
        assert info["correction_norm"] == twin_info["correction_norm"]
    assert info["shield_active"] > 0
    # each counts its own shield times: 5 env steps before the copy, 20 after, 20 each
    frames = env.unwrapped.frame_skip
    assert env.latency.samples == twin.latency.samples == 25 * frames


_WITHOUT_NUMBA = """
import sys, warnings
sys.modules["numba"] = None  # import numba now fails, as on a machine without it
import gymnasium as gym
import safe_invariance_env
from safe_invariance_env import InvarianceShield
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    env = InvarianceShield(gym.make("SafeInvariance/PandaHuman-v1"))
    second = InvarianceShield(gym.make("SafeInvariance/PandaHuman-v1"))
env.reset(seed=0)
env.step(env.action_space.sample())
print(env.shield.backend, second.shield.backend, len(caught), caught[0].message)
"""


def test_without_numba_the_package_runs_numpy_and_says_so_once() -> None:
    environment = {k: v for k, v in os.environ.items() if k != backends.BACKEND_VARIABLE}
    done = subprocess.run(
        [sys.executable, "-c", _WITHOUT_NUMBA],
        capture_output=True,
        text=True,
        check=False,
        env=environment,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    backend, second, count, message = done.stdout.strip().split(" ", 3)
    assert (backend, second, count) == ("numpy", "numpy", "1")
    assert "numba" in message and "numpy backend" in message


def test_nearly_dependent_active_rows_end_as_infeasible_not_as_a_crash() -> None:
    """A recorded torque problem (PandaHuman-v0, joints pinned at their ranges with position
    and speed rows along the same e_j M̃⁻¹, seven rows active): Goldfarb–Idnani's inverse
    Gram matrix degraded, τ grew to 1e40 and the kernel divided by zero. Both backends now
    stop once |τ| passes TORQUE_DIVERGED and report the problem infeasible (the fallback
    decides), as they do for a row that cannot be met."""
    recorded = np.load(Path(__file__).parent / "data" / "degenerate_active_set.npz")
    C, d, tolerance = recorded["C"], recorded["d"], recorded["tolerance"]
    tau_no = recorded["tau_nominal"]
    total, n = C.shape[0], tau_no.shape[0]
    tau, residual = np.empty(n), np.empty(total)
    status, _ = kernels.solve_stacked(
        np.ascontiguousarray(C), d.copy(), tolerance, C @ tau_no - d, total, tau_no,
        np.full(2 + total, -1), np.empty(n + 2, dtype=np.int64), np.empty(total, dtype=np.int64),
        np.empty(3 * (n + 1) ** 2 + 5 * (n + 1)), tau, residual,
    )  # fmt: skip
    assert status == kernels.STATUS_INFEASIBLE
    stacked = StackedRows(C, d, tolerance, C @ tau_no - d, tau_no)
    with pytest.raises(InfeasibleProblemError):
        solve_active_set(stacked)


def test_a_joint_at_its_stop_is_held_in_the_fallback_on_both_backends(panda) -> None:
    """Joint 1 at its upper stop, moving outward at 1 rad/s, and a keep-out row that can
    only be met by driving it further out (q₁ ≥ its stop, a user row at the keep-out
    level): the step is infeasible. Without the stops the fallback plans q̈₁ > 0, which the
    stop does not allow, and reports the keep-out row met; with them it plans q̈₁ ≤ 0 and
    reports the keep-out row given up. Both backends alike."""
    limits = panda.limits
    q = np.clip(PANDA_HOME, limits.position_lower, limits.position_upper)
    q[0] = limits.position_upper[0]
    qdot = np.zeros(7)
    qdot[0] = 1.0
    beyond = limits.position_upper[0] + 0.01

    def outward(state, t):  # y = beyond − q₁ ≤ 0, r = 2: c = −e₁, d = 0
        c = np.zeros((1, 7))
        c[0, 0] = -1.0
        return [beyond - state.q[0]], [-state.qdot[0]], c, [0.0]

    results = {}
    for stops in (None, (limits.position_lower, limits.position_upper)):
        joints = JointPositionLimits(
            limits.position_lower + 0.02, limits.position_upper - 0.02, limits.names,
            stops=stops,
        )  # fmt: skip
        push_out = FunctionConstraint(outward, relative_degree=2, name="outward")
        for backend in ("numpy", "compiled"):
            shield = TorqueShield(
                panda.robot_model(), [push_out, joints], tau_min=-limits.torque,
                tau_max=limits.torque, dt=1e-3, backend=backend,
            )  # fmt: skip
            state = shield.model.evaluate(q, qdot, shield.points)
            step = shield.from_state(state, 0.0, state.bias)
            assert not step.feasible
            qddot = np.linalg.solve(state.mass_matrix, step.tau - state.bias)
            results[stops is not None, backend] = (step.tau, qddot[0], step.control.solution)
    for held in (False, True):
        np.testing.assert_allclose(results[held, "compiled"][0], results[held, "numpy"][0],
                                   atol=1e-7)  # fmt: skip
    free, held = results[False, "numpy"], results[True, "numpy"]
    assert free[1] > 0.0 and 0 not in free[2].unmet_rows  # a plan the stop forbids
    assert held[1] <= 1e-6 and 0 in held[2].unmet_rows  # the keep-out row given up
