"""Safety telemetry from a shield's own constraints, for envs that report none.

``SafeInvariance/PandaHuman-v0`` reports its true constraints itself (``cost``,
``violations``, ...). Any other env shielded through
:class:`~safe_invariance_env.wrappers.shieldable.MujocoArm` gets the same ``info`` keys
from :class:`ConstraintSafety`, over the constraints the shield was given, at their
guarantee (a preference row counts as violated only past the bound behind it, y − r > 0):

* ``violations``: physics steps that ended with a keep-out row violated (priority
  ``"keep_out"``: spheres around people or obstacles, retreat cylinders); ``cost`` is 1.0
  for an env step with any (the Safety-Gymnasium convention);
* ``limit_violations``: physics steps that ended with any other row violated;
* ``min_distance``: the smallest clearance of a robot point to a ``MovingSpheres`` sphere
  (m, negative inside; inf without spheres); ``h_max``: the largest row value;
* ``first_violation_substep``: the first violating physics step of the env step (−1: none).

A physics step's end state is the next one's start, where the shield evaluates every row
anyway: its y are taken from there, and the state at the end of the env step is
evaluated once more (``InvarianceShield.step``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from safe_invariance_env.constraints.base import ConstraintSet
from safe_invariance_env.constraints.sphere import MovingSpheres
from safe_invariance_env.type_aliases import FloatArray

#: The ``info`` keys :class:`ConstraintSafety` adds.
SAFETY_KEYS = (
    "cost",
    "violations",
    "limit_violations",
    "min_distance",
    "h_max",
    "first_violation_substep",
)


class ConstraintSafety:
    """Per env step safety totals of the rows of ``constraints`` (see the module docstring)."""

    def __init__(self, constraints: ConstraintSet) -> None:
        self.constraints = constraints
        room = constraints.preference_room
        self.room = np.zeros(len(constraints.labels)) if room is None else room
        self.keep_out = constraints.priorities == 0  # PRIORITY_LEVELS[0] == "keep_out"
        self.spheres = np.concatenate(
            [np.full(len(c.labels), isinstance(c, MovingSpheres)) for c in constraints.constraints]
        )
        self.begin()

    def begin(self) -> None:
        """An env step starts: its totals are zero."""
        self.violations = self.limit_violations = 0
        self.first_violation = -1
        self.min_distance, self.h_max = np.inf, -np.inf

    def record(self, substep: int, y: FloatArray) -> None:
        """The state that physics step ``substep`` ended in has row values ``y``."""
        true = y - self.room
        keep_out = bool((true[self.keep_out] > 0.0).any())
        other = bool((true[~self.keep_out] > 0.0).any())
        self.violations += keep_out
        self.limit_violations += other
        if (keep_out or other) and self.first_violation < 0:
            self.first_violation = substep
        if self.spheres.any():
            self.min_distance = min(self.min_distance, float(-true[self.spheres].max()))
        self.h_max = max(self.h_max, float(true.max(initial=-np.inf)))

    def take(
        self,
        violations: int,
        limit_violations: int,
        first_violation: int,
        min_distance: float,
        h_max: float,
    ) -> None:
        """The totals a compiled env step accumulated (what :meth:`record` would have)."""
        self.violations, self.limit_violations = violations, limit_violations
        self.first_violation = first_violation
        self.min_distance, self.h_max = min_distance, h_max

    def info(self) -> dict[str, Any]:
        """The env step's totals under their ``info`` keys (:data:`SAFETY_KEYS`)."""
        return {
            "cost": float(self.violations > 0),
            "violations": self.violations,
            "limit_violations": self.limit_violations,
            "min_distance": self.min_distance,
            "h_max": self.h_max,
            "first_violation_substep": self.first_violation,
        }
