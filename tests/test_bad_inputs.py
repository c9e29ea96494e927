"""Bad input raises errors that say what was expected and what was got."""

from __future__ import annotations

import numpy as np
import pytest

from safe_invariance_env.core import (
    InvalidInputError,
    InvarianceController,
    LinearRows,
    build_torque_problem,
    corrective_pseudo_input,
    invariance_function,
    lyapunov_row,
    sampled_pseudo_input,
    solve_torque_problem,
)


def test_gamma_must_be_negative() -> None:
    with pytest.raises(InvalidInputError, match=r"gamma: expected every entry < 0 .*got \[0.0\]"):
        invariance_function([0.0], [1.0], [0.0], [2])
    with pytest.raises(InvalidInputError, match=r"gamma: expected every entry < 0 .*got \[3.0\]"):
        InvarianceController([-1.0, 3.0], [2, 2], dt=1e-3)


@pytest.mark.parametrize("dt", [0.0, -1e-3, np.nan, np.inf])
def test_dt_must_be_positive_and_finite(dt: float) -> None:
    with pytest.raises(InvalidInputError, match=r"dt: expected a finite number > 0, got"):
        sampled_pseudo_input([0.0], [0.0], [-1.0], [2], dt)
    with pytest.raises(InvalidInputError, match=r"dt: expected a finite number > 0"):
        InvarianceController(-1.0, 2, dt=dt)


def test_sampled_mode_needs_dt_and_paper_mode_needs_nominal() -> None:
    with pytest.raises(InvalidInputError, match=r"dt: mode='sampled' needs the sample period"):
        corrective_pseudo_input([0.0], [0.0], -1.0, 2)
    with pytest.raises(InvalidInputError, match=r"z_nominal: mode='paper' needs"):
        corrective_pseudo_input([0.0], [0.0], -1.0, 2, mode="paper")
    with pytest.raises(
        InvalidInputError, match=r"mode: expected one of \('sampled', 'paper'\), got 'fast'"
    ):
        corrective_pseudo_input([0.0], [0.0], -1.0, 2, mode="fast", dt=1.0)  # type: ignore[arg-type]


def test_the_function_and_the_controller_check_mode_dt_plant_and_drift_alike() -> None:
    """One set of checks: the same bad setting gets the same message from either entry."""
    bad_settings = [
        ({"mode": "fast", "dt": 1e-3}, r"mode: expected one of \('sampled', 'paper'\)"),
        ({"dt": 1e-3, "plant": "rk4"}, r"plant: expected one of \('continuous', "),
        ({"dt": 1e-3, "drift": -1.0}, r"drift: expected entries >= 0, got \[-1.0\]"),
        ({"mode": "paper", "dt": -1.0}, r"dt: expected a finite number > 0, got -1.0"),
    ]
    for settings, message in bad_settings:
        with pytest.raises(InvalidInputError, match=message):
            corrective_pseudo_input([0.0], [0.0], -1.0, 2, z_nominal=[0.0], **settings)
        with pytest.raises(InvalidInputError, match=message):
            InvarianceController(-1.0, 2, **settings)


def test_relative_degree_must_be_one_or_two() -> None:
    with pytest.raises(
        InvalidInputError, match=r"relative_degree: expected entries 1 or 2, got \[3\]"
    ):
        invariance_function([0.0, 0.0], [0.0, 0.0], -1.0, [2, 3])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_states_are_rejected(bad: float) -> None:
    with pytest.raises(
        InvalidInputError, match=r"y: expected finite values, got NaN/inf at index \[\[1\]\]"
    ):
        invariance_function([0.0, bad], [0.0, 0.0], -1.0, 2)
    controller = InvarianceController(-1.0, 2, dt=1e-3)
    with pytest.raises(InvalidInputError, match=r"tau_nominal: expected finite values"):
        controller([0.0], [0.0], [[1.0, 0.0]], [0.0], [0.0, bad])
    with pytest.raises(InvalidInputError, match=r"b: expected finite values"):
        controller([0.0], [0.0], [[1.0, 0.0]], [bad], [0.0, 0.0])


