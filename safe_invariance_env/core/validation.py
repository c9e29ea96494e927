"""Input checks shared by the package: every message says what was expected and what was got.

Messages are one line, ``"<field>: expected <what>, got <value>"``. A value of the wrong
type raises :class:`InvalidTypeError`, a value of the right type but outside what is
allowed (shape, range, NaN/inf) :class:`InvalidInputError`. Numbers are ``int``,
``float`` and numpy integer and floating scalars (0-d arrays too); booleans are not
numbers here, so ``True`` where an integer is meant is refused.

:func:`require_real`, :func:`require_integer`, :func:`require_array`,
:func:`require_interval`, :func:`require_bool`, :func:`require_names` and
:func:`require_type` check one value; :class:`FieldCheck` applies them to the fields of a
frozen dataclass config in its ``__post_init__`` and stores the normalised values;
:func:`shown` renders a bad value for a message of a check of one's own.
"""

from __future__ import annotations

from collections.abc import Sequence
from numbers import Integral, Real
from typing import Any, TypeGuard

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env.errors import InvalidInputError as InvalidInputError  # re-exported
from safe_invariance_env.errors import InvalidTypeError
from safe_invariance_env.type_aliases import FloatArray, IntArray

#: Longest rendering of a bad value in a message; longer ones end in "…".
_SHOWN_CHARS = 80


def require_real(
    value: object,
    name: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
    what: str = "a finite number",
    unit: str = "",
) -> float:
    """``value`` as a float: a real number (not a bool), finite, within the given bounds.

    ``low_open``/``high_open`` exclude the bound itself; ``what`` and ``unit`` word the
    expectation (e.g. ``what="a distance", unit="m"`` → "expected a distance >= 0 m").
    """
    expected = _expected_number(what, low, high, low_open, high_open, unit)
    number = _scalar(value)
    if not _is_real(number):
        raise InvalidTypeError(f"{name}: expected {expected}, got {_typed(value)}")
    result = float(number)
    if not (np.isfinite(result) and _within(result, low, high, low_open, high_open)):
        raise InvalidInputError(f"{name}: expected {expected}, got {shown(value)}")
    return result


def require_integer(value: object, name: str, *, low: int | None = None) -> int:
    """``value`` as an int: an integer type (not a bool, not an integral float), >= ``low``."""
    expected = _expected_number("an integer", low, None, False, False, "")
    number = _scalar(value)
    if not _is_real(number) or not isinstance(number, Integral | np.integer):
        raise InvalidTypeError(f"{name}: expected {expected}, got {_typed(value)}")
    if low is not None and number < low:
        raise InvalidInputError(f"{name}: expected {expected}, got {shown(value)}")
    return int(number)


def require_array(
    value: ArrayLike,
    name: str,
    shape: tuple[int | None, ...],
    *,
    low: float | None = None,
    low_open: bool = False,
    finite: bool = True,
    unit: str = "",
) -> FloatArray:
    """``value`` as a float array of ``shape`` (None: any length >= 1), entries >= ``low``.

    Entries must be numbers; booleans, strings and other objects are a type error. No
    broadcasting: a scalar where 3 numbers are expected is refused. NaN is always
    refused, ±inf unless ``finite=False`` (e.g. a joint without a limit).
    """
    expected = _expected_array(shape, low, low_open, finite, unit)
    array = _numbers(value, name, expected)
    if array.ndim != len(shape) or any(
        size == 0 if want is None else size != want
        for size, want in zip(array.shape, shape, strict=False)
    ):
        raise InvalidInputError(f"{name}: expected {expected}, got {shown(value)}")
    allowed = np.isfinite(array) if finite else ~np.isnan(array)
    if not (allowed.all() and _within(array, low, None, low_open, False)):
        raise InvalidInputError(f"{name}: expected {expected}, got {shown(value)}")
    return array


