"""Invariance functions, corrective pseudo inputs and the paper's Lemma 1 / Theorem 2."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from integrator_chain import held_step, simulate_chain

from safe_invariance_env.core import (
    EXACT_CHAIN_MIN_SLOPE,
    active_set,
    corrective_pseudo_input,
    euler_pseudo_input,
    invariance_function,
    sampled_pseudo_input,
    secant_extra,
)

GAMMA = -18.0
DT = 1e-3

gammas = st.floats(-50.0, -0.5)
speeds = st.floats(-3.0, 3.0)
positions = st.floats(-0.5, 0.0)


# --- Example 1: ÿ = u, y ≤ 0 -------------------------------------------------------------


@given(ydot=st.floats(1e-3, 5.0), gamma=gammas)
def test_example1_boundary_is_the_parabola(ydot: float, gamma: float) -> None:
    """Φ = 0 exactly on y = ẏ²/(2γ), ẏ > 0, and holding γ from there peaks at y = 0."""
    y = ydot**2 / (2.0 * gamma)
    phi = invariance_function([y], [ydot], [gamma], [2])[0]
    assert phi == pytest.approx(0.0, abs=1e-12 * (1 + ydot**2))
    t_peak = -ydot / gamma  # (20)
    assert y + ydot * t_peak + 0.5 * gamma * t_peak**2 == pytest.approx(0.0, abs=1e-12)


@given(y=st.floats(-2.0, 2.0), ydot=speeds, gamma=gammas)
def test_example1_invariant_set_is_inside_admissible_set(
    y: float, ydot: float, gamma: float
) -> None:
    """Φ ≥ y, so Φ ≤ 0 implies y ≤ 0; below ẏ = 0 the two sets coincide (Fig. 3)."""
    phi = invariance_function([y], [ydot], [gamma], [2])[0]
    assert phi >= y
    if ydot <= 0.0:
        assert phi == y
    assert invariance_function([y], [ydot], [gamma], [1])[0] == y  # (22)


def test_active_set_is_phi_nonnegative() -> None:
    """K = {i : Φ_i ≥ 0}, eq. (34)."""
    assert active_set([-1.0, 0.0, 2.0]).tolist() == [False, True, True]


def test_paper_law_matches_sets_28_to_33() -> None:
    """Each case of (26)–(27) returns the value the paper assigns to it."""
    z_no = 7.0
    # r = 1: Φ > 0 → γ, Φ = 0 → 0, Φ < 0 → not active (+inf).
    bound = corrective_pseudo_input(
        [0.1, 0.0, -0.1], [0, 0, 0], GAMMA, 1, mode="paper", z_nominal=[z_no] * 3
    )
    assert bound.z_max.tolist() == [GAMMA, 0.0, math.inf]
    # r = 2: N2a (Φ>0, ẏ≥0), N2b (Φ=0, ẏ>0), N2c (Φ=0, ẏ=0), N2d (Φ>0, ẏ<0), Φ=0 ∧ ẏ<0.
    ydot_b = 1.0
    y_b = ydot_b**2 / (2 * GAMMA)
    ys = [0.1, y_b, 0.0, 0.1, 0.0, -0.1]
    ydots = [0.0, ydot_b, 0.0, -1.0, -1.0, 0.0]
    bound = corrective_pseudo_input(ys, ydots, GAMMA, 2, mode="paper", z_nominal=[z_no] * 6)
    assert bound.z_max.tolist() == [GAMMA, GAMMA, 0.0, 0.0, z_no, math.inf]


# --- Lemma 1 -------------------------------------------------------------------------------


@settings(max_examples=300)
@given(
    ydot=st.floats(-3.0, 3.0),
    gamma=gammas,
    slack=st.floats(0.0, 20.0),
    degree=st.sampled_from([1, 2]),
)
def test_lemma1_paper_law_phi_does_not_increase_on_the_boundary(
    ydot: float, gamma: float, slack: float, degree: int
) -> None:
    """Continuous time: on Φ = 0, any z ≤ z_c gives dΦ/dt ≤ 0 (proof of Lemma 1)."""
    y = ydot**2 / (2 * gamma) if (degree == 2 and ydot > 0) else 0.0
    if degree == 1:
        ydot = 0.0
    z_c = corrective_pseudo_input(
        [y], [ydot], [gamma], [degree], mode="paper", z_nominal=[slack]
    ).z_max[0]
    z = z_c - slack
    eps = 1e-7
    y_eps, ydot_eps, _ = held_step(y, ydot, z, eps, degree)
    phi0 = invariance_function([y], [ydot], [gamma], [degree])[0]
    phi_eps = invariance_function([y_eps], [ydot_eps], [gamma], [degree])[0]
    # dΦ/dt ≤ 0 up to the O(eps) second-order term of the finite difference.
    assert (phi_eps - phi0) / eps <= 1e-6 * (1 + abs(z) + ydot**2)


@settings(max_examples=200)
@given(
    y0=positions,
    ydot0=speeds,
    gamma=gammas,
    seed=st.integers(0, 2**31),
    adversarial=st.booleans(),
)
def test_lemma1_sampled_law_keeps_inside_at_and_between_samples(
    y0: float, ydot0: float, gamma: float, seed: int, adversarial: bool
) -> None:
    """Sampled mode: from Φ ≤ 0, any held z ≤ z_c keeps y ≤ 0 inside every step and Φ ≤ 0."""
    if invariance_function([y0], [ydot0], [gamma], [2])[0] > 0.0:
        y0 = min(0.0, ydot0**2 / (2 * gamma)) if ydot0 > 0 else y0
    rng = np.random.default_rng(seed)
    nominal = rng.uniform(-3 * abs(gamma), 3 * abs(gamma), 400)

    def choose(z_c: float, k: int) -> float:
        return z_c if adversarial and np.isfinite(z_c) else min(nominal[k], z_c)

    for degree in (1, 2):
        run = simulate_chain(y0, ydot0, gamma, degree, "sampled", DT, 400, choose)
        scale = 1e-12 * (1 + abs(ydot0) + abs(gamma))
        assert run["peak"].max() <= scale
        assert run["phi"].max() <= scale


def test_paper_law_overshoots_in_sampled_time_and_converges_as_dt_shrinks() -> None:
    """The continuous law, sampled, violates by O(Δt); the sampled law does not at all."""
    violations = {}
    for dt in (1e-3, 1e-4):
        steps = round(0.5 / dt)

        def full_throttle(z_c: float, k: int) -> float:
            return z_c if np.isfinite(z_c) else 50.0  # nominal accelerates toward y = 0

        paper = simulate_chain(-0.05, 0.0, GAMMA, 2, "paper", dt, steps, full_throttle)
        sampled = simulate_chain(-0.05, 0.0, GAMMA, 2, "sampled", dt, steps, full_throttle)
        assert sampled["peak"].max() <= 1e-12
        violations[dt] = paper["peak"].max()
    assert violations[1e-3] > 1e-5  # a real, measurable overshoot at 1 kHz
    assert violations[1e-3] / violations[1e-4] > 5.0  # ~linear in Δt → Lemma 1 as Δt → 0


# --- the sampled bound ---------------------------------------------------------------------


def _brute_force_bound(y: float, ydot: float, gamma: float, dt: float) -> float:
    """Largest z (bisection) keeping y(s) ≤ 0 on a dense grid of [0, Δt] and Φ(Δt) ≤ 0."""
    # Linear and geometric points: the turning point can sit at any scale in (0, Δt).
    s = np.union1d(np.linspace(0.0, dt, 2001), np.geomspace(1e-14 * dt, dt, 4000))
    tol = 1e-9 * (abs(y) + abs(ydot) * dt)  # rounding of y(s) at this state's scale

    def ok(z: float) -> bool:
        inside = np.all(y + ydot * s + 0.5 * z * s * s <= tol)
        y1, v1 = y + ydot * dt + 0.5 * z * dt * dt, ydot + z * dt
        phi = y1 - v1 * v1 / (2 * gamma) if v1 > 0 else y1
        return bool(inside and phi <= tol)

    lo, hi = gamma, 1e9
    if not ok(lo):
        return math.nan
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


@settings(max_examples=300)
@given(
    y=st.floats(-0.05, 0.0),
    ydot=st.floats(-2.0, 2.0),
    gamma=gammas,
    dt=st.sampled_from([1e-3, 1e-2]),
)
def test_sampled_bound_is_the_largest_safe_held_input(
    y: float, ydot: float, gamma: float, dt: float
) -> None:
    """Closed form (module docstring) equals the brute-force supremum inside the invariant set."""
    if invariance_function([y], [ydot], [gamma], [2])[0] > 0.0:
        return
    closed = sampled_pseudo_input([y], [ydot], [gamma], [2], dt)[0]
    brute = _brute_force_bound(y, ydot, gamma, dt)
    assert closed >= gamma
    # The grid check can only over-estimate an intersample peak by O(grid² · |z|).
    assert closed == pytest.approx(brute, rel=1e-4, abs=1e-6 * (1 + abs(brute)))


def test_next_sample_check_alone_misses_an_intersample_peak() -> None:
    """A held input that lands inside at the next sample can cross y = 0 within the step."""
    gamma, dt = -2.0, 0.3
    y, ydot = -0.01, 0.15  # Φ = −0.01 + 0.15²/4 < 0: inside the invariant set
    assert invariance_function([y], [ydot], [gamma], [2])[0] < 0
    z_peak = ydot**2 / (2 * y)  # turning point on y = 0
    z = 0.5 * (z_peak + (-2 * (y + ydot * dt) / dt**2))  # between z_peak and the end-point bound
    y_next, ydot_next, peak = held_step(y, ydot, z, dt, 2)
    assert invariance_function([y_next], [ydot_next], [gamma], [2])[0] <= 0  # next sample fine
    assert peak > 0  # ... but the constraint was violated in between
    assert sampled_pseudo_input([y], [ydot], [gamma], [2], dt)[0] < z  # our bound forbids it


def test_drift_tightens_the_bound_by_rho_dt() -> None:
    base = corrective_pseudo_input([-0.01], [0.2], GAMMA, 2, dt=DT).z_max
    tight = corrective_pseudo_input([-0.01], [0.2], GAMMA, 2, dt=DT, drift=500.0).z_max
    assert tight == pytest.approx(base - 500.0 * DT)


# --- Theorem 2: finite-time entry from outside ---------------------------------------------


@settings(max_examples=100)
@given(
    y0=st.floats(-0.3, 0.5),
    ydot0=st.floats(-2.0, 3.0),
    gamma=st.floats(-50.0, -5.0),
    seed=st.integers(0, 2**31),
    degree=st.sampled_from([1, 2]),
)
def test_theorem2_sampled_entry_within_closed_form_time(
    y0: float, ydot0: float, gamma: float, seed: int, degree: int
) -> None:
    """Sampled mode: any z ≤ z_c enters by T = (ẏ₀ + √(ẏ₀² + 2|γ|y₀))/|γ| and stays inside."""
    if degree == 1:
        ydot0 = 0.0
    phi0 = invariance_function([y0], [ydot0], [gamma], [degree])[0]
    if phi0 <= 0.0:
        return
    g = -gamma
    bound = y0 / g if degree == 1 else (ydot0 + math.sqrt(ydot0**2 + 2 * g * y0)) / g
    entry_step = math.ceil(bound / DT) + 1
    rng = np.random.default_rng(seed)
    nominal = rng.uniform(-3 * g, 3 * g, entry_step + 200)
    run = simulate_chain(
        y0,
        ydot0,
        gamma,
        degree,
        "sampled",
        DT,
        entry_step + 200,
        lambda z_c, k: min(nominal[k], z_c),
    )
    inside = np.flatnonzero(run["phi"] <= 1e-12)
    assert inside.size and inside[0] <= entry_step
    assert run["phi"][inside[0] :].max() <= 1e-12  # and stays (Theorem 1)


@settings(max_examples=60)
@given(y0=st.floats(1e-3, 0.5), ydot0=st.floats(-2.0, 3.0), gamma=st.floats(-50.0, -5.0))
def test_theorem2_paper_law_entry(y0: float, ydot0: float, gamma: float) -> None:
    """Paper mode, worst admissible input z = z_c: ẏ turns by T₁ = ẏ₀/|γ|, then y falls to 0.

    Theorem 2's T₃ = y/|ẏ| depends on the speed left after ẏ turns negative, which the
    continuous law does not bound away from 0 — so the check uses the measured speed.
    """
    g = -gamma
    turn_steps = math.ceil(max(ydot0, 0.0) / g / DT) + 2

    def worst(z_c: float, k: int) -> float:
        return z_c if np.isfinite(z_c) else 0.0  # nominal z = 0 once inside

    first = simulate_chain(y0, ydot0, gamma, 2, "paper", DT, turn_steps, worst)
    turned = int(np.argmax(first["ydot"] < 0.0))
    assert first["ydot"][turned] < 0.0  # ẏ has turned within T₁ (+ one step)
    y1, speed = first["y"][turned], -first["ydot"][turned]
    if y1 <= 0.0:
        assert first["phi"][turned] <= 0.0
        return
    fall_time = y1 / speed  # finite, but unbounded as the speed left goes to 0
    assume(fall_time <= 3000 * DT)
    fall_steps = math.ceil(fall_time / DT) + 2
    second = simulate_chain(y1, -speed, gamma, 2, "paper", DT, fall_steps, worst)
    assert np.all(np.diff(second["y"]) <= 0.0)  # z_c = 0 in N2d: y only falls
    assert second["phi"][-1] <= 0.0  # entered by T₁ + y/|ẏ|


# --- semi-implicit Euler plant (what MuJoCo integrates) -------------------------------------


def _euler_step(y: float, ydot: float, z: float, dt: float) -> tuple[float, float]:
    ydot_next = ydot + dt * z
    return y + dt * ydot_next, ydot_next


@settings(max_examples=300)
@given(
    y=st.floats(-0.05, 0.0),
    ydot=st.floats(-2.0, 2.0),
    gamma=gammas,
    dt=st.sampled_from([1e-3, 1e-2]),
)
def test_euler_bound_is_the_largest_safe_input(
    y: float, ydot: float, gamma: float, dt: float
) -> None:
    """At z_c the next state sits on Φ = 0 (or y = 0); a little more input leaves the set."""
    if invariance_function([y], [ydot], [gamma], [2])[0] > 0.0:
        return
    z_c = euler_pseudo_input([y], [ydot], [gamma], [2], dt)[0]
    assert z_c >= gamma
    y1, v1 = _euler_step(y, ydot, z_c, dt)
    phi1 = invariance_function([y1], [v1], [gamma], [2])[0]
    assert y1 <= 1e-12 and phi1 <= 1e-12
    if z_c > gamma:  # binding: the next Φ is on the boundary
        assert phi1 == pytest.approx(0.0, abs=1e-9 * (1 + abs(y) + abs(ydot)))
        y2, v2 = _euler_step(y, ydot, z_c + 1e-3 * (1 + abs(z_c)), dt)
        assert invariance_function([y2], [v2], [gamma], [2])[0] > 0.0


@settings(max_examples=150)
@given(y0=positions, ydot0=speeds, gamma=gammas, seed=st.integers(0, 2**31))
def test_lemma1_for_the_euler_plant(y0: float, ydot0: float, gamma: float, seed: int) -> None:
    """From Φ ≤ 0, any z ≤ z_c keeps every sample of the semi-implicit Euler chain inside."""
    if invariance_function([y0], [ydot0], [gamma], [2])[0] > 0.0:
        return
    rng = np.random.default_rng(seed)
    y, ydot = y0, ydot0
    for _ in range(400):
        bound = corrective_pseudo_input(
            [y], [ydot], [gamma], [2], dt=DT, plant="semi_implicit_euler"
        )
        z = min(rng.uniform(-3 * abs(gamma), 3 * abs(gamma)), bound.z_max[0])
        y, ydot = _euler_step(y, ydot, z, DT)
        assert y <= 1e-12
        assert invariance_function([y], [ydot], [gamma], [2])[0] <= 1e-12


def test_continuous_bound_is_not_safe_for_the_euler_plant() -> None:
    """Why the plant matters: ½Δt²z is what the ZOH prediction misses per Euler step."""
    y, ydot, dt = -1e-4, 0.0, 1e-2
    z_zoh = sampled_pseudo_input([y], [ydot], [GAMMA], [2], dt)[0]
    y1, _ = _euler_step(y, ydot, z_zoh, dt)
    assert y1 > 0.0
    z_euler = euler_pseudo_input([y], [ydot], [GAMMA], [2], dt)[0]
    assert _euler_step(y, ydot, z_euler, dt)[0] <= 1e-15


@pytest.mark.parametrize("slope", [0.125, 0.3, 0.875, 1.0])
def test_secant_extra_lands_a_linear_shortfall_on_its_root(slope: float) -> None:
    """Shortfall s(B) = s′ + σ (B − B′) (the model error growing as the bound B falls): the
    plain step B − s plus the secant's extra is the root of s."""
    b_prev, s_prev, b = -5.0, 0.4, -5.5
    s = s_prev + slope * (b - b_prev)
    extra = secant_extra([s], [s_prev], [b], [b_prev])[0]
    root = b - s - extra
    assert s_prev + slope * (root - b_prev) == pytest.approx(0.0, abs=1e-12)


def test_secant_extra_is_clipped_and_off_without_a_previous_attempt() -> None:
    # σ > 1 (the error falls as the bound falls): the plain step, no extra
    assert secant_extra([0.1], [0.4], [-5.2], [-5.0])[0] == 0.0
    # σ ≤ 0 (the error outgrows the lowering): at most 1/EXACT_CHAIN_MIN_SLOPE − 1 times s
    assert secant_extra([0.5], [0.4], [-5.5], [-5.0])[0] == pytest.approx(
        0.5 * (1.0 / EXACT_CHAIN_MIN_SLOPE - 1.0)
    )
    # no previous shortfall (the row met the check then), or a bound that did not move
    np.testing.assert_array_equal(
        secant_extra([0.1, 0.1], [np.nan, 0.4], [-5.5, -5.0], [-5.0, -5.0]), [0.0, 0.0]
    )
