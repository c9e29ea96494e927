"""Constraint objects and their stacking into the rows of the torque problem.

Each constraint turns a :class:`~safe_invariance_env.robots.model.RobotState` and the time
into a block of :class:`KinematicRows`: output values y = h(x, η(t)) ≤ 0, their derivative
ẏ, a relative degree r, and the r-th derivative written as y^(r) = c q̈ + d. With the
robot dynamics q̈ = M⁻¹(τ + τ_ext − (C q̇ + g)) this is the I/O-linearisation (12):

    y^(r) = a τ + b,   a = c M⁻¹,   b = a (τ_ext − C q̇ − g) + d,

i.e. eqs. (14)–(17) with the torque error e_τ = −τ_ext. A bound δ on unmeasured external
joint torque, ‖τ_unmeasured‖₂ ≤ δ, adds the robust margin ‖a‖ δ to b (DESIGN §3).
:func:`constraint_rows` does that for all blocks with one factorisation of M.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from safe_invariance_env.core.validation import (
    as_vector,
    require_nonnegative_scalar,
)
from safe_invariance_env.robots.model import RobotState

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class KinematicRows:
    """k rows of one constraint: y, ẏ (k,), c (k, n), d (k,), relative degree r (k,)."""

    y: FloatArray
    ydot: FloatArray
    c: FloatArray
    d: FloatArray
    relative_degree: NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class ConstraintRows:
    """Stacked rows y^(r) = a τ + b of all constraints, ready for the math core.

    ``labels[i]`` names row i (e.g. ``"sphere[0]@ee"``).
    """

    y: FloatArray
    ydot: FloatArray
    a: FloatArray
    b: FloatArray
    relative_degree: NDArray[np.int64]
    labels: tuple[str, ...]


class Constraint(ABC):
    """A block of rows h_i(x, η(t)) ≤ 0 (negative inside the admissible set)."""

    #: Robot points (bodies, sites or frames) whose kinematics the rows need.
    points: tuple[str, ...] = ()

    @property
    @abstractmethod
    def labels(self) -> tuple[str, ...]:
        """One name per row, fixed for the constraint's lifetime."""

    @abstractmethod
    def rows(self, state: RobotState, t: float) -> KinematicRows:
        """Rows at the robot state ``state`` and time ``t`` (s)."""


def required_points(constraints: Sequence[Constraint]) -> tuple[str, ...]:
    """Every point any constraint needs, each once, in first-use order."""
    return tuple(dict.fromkeys(p for constraint in constraints for p in constraint.points))


def constraint_rows(
    constraints: Sequence[Constraint],
    state: RobotState,
    t: float,
    tau_external: ArrayLike | None = None,
    disturbance_bound: float = 0.0,
) -> ConstraintRows:
    """Stack all constraint blocks into y^(r) = a τ + b.

    Args:
        constraints: the constraint objects.
        state: robot state evaluated with at least :func:`required_points`.
        t: time in s.
        tau_external: measured external joint torque τ_ext (n,), N·m, e.g. from an F/T
            sensor as Jᵀ f (None = 0).
        disturbance_bound: δ ≥ 0 bounding ‖unmeasured external joint torque‖₂ (N·m).
    """
    blocks = [constraint.rows(state, t) for constraint in constraints]
    n = state.n
    if blocks:
        y = np.concatenate([block.y for block in blocks])
        ydot = np.concatenate([block.ydot for block in blocks])
        c = np.vstack([block.c for block in blocks])
        d = np.concatenate([block.d for block in blocks])
        degree = np.concatenate([block.relative_degree for block in blocks])
    else:
        y = ydot = d = np.zeros(0)
        c = np.zeros((0, n))
        degree = np.zeros(0, dtype=np.int64)
    a = state.solve_mass(c.T).T if c.shape[0] else c
    drive = -state.bias
    if tau_external is not None:
        drive = drive + as_vector(tau_external, "tau_external", n)
    b = a @ drive + d
    delta = require_nonnegative_scalar(disturbance_bound, "disturbance_bound")
    if delta > 0.0:
        b = b + delta * np.linalg.norm(a, axis=1)
    labels = tuple(label for constraint in constraints for label in constraint.labels)
    return ConstraintRows(y, ydot, a, b, degree, labels)
