"""The compiled backend of a :class:`~safe_invariance_env.shield.torque_shield.TorqueShield`.

:class:`CompiledShield` lays out one :class:`~.workspace.Workspace` for the shield and
runs a step in as few kernel calls as possible:

* every constraint compiled and no Theorem 3 row, on a live MjData: one call
  (:func:`~.kernels.shield_data`: MuJoCo reads, rows, stacking, Euler chain, Φ, z_c,
  the active-set QP with warm start);
* with a ``FunctionConstraint`` (or another class without compiled rows) or a
  ``lyapunov`` row: the model state is read (compiled, or taken from the caller's
  RobotState), the Python rows are computed from a RobotState and written into the row
  buffers in their place in the stack, then the compiled rows and the rest run compiled.

Human sphere centres (c, ċ, c̈) come from each MovingSpheres' callable, read once per step
(and, with ``exact_chain``, once more at t + Δt: premise P5′ of ``docs/guarantee.md``).

With ``exact_chain`` and every block compiled, no Theorem 3 row, the ``active_set`` solver,
a ``MujocoRobotModel`` and no sphere with ``prediction="measured"``, the exact-chain check
of §4 runs compiled too (:func:`~.kernels.exact_chain`: ``mj_kinematics`` at the predicted
q⁺ on a scratch MjData, the rows' y there, the check and up to ``exact_chain_iterations``
re-solves), in the same call on a live MjData; otherwise the TorqueShield checks in Python.
What the kernels leave to Python: the slack-QP fallback of an infeasible problem
(:func:`~safe_invariance_env.core.solvers.minimum_violation_solution`), solvers other than
``active_set``, and the reference step itself when M has no Cholesky factor or an input is
not finite (the reference then solves with LU or raises the error it always raises).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from safe_invariance_env.constraints.base import ConstraintRows, ConstraintSet
from safe_invariance_env.core.controller import InvarianceController, InvarianceStep
from safe_invariance_env.core.solvers import (
    FEASIBILITY_TOL,
    TorqueSolution,
    minimum_violation_solution,
    solve_torque_problem,
)
from safe_invariance_env.core.torque_problem import LinearRows, TorqueProblem, assemble_unchecked
from safe_invariance_env.robots.model import RobotModel, RobotState
from safe_invariance_env.robots.mujoco_model import MujocoRobotModel
from safe_invariance_env.shield.compiled import kernels as k
from safe_invariance_env.shield.compiled.cache import drop_stale_cache
from safe_invariance_env.shield.compiled.workspace import ShieldConstants, Workspace
from safe_invariance_env.shield.step import LyapunovRow, ShieldStep, StepSummary
from safe_invariance_env.type_aliases import FloatArray

if TYPE_CHECKING:
    from numba.core.dispatcher import Dispatcher

ReferenceStep = Callable[[RobotState, float, FloatArray, "FloatArray | None"], ShieldStep]
"""The numpy backend's step (state, t, τ_no, τ_ext) ↦ ShieldStep."""
ChainStep = Callable[
    [RobotState, float, "FloatArray | None", ShieldStep, "FloatArray | None"], ShieldStep
]
"""The numpy backend's exact-chain check (state, t, τ_ext, step, w) ↦ checked ShieldStep
(w: the chain velocities if the kernel took them, else None)."""

logger = logging.getLogger(__name__)

_NO_ROWS = np.zeros(0, dtype=np.int64)
_NO_ROWS.flags.writeable = False
_NO_SHORTFALL = np.zeros(0)
_NO_SHORTFALL.flags.writeable = False
_LAWS = {
    ("sampled", "continuous"): k.LAW_SAMPLED,
    ("sampled", "semi_implicit_euler"): k.LAW_EULER,
    ("paper", "continuous"): k.LAW_PAPER,
    ("paper", "semi_implicit_euler"): k.LAW_PAPER,
}
#: Measured on a shared 2-core machine: the first call compiles every kernel once.
_COMPILE_SECONDS = 45
_announced: set[str] = set()
drop_stale_cache(k, "shield_data")


