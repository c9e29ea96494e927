"""A compiled step's results as the numpy backend's objects: rows, invariance step, (36).

The kernels leave a step's results in one contiguous region of ``work`` (from section
``y`` to ``z_nominal``), which a ShieldStep copies once; :class:`Results` reads that copy
as ConstraintRows and an InvarianceStep when a caller asks for them, and assembles the
torque problem (36) as the reference does for a step finished in Python.
"""

from __future__ import annotations

import math

import numpy as np

from safe_invariance_env.constraints.base import ConstraintRows, ConstraintSet
from safe_invariance_env.core.controller import InvarianceController, InvarianceStep
from safe_invariance_env.core.solvers import TorqueSolution
from safe_invariance_env.core.torque_problem import LinearRows, TorqueProblem, assemble_unchecked
from safe_invariance_env.shield.compiled.layout import Layout
from safe_invariance_env.type_aliases import FloatArray


class Results:
    """Readers of one shield's results region (``layout``) and its torque problem."""

    def __init__(
        self,
        layout: Layout,
        constraints: ConstraintSet,
        controller: InvarianceController,
        euler: bool,
        dt: float,
    ) -> None:
        self.layout, self.constraints, self.controller = layout, constraints, controller
        self.euler, self.dt = euler, dt
        self.span = layout.span("y", "z_nominal")
        lower, upper = controller._bounds if controller._bounds is not None else (None, None)
        assert lower is not None and upper is not None, "a TorqueShield always has bounds"
        self._lower, self._upper = lower, upper

    def view(self, results: FloatArray, section: str) -> np.ndarray:
        """``section`` of a copy of the results region, shaped as its workspace view."""
        start = self.layout.offsets[section] - self.span.start
        shape = self.layout.shapes[section]
        return results[start : start + math.prod(shape)].reshape(shape)

    def rows(self, results: FloatArray, degree: np.ndarray) -> ConstraintRows:
        """The stacked rows of the copy ``results`` (relative degrees ``degree``)."""
        return ConstraintRows(
            self.view(results, "y"),
            self.view(results, "ydot"),
            self.view(results, "a"),
            self.view(results, "b"),
            degree,
            self.constraints.labels,
            self.view(results, "d"),
            self.view(results, "a_dot") if self.euler else None,
            self.view(results, "b_dot") if self.euler else None,
        )

    def control_and_rows(
        self, results: FloatArray, solution: TorqueSolution, degree: np.ndarray
    ) -> tuple[InvarianceStep, ConstraintRows]:
        """The invariance step of ``solution`` and the rows, from the copy ``results``."""
        control = InvarianceStep(
            solution,
            self.view(results, "phi"),
            self.view(results, "z_max"),
            self.view(results, "z_nominal"),
        )
        return control, self.rows(results, degree)

    def problem(
        self,
        rows: ConstraintRows,
        z_max: FloatArray,
        z_nominal: FloatArray,
        tau_no: FloatArray,
        extra: LinearRows | None,
        q: FloatArray,
        qdot: FloatArray,
    ) -> TorqueProblem:
        """(36) as the reference assembles it, for the Python fallback and solvers."""
        return assemble_unchecked(
            rows.a,
            rows.b,
            z_max,
            tau_no,
            self._lower,
            self._upper,
            extra,
            self.controller.priority,
            self.constraints.physical_rows(q, qdot, self.dt, rows.a, rows.b),
            # preference rows have degree 1, where the law reads y as the kernel gave it
            self.controller.guarantee_bound(rows.y, rows.ydot, z_nominal, z_max),
        )
