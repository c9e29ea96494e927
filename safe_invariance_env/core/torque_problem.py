"""The torque problem (36) with torque bounds, built separately from its solution.

    minimise ‖τ_c − τ_no‖²  s.t.  A_K τ_c + b_K ≤ z_c,  τ_min ≤ τ_c ≤ τ_max,

stored in the linear form G τ ≤ h with G = A_K and h = z_c − b_K, plus any extra rows
(e.g. the boundedness row of Theorem 3, :func:`~safe_invariance_env.core.boundedness.lyapunov_row`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env.core.validation import InvalidInputError, as_matrix, as_vector
from safe_invariance_env.type_aliases import FloatArray, IntArray


@dataclass(frozen=True, slots=True)
class LinearRows:
    """Rows G τ ≤ h added to the torque problem beside the invariance rows."""

    G: FloatArray
    h: FloatArray


@dataclass(frozen=True, slots=True)
class TorqueProblem:
    """min ‖τ − τ_no‖² s.t. G τ ≤ h, lower ≤ τ ≤ upper.

    ``row_ids[k]`` names the caller's row behind ``G[k]``: the index of the invariance
    row in the arrays given to :func:`build_torque_problem`, or ``-1 - j`` for the j-th
    extra row. Bounds may be ±inf (unbounded joint). ``priority[k]`` is the level of
    ``G[k]`` for an infeasible problem (0 is given up last; None: all rows alike).
    ``guarantee[k]`` ≥ ``h[k]`` is the right-hand side of the constraint the row stands
    for when ``h[k]`` is only a preference inside it (G[k] τ ≤ guarantee[k] is what the
    guarantee needs); rows with guarantee > h are *preference rows*. A problem that only
    its preferences leave without a solution counts as feasible once they are relaxed to
    their guarantee (None: every row is its own guarantee).
    ``physical`` are rows the world enforces whatever the torque (a joint at its stop
    cannot accelerate past it): an infeasible problem's fallback plans with them as hard
    as the torque bounds; the solvers of (36) do not read them (inside the invariant set
    the joint rows are stricter).
    """

    tau_nominal: FloatArray
    G: FloatArray
    h: FloatArray
    lower: FloatArray
    upper: FloatArray
    row_ids: IntArray
    priority: IntArray | None = None
    physical: LinearRows | None = None
    guarantee: FloatArray | None = None

    @property
    def n(self) -> int:
        """Number of torques."""
        return self.tau_nominal.shape[0]

    def row_residual(self, tau: FloatArray) -> FloatArray:
        """G τ − h: positive entries are rows that τ violates."""
        return self.G @ tau - self.h


def build_torque_problem(
    a: ArrayLike,
    b: ArrayLike,
    z_max: ArrayLike,
    tau_nominal: ArrayLike,
    tau_min: ArrayLike | None = None,
    tau_max: ArrayLike | None = None,
    extra_rows: LinearRows | None = None,
    priority: ArrayLike | None = None,
    guarantee_bound: ArrayLike | None = None,
) -> TorqueProblem:
    """Assemble (36) from the I/O-linearisation rows z_i = a_iᵀ τ + b_i (12).

    Args:
        a: (m, n) matrix whose rows are a_iᵀ (e.g. ∂h/∂q M⁻¹ for r = 2, eq. (16)).
        b: (m,) drift terms b_i, eq. (15)/(17).
        z_max: (m,) bounds z_c,i; rows with z_max = +inf are not active and are left out.
        tau_nominal: (n,) nominal torque τ_no in N·m.
        tau_min, tau_max: (n,) torque bounds in N·m (scalars broadcast; None = unbounded).
        extra_rows: further rows G τ ≤ h, e.g. the Lyapunov row of Theorem 3.
        priority: (m,) integer level of each row for an infeasible problem (0 is given up
            last); extra rows come after every level. None: all rows alike.
        guarantee_bound: (m,) z ≥ z_max: where z_max is only a preference, the bound the
            guarantee needs (:attr:`TorqueProblem.guarantee`); None: z_max itself.
    """
    tau_no = as_vector(tau_nominal, "tau_nominal")
    n = tau_no.shape[0]
    z = np.asarray(z_max, dtype=np.float64)
    if z.ndim != 1:
        raise InvalidInputError(f"z_max: expected shape (m,), got {z.shape}")
    m = z.shape[0]
    a_arr = as_matrix(a, "a", m, n) if m else np.zeros((0, n))
    b_arr = as_vector(b, "b", m)
    if np.any(np.isnan(z)) or np.any(z == -np.inf):
        raise InvalidInputError(f"z_max: expected finite values or +inf, got {z.tolist()}")
    extra = None
    if extra_rows is not None:
        extra_G = as_matrix(extra_rows.G, "extra_rows.G", cols=n)
        extra = LinearRows(extra_G, as_vector(extra_rows.h, "extra_rows.h", extra_G.shape[0]))
    lower, upper = torque_bounds(tau_min, tau_max, n)
    levels = None if priority is None else as_priority(priority, m)
    guarantee = None
    if guarantee_bound is not None:
        guarantee = np.asarray(guarantee_bound, dtype=np.float64)
        if guarantee.shape != (m,) or np.isnan(guarantee).any() or (guarantee < z).any():
            raise InvalidInputError(
                f"guarantee_bound: expected ({m},) values ≥ z_max (+inf allowed), got "
                f"{guarantee.tolist()} against z_max {z.tolist()}"
            )
    return assemble_unchecked(
        a_arr, b_arr, z, tau_no, lower, upper, extra, levels, guarantee_bound=guarantee
    )


def as_priority(priority: ArrayLike, m: int) -> IntArray:
    """Validated (m,) non-negative integer priority levels."""
    levels = np.asarray(priority)
    if levels.shape != (m,) or not np.issubdtype(levels.dtype, np.integer) or np.any(levels < 0):
        raise InvalidInputError(
            f"priority: expected ({m},) non-negative integers, got {levels.dtype} "
            f"array of shape {levels.shape}"
        )
    return levels.astype(np.int64)


def assemble_unchecked(
    a: FloatArray,
    b: FloatArray,
    z_max: FloatArray,
    tau_nominal: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    extra_rows: LinearRows | None = None,
    priority: IntArray | None = None,
    physical: LinearRows | None = None,
    guarantee_bound: FloatArray | None = None,
) -> TorqueProblem:
    """:func:`build_torque_problem` without input checks, for callers that validated once."""
    finite = np.isfinite(z_max)
    if finite.all():
        G, h = a, z_max - b
        row_ids = np.arange(z_max.shape[0])
    else:
        row_ids = np.flatnonzero(finite)
        G, h = a[row_ids], z_max[row_ids] - b[row_ids]
    levels = None if priority is None else priority[row_ids]
    guarantee = None if guarantee_bound is None else guarantee_bound[row_ids] - b[row_ids]
    if extra_rows is not None:
        k = extra_rows.G.shape[0]
        G = np.vstack([G, extra_rows.G])
        h = np.concatenate([h, extra_rows.h])
        row_ids = np.concatenate([row_ids, -1 - np.arange(k)])
        if priority is not None:
            last = int(priority.max(initial=-1)) + 1
            levels = np.concatenate([levels, np.full(k, last, dtype=np.int64)])
        if guarantee is not None:
            guarantee = np.concatenate([guarantee, extra_rows.h])
    return TorqueProblem(tau_nominal, G, h, lower, upper, row_ids, levels, physical, guarantee)


def torque_bounds(
    tau_min: ArrayLike | None, tau_max: ArrayLike | None, n: int
) -> tuple[FloatArray, FloatArray]:
    """Validated (lower, upper) torque bounds of length n; None means unbounded."""
    lower = np.full(n, -np.inf) if tau_min is None else _bound(tau_min, "tau_min", n)
    upper = np.full(n, np.inf) if tau_max is None else _bound(tau_max, "tau_max", n)
    if np.any(lower > upper):
        bad = np.flatnonzero(lower > upper)
        raise InvalidInputError(
            f"tau_min > tau_max at joints {bad.tolist()}: "
            f"got tau_min={lower[bad].tolist()}, tau_max={upper[bad].tolist()}"
        )
    return lower, upper


def _bound(value: ArrayLike, name: str, n: int) -> FloatArray:
    array = np.asarray(value, dtype=np.float64)
    if array.ndim == 0:
        array = np.full(n, float(array))
    if array.shape != (n,):
        raise InvalidInputError(f"{name}: expected shape ({n},), got {array.shape}")
    if np.any(np.isnan(array)):
        where = np.flatnonzero(np.isnan(array)).tolist()
        raise InvalidInputError(f"{name}: expected numbers or ±inf, got NaN at {where}")
    return array
