"""Invariance control for one sample: rows (y, ẏ, a, b) and τ_no in, τ_c out.

This glues the core together — Φ (22)–(23), z_c (26)–(33) or the sampled bound, the
torque problem (36) with bounds, a solver — for any control-affine system whose rows
satisfy y^(r) = aᵀ τ + b (12). The robot shield builds the rows; this class does not
know where they come from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env.core.invariance import (
    Mode,
    Plant,
    PseudoInputLaw,
    checked_drift,
    checked_law_settings,
)
from safe_invariance_env.core.solvers import (
    DEFAULT_SOLVER,
    TorqueSolution,
    WarmStart,
    get_solver,
    solve_torque_problem,
)
from safe_invariance_env.core.torque_problem import (
    LinearRows,
    as_priority,
    assemble_unchecked,
    torque_bounds,
)
from safe_invariance_env.core.validation import (
    InvalidInputError,
    as_relative_degree,
    as_vector,
    require_negative,
)
from safe_invariance_env.type_aliases import FloatArray


@dataclass(frozen=True, slots=True)
class InvarianceStep:
    """What one call of :class:`InvarianceController` decided.

    ``solution.tau`` is τ_c; ``phi`` is Φ per row (22)–(23); ``z_max`` the bound z_c per
    row (+inf for rows outside the active set in paper mode); ``z_nominal`` = a·τ_no + b.
    """

    solution: TorqueSolution
    phi: FloatArray
    z_max: FloatArray
    z_nominal: FloatArray

    @property
    def tau(self) -> FloatArray:
        """Corrected torque τ_c."""
        return self.solution.tau


class InvarianceController:
    """Corrective control for a fixed set of m rows and n inputs.

    Args:
        gamma: (m,) or scalar γ_i < 0 (units of y/s^r_i).
        relative_degree: (m,) or scalar r_i ∈ {1, 2}.
        mode: ``"sampled"`` (default, needs ``dt``) or ``"paper"``.
        dt: sample period Δt in s.
        solver: a name from :func:`~safe_invariance_env.core.solvers.available_solvers`.
        tau_min, tau_max: (n,) torque bounds in N·m (None = unbounded).
        drift: (m,) or scalar bound on |ż_i| while τ is held (sampled mode).
        plant: ``"continuous"`` or ``"semi_implicit_euler"`` (see corrective_pseudo_input).
        priority: (m,) integer level of each row for an infeasible problem (0 is given up
            last, see :func:`~safe_invariance_env.core.solvers.minimum_violation_solution`);
            None: all rows alike.
        preference_room: (m,) r ≥ 0 per row (units of y): a row with r > 0 is a
            preference, y − r ≤ 0 its guarantee; an infeasible step may relax it to that
            (``TorqueProblem.guarantee``). None: every row is its own guarantee.
    """

    def __init__(
        self,
        gamma: ArrayLike,
        relative_degree: ArrayLike,
        *,
        mode: Mode = "sampled",
        dt: float | None = None,
        solver: str = DEFAULT_SOLVER,
        tau_min: ArrayLike | None = None,
        tau_max: ArrayLike | None = None,
        drift: ArrayLike = 0.0,
        plant: Plant = "continuous",
        priority: ArrayLike | None = None,
        preference_room: ArrayLike | None = None,
    ) -> None:
        self.m = max(int(np.size(gamma)), int(np.size(relative_degree)))
        self.gamma = as_vector(gamma, "gamma", self.m)
        require_negative(self.gamma, "gamma")
        self.relative_degree = as_relative_degree(relative_degree, self.m)
        self.dt: float | None = checked_law_settings(mode, dt, plant)
        self.mode: Mode = mode
        self.plant: Plant = plant
        get_solver(solver)
        self.solver = solver
        self.tau_min = tau_min
        self.tau_max = tau_max
        self._bounds: tuple[FloatArray, FloatArray] | None = None
        #: The input count n if array-valued bounds fix it (a scalar bound fits any n).
        self._inputs: int | None = next(
            (int(np.size(b)) for b in (tau_max, tau_min) if b is not None and np.ndim(b) > 0),
            None,
        )
        given = tau_max if tau_max is not None else tau_min  # None: both unbounded
        if given is not None:
            self._bounds = torque_bounds(tau_min, tau_max, int(np.size(given)))
        self.drift = checked_drift(drift, self.m)
        self.priority = None if priority is None else as_priority(priority, self.m)
        self.preference_room: FloatArray | None = None
        if preference_room is not None:
            room = as_vector(preference_room, "preference_room", self.m)
            if (room < 0.0).any():
                raise InvalidInputError(
                    f"preference_room: expected values ≥ 0, got {room.tolist()}"
                )
            self.preference_room = room if (room > 0.0).any() else None
        self._law = PseudoInputLaw(
            self.gamma, self.relative_degree, mode=mode, dt=self.dt, drift=self.drift, plant=plant
        )
        self._warm_start = WarmStart()

    def __call__(
        self,
        y: ArrayLike,
        ydot: ArrayLike,
        a: ArrayLike,
        b: ArrayLike,
        tau_nominal: ArrayLike,
        extra_rows: LinearRows | None = None,
        physical: LinearRows | None = None,
    ) -> InvarianceStep:
        """Corrected torque for rows y^(r) = a τ + b at the current sample.

        Shapes: y, ydot, b (m,); a (m, n); tau_nominal (n,); all finite. ``physical``: rows
        the world enforces (``TorqueProblem.physical``), for the infeasible fallback.
        """
        y_arr = np.asarray(y, dtype=np.float64)
        ydot_arr = np.asarray(ydot, dtype=np.float64)
        a_arr = np.asarray(a, dtype=np.float64)
        b_arr = np.asarray(b, dtype=np.float64)
        tau_no = np.asarray(tau_nominal, dtype=np.float64)
        m = self.m
        if (
            tau_no.ndim != 1
            or a_arr.shape != (m, tau_no.shape[0])
            or y_arr.shape != (m,)
            or ydot_arr.shape != (m,)
            or b_arr.shape != (m,)
        ):
            self._explain_shapes(y_arr, ydot_arr, a_arr, b_arr, tau_no)
        if not np.isfinite(a_arr.sum() + y_arr.sum() + ydot_arr.sum() + b_arr.sum() + tau_no.sum()):
            for name, value in (
                ("y", y_arr),
                ("ydot", ydot_arr),
                ("a", a_arr),
                ("b", b_arr),
                ("tau_nominal", tau_no),
            ):
                as_vector(value.ravel(), name)  # raises, naming the first non-finite input
        n = tau_no.shape[0]
        if self._bounds is None or self._bounds[0].shape[0] != n:
            self._bounds = torque_bounds(self.tau_min, self.tau_max, n)
        lower, upper = self._bounds
        z_nominal = a_arr @ tau_no + b_arr
        bound = self._law(y_arr, ydot_arr, z_nominal)
        problem = assemble_unchecked(
            a_arr,
            b_arr,
            bound.z_max,
            tau_no,
            lower,
            upper,
            extra_rows,
            self.priority,
            physical,
            self.guarantee_bound(y_arr, ydot_arr, z_nominal, bound.z_max),
        )
        solution = solve_torque_problem(problem, self.solver, self._warm_start)
        return InvarianceStep(solution, bound.phi, bound.z_max, z_nominal)

    def guarantee_bound(
        self, y: FloatArray, ydot: FloatArray, z_nominal: FloatArray, z_max: FloatArray
    ) -> FloatArray | None:
        """z_c of each row's guarantee, y − r ≤ 0 (``preference_room`` r), where the row is a
        preference; z_max elsewhere. None without preferences."""
        room = self.preference_room
        if room is None:
            return None
        relaxed = self._law(y - room, ydot, z_nominal).z_max
        return np.where(room > 0.0, np.maximum(relaxed, z_max), z_max)

    def _explain_shapes(
        self,
        y: FloatArray,
        ydot: FloatArray,
        a: FloatArray,
        b: FloatArray,
        tau_nominal: FloatArray,
    ) -> None:
        # Array bounds fix the input count n, so a wrong τ_no is named rather than blamed
        # on a; otherwise n is τ_no's length.
        n = self._inputs
        if tau_nominal.ndim != 1 or (n is not None and tau_nominal.shape[0] != n):
            expected = "(n,)" if n is None else f"({n},)"
            raise InvalidInputError(
                f"tau_nominal: expected shape {expected}, got {tau_nominal.shape}"
            )
        m, n = self.m, tau_nominal.shape[0]
        for name, value, shape in (
            ("y", y, (m,)),
            ("ydot", ydot, (m,)),
            ("b", b, (m,)),
            ("a", a, (m, n)),
        ):
            if value.shape != shape:
                raise InvalidInputError(f"{name}: expected shape {shape}, got {value.shape}")