def test_shapes_are_checked_and_named() -> None:
    with pytest.raises(InvalidInputError, match=r"ydot: expected shape \(2,\), got \(3,\)"):
        invariance_function([0.0, 0.0], [0.0, 0.0, 0.0], -1.0, 2)
    controller = InvarianceController(-1.0, [2, 2], dt=1e-3)
    with pytest.raises(InvalidInputError, match=r"a: expected shape \(2, 3\), got \(2, 2\)"):
        controller([0.0, 0.0], [0.0, 0.0], np.zeros((2, 2)), [0.0, 0.0], np.zeros(3))
    with pytest.raises(InvalidInputError, match=r"y: expected shape \(2,\), got \(1,\)"):
        controller([0.0], [0.0, 0.0], np.zeros((2, 3)), [0.0, 0.0], np.zeros(3))
    with pytest.raises(InvalidInputError, match=r"a: expected shape \(1, 2\), got \(2, 1\)"):
        build_torque_problem(np.zeros((2, 1)), [0.0], [1.0], [0.0, 0.0])
    with pytest.raises(
        InvalidInputError, match=r"extra_rows.G: expected shape \(m, 2\), got \(1, 3\)"
    ):
        build_torque_problem(
            np.zeros((1, 2)),
            [0.0],
            [1.0],
            [0.0, 0.0],
            extra_rows=LinearRows(np.zeros((1, 3)), np.zeros(1)),
        )


def test_torque_bounds_are_checked() -> None:
    with pytest.raises(
        InvalidInputError,
        match=r"tau_min > tau_max at joints \[1\]: got tau_min=\[5.0\], tau_max=\[1.0\]",
    ):
        build_torque_problem(np.zeros((1, 2)), [0.0], [1.0], [0.0, 0.0], [-1.0, 5.0], [1.0, 1.0])
    with pytest.raises(InvalidInputError, match=r"tau_max: expected shape \(2,\), got \(3,\)"):
        build_torque_problem(np.zeros((1, 2)), [0.0], [1.0], [0.0, 0.0], None, np.ones(3))
    with pytest.raises(InvalidInputError, match=r"z_max: expected finite values or \+inf"):
        build_torque_problem(np.zeros((1, 2)), [0.0], [np.nan], [0.0, 0.0])


def test_unknown_solver_is_rejected_at_construction() -> None:
    with pytest.raises(KeyError, match=r"unknown solver 'osqp'; available: active_set"):
        InvarianceController(-1.0, 2, dt=1e-3, solver="osqp")
    problem = build_torque_problem(np.zeros((1, 2)), [0.0], [1.0], [0.0, 0.0])
    with pytest.raises(KeyError, match=r"unknown solver"):
        solve_torque_problem(problem, "nope")


def test_lyapunov_row_parameters() -> None:
    args = dict(
        dV_de=[1.0, 0.0],
        G=np.eye(2),
        xdot_des_minus_f=[0.0, 0.0],
        V=1.0,
        V_max=2.0,
        alpha=1.0,
        tau_nominal=[0.0, 0.0],
    )
    with pytest.raises(InvalidInputError, match=r"alpha: expected a finite number > 0, got -1"):
        lyapunov_row(**{**args, "alpha": -1})
    with pytest.raises(InvalidInputError, match=r"V_max: expected a finite number > 0, got 0"):
        lyapunov_row(**{**args, "V_max": 0})
    with pytest.raises(InvalidInputError, match=r"G: expected shape \(2, n\), got \(3, 2\)"):
        lyapunov_row(**{**args, "G": np.zeros((3, 2))})


def test_lyapunov_row_is_theorem3_condition() -> None:
    """Row value equals ∂V/∂e(ẋ_des − f − Gτ) − B for a random τ."""
    rng = np.random.default_rng(3)
    dV, G, drift, tau_no, tau = (
        rng.normal(size=4),
        rng.normal(size=(4, 2)),
        rng.normal(size=4),
        rng.normal(size=2),
        rng.normal(size=2),
    )
    row = lyapunov_row(dV, G, drift, V=3.0, V_max=2.0, alpha=5.0, tau_nominal=tau_no)
    bound = max(5.0 * (2.0 - 3.0), dV @ (drift - G @ tau_no))
    assert (row.G @ tau - row.h)[0] == pytest.approx(dV @ (drift - G @ tau) - bound)
