"""Input checks shared by the math core: every message says what was expected and what was got."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env.errors import InvalidInputError as InvalidInputError  # re-exported
from safe_invariance_env.type_aliases import FloatArray, IntArray


def as_vector(value: ArrayLike, name: str, size: int | None = None) -> FloatArray:
    """Return ``value`` as a finite 1-D float array, optionally of length ``size``."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim == 0 and size is not None:
        array = np.full(size, float(array))
    if array.ndim != 1 or (size is not None and array.shape[0] != size):
        expected = f"({size},)" if size is not None else "(n,)"
        raise InvalidInputError(f"{name}: expected shape {expected}, got {array.shape}")
    _require_finite(array, name)
    return array


def as_matrix(
    value: ArrayLike, name: str, rows: int | None = None, cols: int | None = None
) -> FloatArray:
    """Return ``value`` as a finite 2-D float array of shape ``(rows, cols)``."""
    array = np.asarray(value, dtype=np.float64)
    if (
        array.ndim != 2
        or (rows is not None and array.shape[0] != rows)
        or (cols is not None and array.shape[1] != cols)
    ):
        expected = f"({'m' if rows is None else rows}, {'n' if cols is None else cols})"
        raise InvalidInputError(f"{name}: expected shape {expected}, got {array.shape}")
    _require_finite(array, name)
    return array


def as_relative_degree(value: ArrayLike, size: int) -> IntArray:
    """Return relative degrees as an int array of length ``size`` with entries in {1, 2}."""
    array = np.asarray(value)
    if array.ndim == 0:
        array = np.full(size, array)
    if array.shape != (size,):
        raise InvalidInputError(f"relative_degree: expected shape ({size},), got {array.shape}")
    if not ((array == 1) | (array == 2)).all():
        bad = np.unique(array[(array != 1) & (array != 2)])
        raise InvalidInputError(f"relative_degree: expected entries 1 or 2, got {bad.tolist()}")
    return array.astype(np.int64)


def require_negative(array: FloatArray, name: str) -> None:
    """Raise unless every entry is strictly negative (the paper's γ_i < 0)."""
    if (array >= 0.0).any():
        raise InvalidInputError(
            f"{name}: expected every entry < 0 (a decelerating corrective input), "
            f"got {array[array >= 0.0].tolist()}"
        )


def require_positive_scalar(value: float, name: str) -> float:
    """Return ``value`` as a float, raising unless it is finite and > 0."""
    number = float(value)
    if not np.isfinite(number) or number <= 0.0:
        raise InvalidInputError(f"{name}: expected a finite number > 0, got {value!r}")
    return number


def require_nonnegative_scalar(value: float, name: str) -> float:
    """Return ``value`` as a float, raising unless it is finite and >= 0."""
    number = float(value)
    if not np.isfinite(number) or number < 0.0:
        raise InvalidInputError(f"{name}: expected a finite number >= 0, got {value!r}")
    return number


def _require_finite(array: FloatArray, name: str) -> None:
    if not np.isfinite(array).all():
        where = np.argwhere(~np.isfinite(array)).tolist()
        raise InvalidInputError(f"{name}: expected finite values, got NaN/inf at index {where}")