def require_vector(
    value: ArrayLike,
    name: str,
    size: int | None = None,
    *,
    low: float | None = None,
    low_open: bool = False,
    finite: bool = True,
    unit: str = "",
) -> FloatArray:
    """:func:`require_array` for a 1-D array of ``size`` entries (None: one or more)."""
    return require_array(value, name, (size,), low=low, low_open=low_open, finite=finite, unit=unit)


def require_interval(
    value: ArrayLike, name: str, *, low: float, low_open: bool = False, unit: str = ""
) -> tuple[float, float]:
    """``(min, max)`` as floats with ``low <= min <= max`` (``low < min`` if ``low_open``)."""
    expected = f"(min, max) with {low:g} {'<' if low_open else '<='} min <= max"
    expected = f"{expected} {unit}" if unit else expected
    pair = _numbers(value, name, expected)
    if pair.shape != (2,) or not (
        np.isfinite(pair).all() and _within(pair[0], low, pair[1], low_open, False)
    ):
        raise InvalidInputError(f"{name}: expected {expected}, got {shown(value)}")
    return float(pair[0]), float(pair[1])


def require_bool(value: object, name: str) -> bool:
    """``value`` as a bool; only ``True``/``False`` (numpy's too), not 0, 1 or strings."""
    if not isinstance(value, bool | np.bool_):
        raise InvalidTypeError(f"{name}: expected True or False, got {_typed(value)}")
    return bool(value)


def require_names(value: object, name: str, what: str = "names") -> tuple[str, ...]:
    """``value`` as a non-empty tuple of strings; a bare string is refused, not split."""
    expected = f"a non-empty list of {what} (str)"
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise InvalidTypeError(f"{name}: expected {expected}, got {_typed(value)}")
    if not all(isinstance(item, str) for item in value):
        raise InvalidTypeError(f"{name}: expected {expected}, got {shown(value)}")
    if not value:
        raise InvalidInputError(f"{name}: expected {expected}, got {shown(value)}")
    return tuple(value)


def require_type(value: object, name: str, kinds: type | tuple[type, ...], expected: str) -> None:
    """Raise :class:`InvalidTypeError` unless ``value`` is an instance of ``kinds``."""
    if not isinstance(value, kinds):
        raise InvalidTypeError(f"{name}: expected {expected}, got {_typed(value)}")


class FieldCheck:
    """Checks fields of a frozen dataclass in place: each method validates the field
    ``name`` (reported as ``prefix + name``), stores the normalised value and returns it.

    Meant for ``__post_init__``: ``check = FieldCheck(self, "human.")``, then
    ``check.real("peak_speed", low=0.0, low_open=True, unit="m/s")``.
    """

    def __init__(self, instance: object, prefix: str = "") -> None:
        self._instance = instance
        self._prefix = prefix

    def real(self, name: str, **bounds: Any) -> float:
        return self._store(name, require_real(self._get(name), self._prefix + name, **bounds))

    def integer(self, name: str, **bounds: Any) -> int:
        return self._store(name, require_integer(self._get(name), self._prefix + name, **bounds))

    def vector(self, name: str, size: int | None = None, **bounds: Any) -> tuple[float, ...]:
        array = require_vector(self._get(name), self._prefix + name, size, **bounds)
        return self._store(name, tuple(array.tolist()))

    def rows(self, name: str, shape: tuple[int | None, int], **bounds: Any) -> tuple:
        """A 2-D field, stored as a tuple of row tuples."""
        array = require_array(self._get(name), self._prefix + name, shape, **bounds)
        return self._store(name, tuple(map(tuple, array.tolist())))

    def interval(self, name: str, **bounds: Any) -> tuple[float, float]:
        return self._store(name, require_interval(self._get(name), self._prefix + name, **bounds))

    def boolean(self, name: str) -> bool:
        return self._store(name, require_bool(self._get(name), self._prefix + name))

    def names(self, name: str, what: str = "names") -> tuple[str, ...]:
        return self._store(name, require_names(self._get(name), self._prefix + name, what))

    def _get(self, name: str) -> Any:
        return getattr(self._instance, name)

    def _store(self, name: str, value: Any) -> Any:
        object.__setattr__(self._instance, name, value)  # the dataclass is frozen
        return value


