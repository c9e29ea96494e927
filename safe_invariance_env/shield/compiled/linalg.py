"""Small dense linear algebra for the kernels: Cholesky factor, solve and inverse."""

from __future__ import annotations

import numpy as np

from safe_invariance_env._jit import kernel


@kernel
def cholesky(matrix, size, factor):
    """Lower factor L of the leading size × size block, L Lᵀ = matrix; False if not PD."""
    for j in range(size):
        pivot = matrix[j, j]
        for p in range(j):
            pivot -= factor[j, p] * factor[j, p]
        if not pivot > 0.0:
            return False
        factor[j, j] = np.sqrt(pivot)
        for i in range(j + 1, size):
            total = matrix[i, j]
            for p in range(j):
                total -= factor[i, p] * factor[j, p]
            factor[i, j] = total / factor[j, j]
    return True


@kernel
def cholesky_solve(factor, size, rhs):
    """rhs ← (L Lᵀ)⁻¹ rhs on the leading size entries."""
    for i in range(size):
        total = rhs[i]
        for p in range(i):
            total -= factor[i, p] * rhs[p]
        rhs[i] = total / factor[i, i]
    for i in range(size - 1, -1, -1):
        total = rhs[i]
        for p in range(i + 1, size):
            total -= factor[p, i] * rhs[p]
        rhs[i] = total / factor[i, i]


@kernel
def cholesky_inverse(matrix, factor, out):
    """out = matrix⁻¹ = L⁻ᵀ L⁻¹ of a symmetric positive definite matrix (L Lᵀ); False if
    not PD. ``factor`` receives L, then L⁻¹ in place (lower triangles)."""
    n = matrix.shape[0]
    if not cholesky(matrix, n, factor):
        return False
    for j in range(n):  # L⁻¹ by columns in place of L (later columns read only columns > j)
        reciprocal = 1.0 / factor[j, j]
        for i in range(j + 1, n):
            total = -factor[i, j] * reciprocal
            for p in range(j + 1, i):
                total -= factor[i, p] * factor[p, j]
            factor[i, j] = total / factor[i, i]
        factor[j, j] = reciprocal
    for i in range(n):
        for j in range(i + 1):
            total = 0.0
            for p in range(i, n):
                total += factor[p, i] * factor[p, j]
            out[i, j] = total
            out[j, i] = total
    return True


@kernel
def row_norm(a, r):
    """‖a[r]‖₂."""
    norm = 0.0
    for i in range(a.shape[1]):
        norm += a[r, i] * a[r, i]
    return np.sqrt(norm)
