"""What the shield needs from a robot, evaluated once per state.

A :class:`RobotModel` maps a joint state (q, q̇) to a :class:`RobotState`: the mass matrix
M(q), the bias C(q, q̇)q̇ + g(q) of eq. (1), and for each requested point p on the robot
its position, translational Jacobian J (5) and the term J̇q̇ of p̈ = J q̈ + J̇q̇ (45).
Constraints read the state; nothing is recomputed per constraint row.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, cast

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg.lapack import dposv as _cholesky_solve

from safe_invariance_env.core.validation import InvalidInputError, as_vector
from safe_invariance_env.errors import UnknownNameError as UnknownNameError
from safe_invariance_env.type_aliases import FloatArray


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
class PointCurvature:
    """Configuration-independent bounds on how a robot point moves with the joints.

    For a point on a chain of hinges, with o_k on joint k's axis ω_k and the chain length
    L_k = Σ of the distances from anchor k to the next anchors and on to the point (each
    is fixed in the rigid body between two joints, so L_k does not depend on q):

    * ``lengths`` L (n,), m: ‖∂p/∂q_k‖ = ‖ω_k × (p − o_k)‖ ≤ L_k for every q (0 for a
      joint that does not move the point);
    * ``spread`` Λ (n, n), m: ‖∂²p/∂q_i∂q_j‖ = ‖ω_i × (ω_j × (p − o_j))‖ ≤ L_j for i
      before j on the chain, so ‖∇²p[u, w]‖ ≤ |u|ᵀ Λ |w| with Λ_ij = L_later(i,j) (0 unless
      both joints move the point).

    Joints are in the model's state order (docs/guarantee.md, P3).
    """

    lengths: FloatArray
    spread: FloatArray

    @classmethod
    def of_chain(
        cls, anchors: Sequence[FloatArray], point: FloatArray, columns: Sequence[int], n: int
    ) -> PointCurvature:
        """The bounds of a point moved by the hinges whose axis points (``anchors``, m, root
        first, at any one configuration) are the state's joints ``columns`` of ``n``."""
        hops = np.linalg.norm(np.diff(np.array([*anchors, point]), axis=0), axis=1)
        along = np.cumsum(hops[::-1])[::-1]  # L_k: from anchor k out to the point
        lengths, spread = np.zeros(n), np.zeros((n, n))
        index = np.asarray(columns, dtype=np.int64)
        lengths[index] = along
        later = np.maximum.outer(np.arange(len(index)), np.arange(len(index)))
        spread[np.ix_(index, index)] = along[later]
        return cls(lengths, spread)


@dataclass(frozen=True)
class RobotState:
    """Dynamics and point kinematics at one state (q, q̇).

    Attributes:
        q, qdot: joint positions (rad) and velocities (rad/s), shape (n,).
        mass_matrix: M(q), (n, n), kg·m².
        bias: C(q, q̇)q̇ + g(q), (n,), N·m.
        point_index: row of each requested point in the stacked arrays below.
        positions: p of each point, (k, 3), m.
        jacobians: translational Jacobians J, (k, 3, n).
        jdot_qdot: J̇q̇ of each point, (k, 3), m/s².
        jacobian_dots: J̇ of each point, (k, 3, n), for the change of J over one step.
    """

    q: FloatArray
    qdot: FloatArray
    mass_matrix: FloatArray
    bias: FloatArray
    point_index: dict[str, int]
    positions: FloatArray
    jacobians: FloatArray
    jdot_qdot: FloatArray
    jacobian_dots: FloatArray

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.q.shape[0]

    def indices(self, names: Sequence[str]) -> list[int]:
        """Rows of ``names`` in the stacked point arrays."""
        try:
            return [self.point_index[name] for name in names]
        except KeyError as missing:
            raise unknown_name("point", missing.args[0], list(self.point_index)) from None

    def point_rows(self, names: Sequence[str]) -> slice | list[int]:
        """:meth:`indices` as a slice when the rows are consecutive (indexing then copies
        nothing; a shield's first constraint usually asks for the state's first points)."""
        rows = self.indices(names)
        if rows and rows[-1] - rows[0] == len(rows) - 1 and rows == sorted(rows):
            return slice(rows[0], rows[-1] + 1)
        return rows

    def point(self, name: str) -> PointKinematics:
        """Kinematics of a point that was requested when the state was evaluated."""
        (k,) = self.indices([name])
        return PointKinematics(self.positions[k], self.jacobians[k], self.jdot_qdot[k])

    def solve_mass(self, rhs: FloatArray) -> FloatArray:
        """M⁻¹ rhs for rhs of shape (n,) or (n, k).

        M⁻¹ comes from one Cholesky factorisation per state (M is symmetric positive
        definite for a physical robot), then each call is a product: a solve against
        hundreds of right-hand sides costs 10× more here than the product. A matrix that
        is not positive definite falls back to the LU solve.
        """
        inverse = self._mass_inverse
        if inverse is None:
            # float64 in, float64 out (numpy's stubs say floating[Any])
            return cast(FloatArray, np.linalg.solve(self.mass_matrix, rhs))
        return inverse @ rhs

    @functools.cached_property
    def _mass_inverse(self) -> FloatArray | None:
        n = self.mass_matrix.shape[0]
        _, inverse, info = _cholesky_solve(self.mass_matrix, np.eye(n))
        return inverse if info == 0 else None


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


def check_points(points: Sequence[str], valid: frozenset[str], order: Sequence[str]) -> None:
    """Raise UnknownNameError for the first of ``points`` not in ``valid``, listing ``order``."""
    if isinstance(points, str):
        raise InvalidInputError(f"points: expected a sequence of names, got the string {points!r}")
    for name in points:
        if name not in valid:
            raise unknown_name("point", name, order)
