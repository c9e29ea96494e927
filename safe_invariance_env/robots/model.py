"""What the shield needs from a robot, evaluated once per state.

A :class:`RobotModel` maps a joint state (q, q̇) to a :class:`RobotState`: the mass matrix
M(q), the bias C(q, q̇)q̇ + g(q) of eq. (1), and for each requested point p on the robot
its position, translational Jacobian J (5) and the term J̇q̇ of p̈ = J q̈ + J̇q̇ (45).
Constraints read the state; nothing is recomputed per constraint row.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from safe_invariance_env.core.validation import InvalidInputError, as_vector

FloatArray = NDArray[np.float64]


class UnknownNameError(KeyError):
    """A body, site, frame or joint name the model does not have; lists the valid ones."""

    def __str__(self) -> str:
        return str(self.args[0])


def unknown_name(kind: str, name: str, valid: Sequence[str]) -> UnknownNameError:
    """Error for an unknown ``kind`` name, listing the ``valid`` ones."""
    return UnknownNameError(f"unknown {kind} {name!r}; valid {kind}s: {', '.join(valid)}")


@dataclass(frozen=True, slots=True)
class PointKinematics:
    """Position p (3,) in m, Jacobian J (3, n) and J̇q̇ (3,) in m/s² of a robot point."""

    position: FloatArray
    jacobian: FloatArray
    jdot_qdot: FloatArray


@dataclass(frozen=True)
class RobotState:
    """Dynamics and point kinematics at one state (q, q̇).

    Attributes:
        q, qdot: joint positions (rad) and velocities (rad/s), shape (n,).
        mass_matrix: M(q), (n, n), kg·m².
        bias: C(q, q̇)q̇ + g(q), (n,), N·m.
        points: kinematics of the requested points, by name.
    """

    q: FloatArray
    qdot: FloatArray
    mass_matrix: FloatArray
    bias: FloatArray
    points: dict[str, PointKinematics]
    _cholesky: tuple[FloatArray, bool] | None = field(default=None, repr=False)

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.q.shape[0]

    def point(self, name: str) -> PointKinematics:
        """Kinematics of a point that was requested when the state was evaluated."""
        try:
            return self.points[name]
        except KeyError:
            raise unknown_name("point", name, list(self.points)) from None

    def point_velocity(self, name: str) -> FloatArray:
        """ṗ = J q̇ in m/s."""
        return self.points[name].jacobian @ self.qdot

    def solve_mass(self, rhs: FloatArray) -> FloatArray:
        """M⁻¹ rhs for rhs of shape (n,) or (n, k), by one Cholesky factorisation per state."""
        if self._cholesky is None:
            object.__setattr__(self, "_cholesky", scipy.linalg.cho_factor(self.mass_matrix))
        assert self._cholesky is not None
        return scipy.linalg.cho_solve(self._cholesky, rhs, check_finite=False)


class RobotModel(Protocol):
    """A robot description that evaluates :class:`RobotState` objects."""

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the n controlled joints, in state order."""
        ...

    @property
    def point_names(self) -> tuple[str, ...]:
        """Names usable as points (bodies, sites or frames)."""
        ...

    def evaluate(self, q: ArrayLike, qdot: ArrayLike, points: Sequence[str] = ()) -> RobotState:
        """M, bias and the kinematics of ``points`` at (q, q̇)."""
        ...


def check_state(q: ArrayLike, qdot: ArrayLike, n: int) -> tuple[FloatArray, FloatArray]:
    """Validated (q, q̇) of length n, finite."""
    return as_vector(q, "q", n), as_vector(qdot, "qdot", n)


def check_points(points: Sequence[str], valid: Sequence[str]) -> None:
    """Raise UnknownNameError for the first name in ``points`` that is not in ``valid``."""
    if isinstance(points, str):
        raise InvalidInputError(f"points: expected a sequence of names, got the string {points!r}")
    known = set(valid)
    for name in points:
        if name not in known:
            raise unknown_name("point", name, valid)
