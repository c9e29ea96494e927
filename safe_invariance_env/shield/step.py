"""What a shield returns for one physics step (both backends build the same object)."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from safe_invariance_env.constraints.base import ConstraintRows
from safe_invariance_env.core.controller import InvarianceStep
from safe_invariance_env.core.robust import UnmodelledTorque
from safe_invariance_env.core.torque_problem import LinearRows
from safe_invariance_env.robots.model import RobotState
from safe_invariance_env.type_aliases import FloatArray, IntArray

LyapunovRow = Callable[[RobotState, float, FloatArray], LinearRows]
"""(state, t, τ_nominal) ↦ the Theorem 3 row, supplied with a nominal controller's V(e)."""


_NO_ROWS = np.zeros(0, dtype=np.int64)
_NO_ROWS.flags.writeable = False


class StepSummary(NamedTuple):
    """The numbers a wrapper records per physics step, known before ``control``/``rows``.

    ``correction_norm`` is ‖τ_c − τ_no‖₂ (N·m), ``phi_max`` the largest Φ (−inf for no
    rows), ``active_rows`` the row ids binding at τ_c, ``y`` every row's value at the step's
    state (the rows' own y, before any chain adjustment).
    """

    feasible: bool
    correction_norm: float
    phi_max: float
    active_rows: IntArray
    y: FloatArray


class ShieldStep:
    """What the shield did at one physics step.

    ``tau`` is τ_c; ``corrected`` tells whether it differs from τ_nominal; ``feasible`` is
    False when the torque problem had no solution and the slack fallback was used — a
    fallback that only relaxed preference rows to their guarantee (``preferences_relaxed``)
    leaves it True.
    ``control`` (the invariance step: solution, Φ, z_c, z_no) and ``rows`` (the stacked
    rows) may be built on first access (:meth:`deferred`); read-only attributes.
    ``python_reason`` says why (part of) the step ran in Python on the compiled backend
    (None: all of it ran compiled, or the shield runs the numpy backend).
    ``unmodelled`` is the set the unmodelled torque of a stated model error lies in at the
    torque applied (``ShieldSettings.model_error``, ``core.robust.UnmodelledTorque``; None
    without one), ``model_error_bound`` its ρ (N·m, M̃⁻¹ norm; 0 without one).
    """

    __slots__ = (
        "_build",
        "_control",
        "_rows",
        "_summary",
        "python_reason",
        "solve_time",
        "tau",
        "tau_nominal",
        "unmodelled",
    )

    def __init__(
        self,
        tau: FloatArray,
        tau_nominal: FloatArray,
        control: InvarianceStep,
        rows: ConstraintRows,
        solve_time: float,
    ) -> None:
        self.tau, self.tau_nominal, self.solve_time = tau, tau_nominal, solve_time
        self.python_reason: str | None = None
        self.unmodelled: UnmodelledTorque | None = None
        self._control: InvarianceStep | None = control
        self._rows: ConstraintRows | None = rows
        self._build: Callable[[], tuple[InvarianceStep, ConstraintRows]] | None = None
        self._summary: StepSummary | None = None

    @classmethod
    def deferred(
        cls,
        tau: FloatArray,
        tau_nominal: FloatArray,
        solve_time: float,
        summary: StepSummary,
        build: Callable[[], tuple[InvarianceStep, ConstraintRows]],
    ) -> ShieldStep:
        """A step whose ``control`` and ``rows`` come from ``build()`` when first read."""
        step = cls.__new__(cls)
        step.tau, step.tau_nominal, step.solve_time = tau, tau_nominal, solve_time
        step.python_reason = None
        step.unmodelled = None
        step._control = step._rows = None
        step._build, step._summary = build, summary
        return step

    @property
    def model_error_bound(self) -> float:
        """ρ (N·m, M̃⁻¹ norm) of :attr:`unmodelled`, 0 without a model error."""
        return 0.0 if self.unmodelled is None else self.unmodelled.rho

    def _built(self) -> None:
        assert self._build is not None
        self._control, self._rows = self._build()
        self._build = None

    @property
    def control(self) -> InvarianceStep:
        if self._control is None:
            self._built()
        assert self._control is not None
        return self._control

    @property
    def rows(self) -> ConstraintRows:
        if self._rows is None:
            self._built()
        assert self._rows is not None
        return self._rows

    @property
    def feasible(self) -> bool:
        if self._summary is not None:
            return self._summary.feasible
        return self.control.solution.feasible

    @property
    def preferences_relaxed(self) -> IntArray:
        """Row ids of the preference rows the step's fallback relaxed to their guarantee
        (empty for most steps)."""
        if self._summary is not None:  # a solved step met every row
            return _NO_ROWS
        return self.control.solution.relaxed_rows

    @property
    def y(self) -> FloatArray:
        """Every row's value y = h at the step's state (read-only use)."""
        if self._summary is not None:
            return self._summary.y
        return self.rows.y

    @property
    def corrected(self) -> bool:
        return bool(np.any(self.tau != self.tau_nominal))

    @property
    def phi(self) -> FloatArray:
        return self.control.phi

    @property
    def correction_norm(self) -> float:
        """‖τ_c − τ_no‖₂ in N·m."""
        if self._summary is not None:
            return self._summary.correction_norm
        return float(np.linalg.norm(self.tau - self.tau_nominal))

    @property
    def phi_max(self) -> float:
        """The largest Φ over the rows (−inf without rows)."""
        if self._summary is not None:
            return self._summary.phi_max
        phi = self.control.phi
        return float(phi.max()) if phi.size else -np.inf

    @property
    def active_rows(self) -> IntArray:
        """Row ids binding at τ_c (``control.solution.active_rows``)."""
        if self._summary is not None:
            return self._summary.active_rows
        return self.control.solution.active_rows