def kernel_cache_index(kernel: Dispatcher | None = None) -> Path | None:
    """numba's on-disk index of ``kernel`` (default: the shield's entry kernel), or None if
    numba's cache layout is unknown.

    numba caches next to the module (``shield/compiled/__pycache__``), or in
    ``$NUMBA_CACHE_DIR``, or, when the package folder is read-only, in the user's cache
    folder; the index exists once the kernel has been compiled on this machine.
    """
    try:
        return Path((kernel or k.shield_data)._cache._cache_file._index_path)
    except AttributeError:
        return None


def announce_compile(kernel: Dispatcher, what: str, seconds: int) -> None:
    """One log line, once per process for each ``what``, when ``kernel`` is about to be
    compiled (it takes about ``seconds`` s)."""
    index = kernel_cache_index(kernel)
    if what not in _announced and index is not None and not index.exists():
        logger.warning(
            "compiling %s (once per machine, ~%d s; cached in %s)", what, seconds, index.parent
        )
    _announced.add(what)


class CompiledShield:
    """Runs a TorqueShield's steps on the compiled kernels (see the module docstring).

    Args:
        model, constraints, controller: the TorqueShield's.
        dt: control period Δt (s); lookahead: the c look-ahead (s, 2Δt on an Euler plant);
        tau_reach: max(|τ_min|, |τ_max|) (N·m); disturbance_bound: δ (N·m).
        lyapunov: the Theorem 3 row, or None.
        reference_step: the numpy backend's step, for what the kernels leave to it.
        exact_chain: check the exact chain (compiled where the kernels can, see the module).
        chain_step: the numpy backend's check, for a step handed to ``reference_step``.
    """

    def __init__(
        self,
        model: RobotModel,
        constraints: ConstraintSet,
        controller: InvarianceController,
        *,
        dt: float,
        lookahead: float,
        tau_reach: FloatArray,
        disturbance_bound: float,
        lyapunov: LyapunovRow | None,
        reference_step: ReferenceStep,
        exact_chain: bool = False,
        chain_iterations: int,
        chain_step: ChainStep | None = None,
    ) -> None:
        announce_compile(k.shield_data, "the shield kernel", _COMPILE_SECONDS)
        self._model, self._controller = model, controller
        self._lyapunov, self._reference_step = lyapunov, reference_step
        self._exact_chain, self._chain_step = exact_chain, chain_step
        self._dt = dt
        self._mujoco = model if isinstance(model, MujocoRobotModel) else None
        lower, upper = controller._bounds if controller._bounds is not None else (None, None)
        assert lower is not None and upper is not None, "a TorqueShield always has bounds"
        self._lower, self._upper = lower, upper
        n = len(model.joint_names)
        self.points = constraints.points
        if self._mujoco is not None:
            bodies, sites, ids = self._mujoco.point_addresses(self.points)
            dofs = self._mujoco.model.nv
            damping = self._mujoco.implicit_damping
            qpos_index, dof_index = self._mujoco.qpos_index, self._mujoco.dof_index
        else:
            bodies = sites = ids = np.zeros(len(self.points), dtype=np.int64)
            dofs, damping = n, np.zeros(n)
            qpos_index = dof_index = np.arange(n)
        law = _LAWS[(controller.mode, controller.plant)]
        self._euler = law == k.LAW_EULER
        self._constants = ShieldConstants(
            constraints=constraints.constraints,
            points=self.points,
            joints=n,
            dofs=dofs,
            gamma=controller.gamma,
            degree=controller.relative_degree,
            drift_dt=(
                controller.drift * controller.dt
                if controller.mode == "sampled" and controller.dt is not None
                else np.zeros_like(controller.drift)
            ),
            tau_min=lower,
            tau_max=upper,
            tau_reach=tau_reach,
            dt=dt,
            lookahead=lookahead,
            disturbance_bound=disturbance_bound,
            law=law,
            compiled_qp=controller.solver == "active_set",
            extra_rows=0 if lyapunov is None else 1,
            feasibility_tol=FEASIBILITY_TOL,
            chain_iterations=chain_iterations,
            damping=damping,
            qpos_index=qpos_index,
            dof_index=dof_index,
            point_body=bodies,
            point_site=sites,
            point_id=ids,
        )
        self._layout(Workspace(self._constants))
        self._point_index = {name: row for row, name in enumerate(self.points)}
        self._labels = constraints.labels
        self._constraint_set = constraints
        self._degree = np.array(controller.relative_degree)
        self._degree.flags.writeable = False
        self._data: mujoco.MjData | None = None
        self._handles = np.zeros(2, dtype=np.uint64)
        self._mj: tuple[np.ndarray, ...] = ()
        self._scratch: mujoco.MjData | None = None
        self._scratch_handles = np.zeros(2, dtype=np.uint64)
        self._scratch_arrays: tuple[np.ndarray, ...] = ()

    def _layout(self, ws: Workspace) -> None:
        """Adopt ``ws`` and its views (also after growing the extra-row capacity)."""
        self.ws = ws
        self.spec, self.consts, self.work, self.iwork = ws.spec, ws.consts, ws.work, ws.iwork
        v = ws.view
        self._tau_no, self._tau_ext = v(k.W_TAU_NOMINAL), v(k.W_TAU_EXTERNAL)
        self._centers, self._extra_g, self._extra_h = v(k.W_CENTERS), v(k.W_EXTRA_G), v(k.W_EXTRA_H)
        self._state = tuple(
            v(s)
            for s in (k.W_Q, k.W_QDOT, k.W_MASS, k.W_BIAS, k.W_POSITIONS, k.W_JACOBIANS,
                      k.W_JACOBIAN_DOTS, k.W_JDOT_QDOT)
        )  # fmt: skip
        self._y, self._ydot, self._c, self._c_dot, self._d = (
            v(k.W_Y), v(k.W_YDOT), v(k.W_C), v(k.W_C_DOT), v(k.W_D)
        )  # fmt: skip
        self._a, self._b, self._a_dot, self._b_dot = v(k.W_A), v(k.W_B), v(k.W_A_DOT), v(k.W_B_DOT)
        self._phi, self._z_max, self._z_nominal = v(k.W_PHI), v(k.W_Z_MAX), v(k.W_Z_NOMINAL)
        self._tau, self._status, self._telemetry = v(k.W_TAU), v(k.I_STATUS), v(k.W_TELEMETRY)
        # The results a ShieldStep keeps: one contiguous region of ``work``, copied per step.
        first, last = ws.offsets[k.W_Y], ws.offsets[k.W_Z_NOMINAL] + ws.sizes[k.W_Z_NOMINAL][1]
        self._results = slice(int(first), int(last))
        self._active_rows, self._warm = v(k.I_ACTIVE_ROWS), v(k.I_WARM)
        self._python_blocks = [b for b in ws.blocks if b.kind == k.BLOCK_PYTHON]
        self._sphere_blocks = [
            (b.constraint, b.spheres, b.center_shape)
            for b in ws.blocks
            if b.kind == k.BLOCK_SPHERES
        ]
        self._one_call = (
            not self._python_blocks and self._lyapunov is None and self._mujoco is not None
        )
        # measured spheres bound their next output in Python (MovingSpheres.next_values)
        measured = any(c.prediction == "measured" for c, _, _ in self._sphere_blocks)
        self.checks_exact_chain = (
            self._exact_chain
            and self._one_call
            and self._euler
            and self._constants.compiled_qp
            and not measured
        )
        self._next_centers, self._history = v(k.W_NEXT_CENTERS), v(k.W_CHAIN_HISTORY)
        self._chain = tuple(
            v(s) for s in (k.W_CHAIN_Z, k.W_CHAIN_ROBUST, k.W_CHAIN_BOUND, k.W_CHAIN_TOL)
        )
        self._chain_w = v(k.W_CHAIN_W)

    #: What :meth:`_layout` derives from the workspace: views into its arrays, which a copy
    #: (deepcopy, pickle) would turn into unrelated arrays, so they are made anew instead.
    _VIEWS = frozenset(
        ("_tau_no", "_tau_ext", "_centers", "_extra_g", "_extra_h", "_state", "_y", "_ydot",
         "_c", "_c_dot", "_d", "_a", "_b", "_a_dot", "_b_dot", "_phi", "_z_max", "_z_nominal",
         "_tau", "_status", "_telemetry", "_active_rows", "_warm", "_mj", "_data",
         "_next_centers", "_history", "_chain", "_chain_w", "_scratch", "_scratch_arrays")
    )  # fmt: skip

    def __getstate__(self) -> dict[str, object]:
        return {name: value for name, value in vars(self).items() if name not in self._VIEWS}

    def __setstate__(self, state: dict[str, object]) -> None:
        vars(self).update(state)
        self._layout(self.ws)
        self._data, self._mj = None, ()
        self._scratch, self._scratch_arrays = None, ()

    # -- steps -----------------------------------------------------------------------------

    def from_data(
        self, data: mujoco.MjData, tau_nominal: FloatArray, tau_external: FloatArray | None
    ) -> ShieldStep:
        """The shield step for a live ``data`` after ``mj_step1`` (MuJoCo read compiled)."""
        start = time.perf_counter()
        tau_no = np.asarray(tau_nominal, dtype=np.float64)
        t = float(data.time)
        if self._mujoco is None or not self._set_inputs(tau_no, tau_external):
            state = self._model.evaluate_data(data, self.points)
            return self._reference(state, t, tau_no, tau_external)
        self._set_centers(t, self._centers)
        handles, mj = self._mujoco_views(data)
        if self.checks_exact_chain:
            scratch_handles, scratch = self._chain_inputs(t)
            status = k.shield_data_exact(handles, mj, scratch_handles, scratch, self.spec,
                                         self.consts, self.work, self.iwork, t)  # fmt: skip
            return self._finish(status, None, t, tau_no, tau_external, None, start)
        if self._one_call:
            status = k.shield_data(handles, mj, self.spec, self.consts, self.work, self.iwork)
            return self._finish(status, None, t, tau_no, tau_external, None, start)
        k.read_mujoco(handles, mj, self.spec, self.consts, self.work)
        return self._solve(self._state_from_work(), t, tau_no, tau_external, start)

    def from_state(
        self,
        state: RobotState,
        t: float,
        tau_nominal: FloatArray,
        tau_external: FloatArray | None,
    ) -> ShieldStep:
        """The shield step for a RobotState the caller has evaluated."""
        start = time.perf_counter()
        tau_no = np.asarray(tau_nominal, dtype=np.float64)
        if not (self._set_inputs(tau_no, tau_external) and self._set_state(state)):
            return self._reference(state, t, tau_no, tau_external)
        self._set_centers(t, self._centers)
        return self._solve(state, t, tau_no, tau_external, start)

    def _solve(
        self,
        state: RobotState,
        t: float,
        tau_no: FloatArray,
        tau_external: FloatArray | None,
        start: float,
    ) -> ShieldStep:
        """Python rows and the Theorem 3 row into the buffers, then the compiled rest."""
        degree = self._degree
        if self._python_blocks:
            degree = degree.copy()
            for block in self._python_blocks:
                rows = block.constraint.rows(state, t)
                span = slice(block.first_row, block.first_row + block.rows)
                n = self._c.shape[1]
                shapes = (rows.y.shape, rows.ydot.shape, rows.d.shape, np.shape(rows.c))
                if shapes != ((block.rows,),) * 3 + ((block.rows, n),):
                    return self._reference(state, t, tau_no, tau_external)
                self._y[span], self._ydot[span], self._d[span] = rows.y, rows.ydot, rows.d
                self._c[span] = rows.c
                self._c_dot[span] = 0.0 if rows.c_dot is None else rows.c_dot
                degree[span] = rows.relative_degree
        extra = None
        if self._lyapunov is not None:
            extra = self._lyapunov(state, t, tau_no)
            if not self._set_extra(extra):
                return self._reference(state, t, tau_no, tau_external)
        k.constraint_rows(self.spec, self.consts, self.work)
        status = k.solve_rows(self.spec, self.consts, self.work, self.iwork)
        if self.checks_exact_chain:
            scratch_handles, scratch = self._chain_inputs(t)
            status = k.exact_chain(scratch_handles, scratch, self.spec, self.consts, self.work,
                                   self.iwork, t, status)  # fmt: skip
        return self._finish(status, state, t, tau_no, tau_external, extra, start, degree)

    def _finish(
        self,
        status: int,
        state: RobotState | None,
        t: float,
        tau_no: FloatArray,
        tau_external: FloatArray | None,
        extra: LinearRows | None,
        start: float,
        degree: np.ndarray | None = None,
    ) -> ShieldStep:
        """The ShieldStep from the kernels' buffers, which the next step reuses: one copy of
        the results now; ``control`` and ``rows`` are built from it only when read."""
        if status in (k.STATUS_NOT_POSITIVE_DEFINITE, k.STATUS_NOT_FINITE):
            return self._reference(state or self._state_from_work(), t, tau_no, tau_external)
        if status == k.STATUS_INFEASIBLE and self.checks_exact_chain:
            # A first solve or a re-solve of the check without a solution: the reference
            # runs the step — its fallback may relax preferences, and its check must then
            # go on from there — on the w the kernel took before moving the history on.
            state = self._state_from_work() if state is None else state
            return self._reference(state, t, tau_no, tau_external, self._chain_w.copy())
        results = self.work[self._results].copy()
        degree = self._degree if degree is None else degree
        if status == k.STATUS_NOMINAL or status == k.STATUS_SOLVED:
            tau = self._tau.copy()
            _, iterations, _, _, binding, _ = self._status.tolist()
            active_rows = self._active_rows[:binding].copy()
            correction_norm, phi_max = self._telemetry.tolist()
            summary = StepSummary(True, correction_norm, phi_max, active_rows)

            def build() -> tuple[InvarianceStep, ConstraintRows]:
                solution = TorqueSolution(
                    tau, True, "active_set", active_rows, _NO_ROWS, _NO_SHORTFALL, iterations
                )
                return self._control_and_rows(results, solution, degree)

            return ShieldStep.deferred(tau, tau_no, time.perf_counter() - start, summary, build)
        if status == k.STATUS_CHAIN_UNMET:
            z, robust, bound, tolerance = (view.copy() for view in self._chain)
            failing = z + robust > bound + tolerance
            binding = int(self._status[4])
            solution = TorqueSolution(
                self._tau.copy(),
                False,
                "active_set",
                self._active_rows[:binding].copy(),
                np.flatnonzero(failing),
                (z + robust - bound)[failing],
                int(self._status[1]),
            )
            control, rows = self._control_and_rows(results, solution, degree)
            return ShieldStep(solution.tau, tau_no, control, rows, time.perf_counter() - start)
        rows = self._rows_of(results, degree)
        problem = self._problem(rows, self._view_of(results, k.W_Z_MAX), tau_no, extra)
        if status == k.STATUS_INFEASIBLE:
            solution = minimum_violation_solution(problem)
        else:
            controller = self._controller
            solution = solve_torque_problem(problem, controller.solver, controller._warm_start)
        control, rows = self._control_and_rows(results, solution, degree)
        return ShieldStep(solution.tau, tau_no, control, rows, time.perf_counter() - start)

    def _view_of(self, results: FloatArray, section: int) -> np.ndarray:
        """``section`` of a copy of the results region, shaped as its workspace view."""
        start = self.ws.offsets[section] - self._results.start
        view = results[start : start + self.ws.sizes[section][1]]
        shape = self.ws.shapes.get(section)
        return view if shape is None else view.reshape(shape)

    def _rows_of(self, results: FloatArray, degree: np.ndarray) -> ConstraintRows:
        v = functools.partial(self._view_of, results)
        return ConstraintRows(
            v(k.W_Y),
            v(k.W_YDOT),
            v(k.W_A),
            v(k.W_B),
            degree,
            self._labels,
            v(k.W_D),
            v(k.W_A_DOT) if self._euler else None,
            v(k.W_B_DOT) if self._euler else None,
        )

    def _control_and_rows(
        self, results: FloatArray, solution: TorqueSolution, degree: np.ndarray
    ) -> tuple[InvarianceStep, ConstraintRows]:
        v = functools.partial(self._view_of, results)
        control = InvarianceStep(solution, v(k.W_PHI), v(k.W_Z_MAX), v(k.W_Z_NOMINAL))
        return control, self._rows_of(results, degree)

    def _problem(
        self, rows: ConstraintRows, z_max: FloatArray, tau_no: FloatArray, extra: LinearRows | None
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
            self._controller.priority,
            self._constraint_set.physical_rows(
                self._state[0], self._state[1], self._dt, rows.a, rows.b
            ),
            # preference rows have degree 1, where the law reads y as the kernel gave it
            self._controller.guarantee_bound(rows.y, rows.ydot, self._z_nominal.copy(), z_max),
        )

    def _reference(
        self,
        state: RobotState,
        t: float,
        tau_no: FloatArray,
        tau_external: FloatArray | None,
        w: FloatArray | None = None,
    ) -> ShieldStep:
        """The numpy backend's step, sharing this backend's warm start; ``w``: the exact
        chain's velocities if the kernel took them."""
        warm = self._controller._warm_start
        size, count = int(self._warm[0]), int(self._warm[1])
        warm.size, warm.active = size, self._warm[2 : 2 + max(count, 0)].copy()
        step = self._reference_step(state, t, tau_no, tau_external)
        if self.checks_exact_chain:
            assert self._chain_step is not None, "a shield with exact_chain passes its check"
            step = self._chain_step(state, t, tau_external, step, w)
        self._warm[0], self._warm[1] = warm.size, warm.active.size
        self._warm[2 : 2 + warm.active.size] = warm.active
        return step

    # -- inputs ------------------------------------------------------------------------------

    def _set_inputs(self, tau_no: FloatArray, tau_external: FloatArray | None) -> bool:
        """τ_no and τ_ext into the buffers; False if their shapes are not (n,)."""
        if tau_no.shape != self._tau_no.shape:
            return False
        self._tau_no[:] = tau_no
        if tau_external is None:
            self._tau_ext[:] = 0.0
            return True
        try:
            external = np.asarray(tau_external, dtype=np.float64)
        except (TypeError, ValueError):
            return False
        if external.shape != self._tau_ext.shape:
            return False
        self._tau_ext[:] = external
        return True

    def _set_centers(self, t: float, centers: np.ndarray) -> None:
        """(c, ċ, c̈) of every sphere block at time t into ``centers`` (3, spheres, 3),
        checked by MovingSpheres."""
        for constraint, span, shape in self._sphere_blocks:
            states = constraint.centers(t)
            if type(states) is tuple and len(states) == 3:  # the kernel checks finiteness
                c, c_dot, c_ddot = states
                if not (
                    type(c) is type(c_dot) is type(c_ddot) is np.ndarray
                    and c.shape == c_dot.shape == c_ddot.shape == shape
                ):  # anything else: MovingSpheres checks and converts
                    c, c_dot, c_ddot = constraint.sphere_states(t)
                else:
                    constraint.note_centers(t, c)
            else:
                c, c_dot, c_ddot = constraint.sphere_states(t)
            centers[0, span], centers[1, span], centers[2, span] = c, c_dot, c_ddot

    def _set_state(self, state: RobotState) -> bool:
        """A caller's RobotState into the buffers; False if its sizes do not fit."""
        q, qdot, mass, bias, positions, jacobians, jacobian_dots, jdot_qdot = self._state
        if state.q.shape != q.shape or state.mass_matrix.shape != mass.shape:
            return False
        rows = state.indices(self.points)
        q[:], qdot[:], mass[:], bias[:] = state.q, state.qdot, state.mass_matrix, state.bias
        positions[:] = state.positions[rows]
        jacobians[:] = state.jacobians[rows]
        jacobian_dots[:] = state.jacobian_dots[rows]
        jdot_qdot[:] = state.jdot_qdot[rows]
        return True

    def _set_extra(self, extra: LinearRows) -> bool:
        """The Theorem 3 rows into the buffers (growing them if needed); False if malformed."""
        G = np.asarray(extra.G, dtype=np.float64)
        h = np.asarray(extra.h, dtype=np.float64)
        n = self._tau_no.shape[0]
        if G.ndim != 2 or G.shape[1] != n or h.shape != (G.shape[0],):
            return False
        if G.shape[0] > self._extra_h.shape[0]:
            warm = self._warm.copy()
            self._constants = dataclasses.replace(self._constants, extra_rows=G.shape[0])
            self._layout(Workspace(self._constants))
            self._warm[: warm.size] = warm
        count = G.shape[0]
        self._extra_g[:count], self._extra_h[:count] = G, h
        self.spec[k.H_EXTRA_ROWS] = count
        return True

    def _mujoco_views(self, data: mujoco.MjData) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """(mjModel*, mjData*) and the MjData arrays the reads need, made once per data.

        Keyed on the addresses too: a copied shield (deepcopy, pickle) holds new MjModel
        and MjData objects, and must never call MuJoCo with the old ones' pointers.
        """
        assert self._mujoco is not None
        model_address = self._mujoco.model._address
        if (
            data is not self._data
            or self._handles[0] != model_address
            or self._handles[1] != data._address
        ):
            self._handles[:] = (model_address, data._address)
            self._mj = (data.qpos, data.qvel, data.qfrc_bias, data.qfrc_passive, data.site_xpos,
                        data.xpos)  # fmt: skip
            self._data = data
        return self._handles, self._mj

    @property
    def chain_history(self) -> tuple[float, FloatArray] | None:
        """(t_{k−1}, y_{k−1}) the exact chain's next w_k is taken from, or None (no step yet)."""
        if self._history[0] != 1.0:
            return None
        return float(self._history[1]), self._history[2:].copy()

    @chain_history.setter
    def chain_history(self, history: tuple[float, FloatArray]) -> None:
        self._history[0], self._history[1] = 1.0, history[0]
        self._history[2:] = history[1]

    def _chain_inputs(self, t: float) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """The exact chain's inputs from Python: the sphere centres at t + Δt into the
        workspace, and :meth:`chain_scratch`."""
        self._set_centers(t + self._dt, self._next_centers)
        return self.chain_scratch()

    def chain_scratch(self) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """(mjModel*, scratch mjData*) and the scratch's (qpos, site_xpos, xpos) for
        ``kernels.exact_chain``: a MjData made once per model, whose other degrees of freedom
        are those the model evaluates with (``live_data``'s if it has one), as
        ``MujocoRobotModel.evaluate``."""
        assert self._mujoco is not None
        model = self._mujoco.model
        if self._scratch is None or self._scratch_handles[0] != model._address:
            self._scratch = mujoco.MjData(model)
            self._scratch_handles[:] = (model._address, self._scratch._address)
            scratch = self._scratch
            self._scratch_arrays = (scratch.qpos, scratch.site_xpos, scratch.xpos)
        if self._mujoco.live_data is not None:
            self._scratch.qpos[:] = self._mujoco.live_data.qpos
        return self._scratch_handles, self._scratch_arrays

    def _state_from_work(self) -> RobotState:
        """The model state in the buffers as a RobotState (copies), for Python rows."""
        q, qdot, mass, bias, positions, jacobians, jacobian_dots, jdot_qdot = self._state
        return RobotState(
            q=q.copy(),
            qdot=qdot.copy(),
            mass_matrix=mass.copy(),
            bias=bias.copy(),
            point_index=self._point_index,
            positions=positions.copy(),
            jacobians=jacobians.copy(),
            jdot_qdot=jdot_qdot.copy(),
            jacobian_dots=jacobian_dots.copy(),
        )