def as_vector(value: ArrayLike, name: str, size: int | None = None) -> FloatArray:
    """Return ``value`` as a finite 1-D float array, optionally of length ``size``."""
    array = _numbers(value, name, "numbers")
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
    array = _numbers(value, name, "numbers")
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
    """Return ``value`` as a float, raising unless it is a finite number > 0."""
    return require_real(value, name, low=0.0, low_open=True)


def require_nonnegative_scalar(value: float, name: str) -> float:
    """Return ``value`` as a float, raising unless it is a finite number >= 0."""
    return require_real(value, name, low=0.0)


def _require_finite(array: FloatArray, name: str) -> None:
    if not np.isfinite(array).all():
        where = np.argwhere(~np.isfinite(array)).tolist()
        raise InvalidInputError(f"{name}: expected finite values, got NaN/inf at index {where}")


def _scalar(value: object) -> object:
    """The element of a 0-d array; any other value unchanged."""
    return value[()] if isinstance(value, np.ndarray) and value.ndim == 0 else value


def _is_real(value: object) -> TypeGuard[Real | np.integer | np.floating]:
    """A real number of Python's or numpy's types, not a bool."""
    return isinstance(value, Real | np.integer | np.floating) and not isinstance(
        value, bool | np.bool_
    )


def _within(
    value: float | FloatArray,
    low: float | None,
    high: float | None,
    low_open: bool,
    high_open: bool,
) -> bool:
    above = True if low is None else np.all(value > low if low_open else value >= low)
    below = True if high is None else np.all(value < high if high_open else value <= high)
    return bool(above and below)


def _numbers(value: ArrayLike, name: str, expected: str) -> FloatArray:
    """``value`` as a float64 array; entries that are not numbers are a type error."""
    try:
        array = np.asarray(value)
    except (TypeError, ValueError):  # ragged nesting
        raise InvalidInputError(f"{name}: expected {expected}, got {shown(value)}") from None
    if array.dtype.kind not in "iuf":
        raise InvalidTypeError(f"{name}: expected {expected}, got {_typed(value)}")
    return array.astype(np.float64, copy=False)


def _expected_number(
    what: str,
    low: float | None,
    high: float | None,
    low_open: bool,
    high_open: bool,
    unit: str,
) -> str:
    if low is not None and high is not None:
        bound = f" in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    elif low is not None:
        bound = f" {'>' if low_open else '>='} {low:g}"
    elif high is not None:
        bound = f" {'<' if high_open else '<='} {high:g}"
    else:
        bound = ""
    if not unit:
        return f"{what}{bound}"
    return f"{what}{bound} {unit}" if bound else f"{what}, in {unit}"


def _expected_array(
    shape: tuple[int | None, ...], low: float | None, low_open: bool, finite: bool, unit: str
) -> str:
    numbers = "finite numbers" if finite else "numbers or ±inf"
    if len(shape) == 1:
        what = f"one or more {numbers}" if shape[0] is None else f"{shape[0]} {numbers}"
    else:
        dims = ", ".join("k" if size is None else str(size) for size in shape)
        what = f"an array of shape ({dims}) of {numbers}"
    expected = _expected_number(what, low, None, low_open, False, "")
    return f"{expected}, in {unit}" if unit else expected


def shown(value: object) -> str:
    """``repr(value)`` on one line, shortened to :data:`_SHOWN_CHARS`: the "got" of a message."""
    text = " ".join(repr(value).split())
    return text if len(text) <= _SHOWN_CHARS else text[: _SHOWN_CHARS - 1] + "…"


def _typed(value: object) -> str:
    """The value with its type, for type errors: ``str 'abc'``."""
    return f"{type(value).__name__} {shown(value)}"
