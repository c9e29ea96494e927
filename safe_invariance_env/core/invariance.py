"""Invariance functions and corrective pseudo inputs (Kimmel & Hirche 2017, Sec. III-B/C).

Each constraint row i is an integrator chain of relative degree r_i ∈ {1, 2} after
I/O-linearisation (12): y_i^(r_i) = z_i = a_iᵀ τ_c + b_i. This module decides, row by row,
the largest pseudo input z_c,i that keeps the row safe. It knows nothing of robots.

Two laws are provided:

``mode="paper"``
    The continuous-time switching law (26)–(33) with the active set (34). Exact in
    continuous time (Lemma 1); with a sampled implementation it switches only after
    Φ ≥ 0 has already happened and overshoots by O(Δt).

``mode="sampled"`` (default)
    A sampled-data condition for a zero-order-held pseudo input over one sample period
    Δt: z_c,i is the largest z such that, holding z constant for Δt, the output stays ≤ 0
    during the whole period *and* Φ ≤ 0 at the next sample; never below the paper's
    recovery input γ_i. Every row takes part in the torque problem (a row with Φ < 0 can
    still be violated by one aggressive step). See :func:`sampled_pseudo_input`.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env.core.validation import (
    InvalidInputError,
    as_relative_degree,
    as_vector,
    require_negative,
    require_positive_scalar,
)
from safe_invariance_env.type_aliases import BoolArray, FloatArray, IntArray

Mode = Literal["sampled", "paper"]
MODES: tuple[Mode, ...] = ("sampled", "paper")
Plant = Literal["continuous", "semi_implicit_euler"]
PLANTS: tuple[Plant, ...] = ("continuous", "semi_implicit_euler")


def invariance_function(
    y: ArrayLike, ydot: ArrayLike, gamma: ArrayLike, relative_degree: ArrayLike
) -> FloatArray:
    """Invariance function Φ_i, eq. (22) for r_i = 1 and eq. (23) for r_i = 2.

    Φ_i is the largest value y_i will ever reach if the pseudo input is held at γ_i < 0
    from now on: Φ = y for r = 1; Φ = y − ẏ²/(2γ) if ẏ > 0, else y, for r = 2.
    ``ydot`` is ignored for rows with r = 1. Units: those of y (e.g. m).
    """
    y_arr, ydot_arr, gamma_arr, degree = _checked_rows(y, ydot, gamma, relative_degree)
    return _phi_of(y_arr, ydot_arr, degree == 2, 2.0 * gamma_arr)


def active_set(phi: ArrayLike) -> BoolArray:
    """Active set K, eq. (34): the rows with Φ_i ≥ 0, which need corrective action."""
    return as_vector(phi, "phi") >= 0.0


class PseudoInputBound(NamedTuple):
    """Per-row result of :func:`corrective_pseudo_input`.

    ``z_max[i]`` is the upper bound z_c,i of (35) for row i, ``+inf`` for rows that do not
    take part in the torque problem; ``phi`` is Φ of (22)–(23).
    """

    z_max: FloatArray
    phi: FloatArray


def corrective_pseudo_input(
    y: ArrayLike,
    ydot: ArrayLike,
    gamma: ArrayLike,
    relative_degree: ArrayLike,
    *,
    mode: Mode = "sampled",
    dt: float | None = None,
    z_nominal: ArrayLike | None = None,
    drift: ArrayLike = 0.0,
    plant: Plant = "continuous",
) -> PseudoInputBound:
    """Upper bounds z_c on the pseudo inputs, for the torque condition A τ_c + b ≤ z_c (35).

    Args:
        y, ydot: output values y_i and their time derivatives (ẏ is unused for r_i = 1).
        gamma: corrective pseudo inputs γ_i < 0, units of y/s^r_i (e.g. m/s² for r = 2).
        relative_degree: r_i ∈ {1, 2} per row (a scalar applies to all rows).
        mode: ``"sampled"`` (default) or ``"paper"``; see the module docstring.
        dt: sample period Δt > 0 in s; required for ``mode="sampled"``.
        z_nominal: z_no,i = a_iᵀ τ_no + b_i (25); required for ``mode="paper"``, where the
            law (26)–(27) returns it for rows with Φ_i = 0 and ẏ_i < 0.
        drift: bound ρ_i ≥ 0 on |dz_i/dt| while τ is held (units of y/s^(r_i+1)). The
            sampled bound is tightened by ρ_i Δt so that a pseudo input that drifts
            within the step still satisfies the condition. Ignored in paper mode.
        plant: how the state evolves over one sample in sampled mode: ``"continuous"``
            (a real robot: zero-order hold, checked between samples too) or
            ``"semi_implicit_euler"`` (a simulator that updates ẏ⁺ = ẏ + Δt z and then
            y⁺ = y + Δt ẏ⁺, as MuJoCo's Euler and implicit integrators do).
    """
    y_arr, ydot_arr, gamma_arr, degree = _checked_rows(y, ydot, gamma, relative_degree)
    dt_checked = checked_law_settings(mode, dt, plant)
    if mode == "sampled":
        return pseudo_input_bound_unchecked(
            y=y_arr,
            ydot=ydot_arr,
            gamma=gamma_arr,
            degree=degree,
            mode="sampled",
            dt=dt_checked,
            drift=checked_drift(drift, y_arr.shape[0]),
            plant=plant,
        )
    if z_nominal is None:
        raise InvalidInputError("z_nominal: mode='paper' needs z_no = a·τ_no + b, got None")
    return pseudo_input_bound_unchecked(
        y=y_arr,
        ydot=ydot_arr,
        gamma=gamma_arr,
        degree=degree,
        mode="paper",
        z_nominal=as_vector(z_nominal, "z_nominal", y_arr.shape[0]),
    )


def checked_law_settings(mode: str, dt: float | None, plant: str) -> float | None:
    """Validate the settings of a pseudo-input law and return Δt in s (None if not given).

    ``mode`` must be one of :data:`MODES` and ``plant`` one of :data:`PLANTS`;
    ``mode="sampled"`` needs ``dt``, and a ``dt`` that is given must be finite and > 0.
    """
    if mode not in MODES:
        raise InvalidInputError(f"mode: expected one of {MODES}, got {mode!r}")
    if mode == "sampled" and dt is None:
        raise InvalidInputError("dt: mode='sampled' needs the sample period dt > 0, got None")
    if plant not in PLANTS:
        raise InvalidInputError(f"plant: expected one of {PLANTS}, got {plant!r}")
    return None if dt is None else require_positive_scalar(dt, "dt")


def checked_drift(drift: ArrayLike, m: int) -> FloatArray:
    """Drift bounds ρ_i ≥ 0 as an (m,) array (a scalar applies to every row)."""
    drift_arr = as_vector(drift, "drift", m)
    if (drift_arr < 0.0).any():
        raise InvalidInputError(f"drift: expected entries >= 0, got {drift_arr.tolist()}")
    return drift_arr


def pseudo_input_bound_unchecked(
    *,
    y: FloatArray,
    ydot: FloatArray,
    gamma: FloatArray,
    degree: IntArray,
    mode: Mode,
    dt: float | None = None,
    z_nominal: FloatArray | None = None,
    drift: FloatArray | float = 0.0,
    plant: Plant = "continuous",
) -> PseudoInputBound:
    """:func:`corrective_pseudo_input` without input checks, for callers that validated once.

    Keyword-only: the arguments are arrays of the same shape, easy to swap by position.
    """
    law = PseudoInputLaw(
        gamma,
        degree,
        mode=mode,
        dt=dt,
        drift=np.asarray(drift, dtype=np.float64),
        plant=plant,
    )
    return law(y, ydot, z_nominal)


def sampled_pseudo_input(
    y: ArrayLike, ydot: ArrayLike, gamma: ArrayLike, relative_degree: ArrayLike, dt: float
) -> FloatArray:
    """Sampled-data bound z_c for a zero-order hold of length ``dt`` (no drift).

    For r = 1 the held input gives y(s) = y + z s, so z_c = max(γ, −y/Δt).

    For r = 2 the held input gives y(s) = y + ẏ s + z s²/2 and ẏ(s) = ẏ + z s. Both are
    increasing in z and Φ is non-decreasing in (y, ẏ), so the admissible inputs form an
    interval z ≤ z_c. Its end is the smaller of

    * z_E, where Φ(y(Δt), ẏ(Δt)) = 0: with c = 2y + ẏΔt and g = |γ|, writing w = ẏ(Δt),
      w = −2gc / (gΔt + √(g²Δt² − 4gc)) if c ≤ 0, else w = −c/Δt; z_E = (w − ẏ)/Δt;
    * z_V = ẏ²/(2y), the input whose turning point ẏ(s*) = 0 lies on y = 0, applied only
      when y < 0 < ẏ and the turning point falls inside the step (z_E < −ẏ/Δt). Checking
      the next sample alone would miss this intersample peak.

    Outside the invariant set (Φ > 0) the bound is the less demanding of re-entering by
    the next sample and the recovery input γ, so z_c ≥ γ always: every state inside the
    invariant set keeps the input γ admissible, and from outside the set is entered
    within (ẏ + √(ẏ² + 2|γ|y))/|γ| (plus one step) for any z ≤ z_c.
    """
    y_arr, ydot_arr, gamma_arr, degree = _checked_rows(y, ydot, gamma, relative_degree)
    dt_checked = require_positive_scalar(dt, "dt")
    return _sampled_bound(y_arr, ydot_arr, gamma_arr, degree, dt_checked)


def _checked_rows(
    y: ArrayLike, ydot: ArrayLike, gamma: ArrayLike, relative_degree: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray, IntArray]:
    """Validated y, ẏ, γ < 0 (m,) and relative degrees in {1, 2}."""
    y_arr = as_vector(y, "y")
    m = y_arr.shape[0]
    ydot_arr = as_vector(ydot, "ydot", m)
    gamma_arr = as_vector(gamma, "gamma", m)
    require_negative(gamma_arr, "gamma")
    return y_arr, ydot_arr, gamma_arr, as_relative_degree(relative_degree, m)


def _phi_of(
    y: FloatArray, ydot: FloatArray, second: BoolArray, two_gamma: FloatArray
) -> FloatArray:
    """(22)–(23) with the row constants r = 2 and 2γ given."""
    return np.where(second & (ydot > 0.0), y - ydot * ydot / two_gamma, y)


def _paper_law(
    phi: FloatArray,
    ydot: FloatArray,
    gamma: FloatArray,
    degree: IntArray,
    z_nominal: FloatArray,
) -> FloatArray:
    """Switching law (26) for r = 1 and (27) with the sets (28)–(33) for r = 2."""
    positive = phi > 0.0
    zero = phi == 0.0
    first = degree == 1
    use_gamma = np.where(first, positive, (positive & (ydot >= 0.0)) | (zero & (ydot > 0.0)))
    use_zero = np.where(first, zero, (zero & (ydot == 0.0)) | (positive & (ydot < 0.0)))
    return np.where(use_gamma, gamma, np.where(use_zero, 0.0, z_nominal))


def _sampled_bound(
    y: FloatArray,
    ydot: FloatArray,
    gamma: FloatArray,
    degree: IntArray,
    dt: float,
) -> FloatArray:
    g = -gamma
    c = 2.0 * y + ydot * dt
    root = np.sqrt(np.maximum(g * g * dt * dt - 4.0 * g * c, 0.0))
    w_next = np.where(c <= 0.0, -2.0 * g * c / (g * dt + root), -c / dt)
    z_end = (w_next - ydot) / dt
    peak_inside_step = (y < 0.0) & (ydot > 0.0) & (z_end < -ydot / dt)
    with np.errstate(over="ignore"):  # y → 0⁻ with ẏ > 0 gives z_peak → −∞, and γ applies
        z_peak = np.divide(
            ydot * ydot, 2.0 * y, out=np.full_like(y, np.inf), where=peak_inside_step
        )
    z_second = np.minimum(z_end, z_peak)
    z_first = -y / dt
    return np.maximum(gamma, np.where(degree == 1, z_first, z_second))


#: Re-solves of (36) with the measured one-step model error before a step of the exact
#: chain counts as infeasible (docs/guarantee.md §4).
EXACT_CHAIN_ITERATIONS = 8
#: The exact chain's check z_k + ‖a‖₂ δ ≤ z_c + EXACT_CHAIN_TOLERANCE (1 + |z_c|).
EXACT_CHAIN_TOLERANCE = 1e-9
#: Smallest slope the exact chain's secant re-solve assumes: a row's next bound is lowered
#: by at most 1/EXACT_CHAIN_MIN_SLOPE times its shortfall (docs/guarantee.md §4).
EXACT_CHAIN_MIN_SLOPE = 0.125


def secant_extra(
    shortfall: ArrayLike,
    previous_shortfall: ArrayLike,
    bound: ArrayLike,
    previous_bound: ArrayLike,
) -> FloatArray:
    """How much further than its model error a failing row's bound is lowered in the exact
    chain's next re-solve: s (1/σ − 1) with s the row's shortfall at its bound B and σ the
    secant slope (s − s′)/(B − B′) of the shortfall over the bound from the previous attempt
    (s′ at B′), clipped to [EXACT_CHAIN_MIN_SLOPE, 1]; 0 where there is no previous attempt
    (s′ = nan) or the bound did not move.

    Lowering by the model error e alone is the fixed-point iteration B ← z_c − e(B): it
    converges at the rate e′ = 1 − σ (measured 0.13–0.16 on sphere rows whose e was
    0.41–0.56 m/s², still short by 1e-8–8e-8 after 8 re-solves, against a tolerance of
    about 7e-9). The secant
    step B − s/σ is that iteration's Newton step on s(B) = 0; the clip keeps it at least the
    plain step (σ ≤ 1) and at most 1/EXACT_CHAIN_MIN_SLOPE times the shortfall. Soundness
    does not depend on it: the check runs on every re-solved torque.
    """
    s, s_prev = np.asarray(shortfall, float), np.asarray(previous_shortfall, float)
    moved = np.asarray(bound, float) - np.asarray(previous_bound, float)
    usable = np.isfinite(s_prev) & (moved < 0.0)
    slope = np.divide(s - s_prev, moved, out=np.ones_like(s), where=usable)
    slope = np.clip(slope, EXACT_CHAIN_MIN_SLOPE, 1.0)
    return np.where(usable, s * (1.0 / slope - 1.0), 0.0)


def euler_pseudo_input(
    y: ArrayLike, ydot: ArrayLike, gamma: ArrayLike, relative_degree: ArrayLike, dt: float
) -> FloatArray:
    """Sampled-data bound z_c for a semi-implicit Euler plant of period ``dt`` (no drift).

    The plant updates ẏ⁺ = ẏ + Δt z, then y⁺ = y + Δt ẏ⁺ (MuJoCo's Euler integrator).
    The states exist only at the samples, so the condition is y⁺ ≤ 0 and Φ(y⁺, ẏ⁺) ≤ 0.
    With w = ẏ⁺ and g = |γ|, y⁺ + max(w, 0)²/(2g) ≤ 0 gives
    w = −2gy / (gΔt + √(g²Δt² − 2gy)) if y ≤ 0, else w = −y/Δt; z_c = max(γ, (w − ẏ)/Δt).
    z = γ stays admissible inside the invariant set: it gives the same ẏ⁺ as the
    continuous hold and a smaller y⁺.
    """
    y_arr, ydot_arr, gamma_arr, degree = _checked_rows(y, ydot, gamma, relative_degree)
    dt_checked = require_positive_scalar(dt, "dt")
    return _euler_bound_of(y_arr, ydot_arr, _EulerConstants.of(gamma_arr, degree, dt_checked))


class _EulerConstants(NamedTuple):
    """The parts of :func:`euler_pseudo_input` that depend only on γ, r and Δt."""

    gamma: FloatArray
    first: BoolArray
    dt: float
    g_dt: FloatArray  # g Δt, g = |γ|
    g2_dt2: FloatArray  # g g Δt Δt
    two_g: FloatArray  # 2 g
    minus_two_g: FloatArray  # −2 g

    @classmethod
    def of(cls, gamma: FloatArray, degree: IntArray, dt: float) -> _EulerConstants:
        g = -gamma
        return cls(gamma, degree == 1, dt, g * dt, g * g * dt * dt, 2.0 * g, -2.0 * g)


def _euler_bound_of(y: FloatArray, ydot: FloatArray, k: _EulerConstants) -> FloatArray:
    """:func:`euler_pseudo_input` from precomputed constants, without checks."""
    root = np.sqrt(k.g2_dt2 - k.two_g * np.minimum(y, 0.0))
    first_order = -y / k.dt
    w_next = np.where(y <= 0.0, k.minus_two_g * y / (k.g_dt + root), first_order)
    z_second = (w_next - ydot) / k.dt
    return np.maximum(k.gamma, np.where(k.first, first_order, z_second))


class PseudoInputLaw:
    """:func:`pseudo_input_bound_unchecked` for a fixed set of rows, as a controller uses it.

    γ, the relative degrees, the mode, Δt, the drift and the plant do not change from one
    sample to the next, so their constants (2γ, |γ|Δt, …, ρΔt) are computed here once; a
    call does only the state-dependent operations, with results identical to the function.
    """

    def __init__(
        self,
        gamma: FloatArray,
        degree: IntArray,
        *,
        mode: Mode,
        dt: float | None,
        drift: FloatArray,
        plant: Plant = "continuous",
    ) -> None:
        self.gamma, self.degree, self.mode, self.dt, self.plant = gamma, degree, mode, dt, plant
        self._second = degree == 2
        self._two_gamma = 2.0 * gamma
        self._drift_dt = drift * dt if mode == "sampled" and dt is not None else None
        self._euler = (
            _EulerConstants.of(gamma, degree, dt)
            if mode == "sampled" and plant == "semi_implicit_euler" and dt is not None
            else None
        )

    def __call__(
        self, y: FloatArray, ydot: FloatArray, z_nominal: FloatArray | None
    ) -> PseudoInputBound:
        phi = _phi_of(y, ydot, self._second, self._two_gamma)
        if self.mode == "sampled":
            assert self.dt is not None and self._drift_dt is not None
            bound = (
                _euler_bound_of(y, ydot, self._euler)
                if self._euler is not None
                else _sampled_bound(y, ydot, self.gamma, self.degree, self.dt)
            )
            return PseudoInputBound(bound - self._drift_dt, phi)
        assert z_nominal is not None
        z_max = _paper_law(phi, ydot, self.gamma, self.degree, z_nominal)
        return PseudoInputBound(np.where(phi >= 0.0, z_max, np.inf), phi)
