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
import logging
import time
from collections.abc import Callable
from typing import Any, cast

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env._jit import cache_index
from safe_invariance_env.constraints.base import ConstraintRows, ConstraintSet
from safe_invariance_env.constraints.sphere import MovingSpheres
from safe_invariance_env.core.controller import InvarianceController, InvarianceStep
from safe_invariance_env.core.solvers import (
    FEASIBILITY_TOL,
    TorqueSolution,
    minimum_violation_solution,
    solve_torque_problem,
)
from safe_invariance_env.core.torque_problem import LinearRows
from safe_invariance_env.robots.model import RobotModel, RobotState
from safe_invariance_env.robots.mujoco_model import MujocoRobotModel
from safe_invariance_env.shield.compiled import kernels as k
from safe_invariance_env.shield.compiled import layout as lay
from safe_invariance_env.shield.compiled.handles import MujocoHandles
from safe_invariance_env.shield.compiled.layout import HEADER, STATUS
from safe_invariance_env.shield.compiled.results import Results
from safe_invariance_env.shield.compiled.workspace import ShieldConstants, Workspace
from safe_invariance_env.shield.step import LyapunovRow, ShieldStep, StepSummary
from safe_invariance_env.type_aliases import FloatArray

ReferenceStep = Callable[[RobotState, float, FloatArray, "ArrayLike | None"], ShieldStep]
"""The numpy backend's step (state, t, τ_no, τ_ext) ↦ ShieldStep."""
ChainStep = Callable[
    [RobotState, float, "ArrayLike | None", ShieldStep, "FloatArray | None"], ShieldStep
]
"""The numpy backend's exact-chain check (state, t, τ_ext, step, w) ↦ checked ShieldStep
(w: the chain velocities if the kernel took them, else None)."""

logger = logging.getLogger(__name__)

_NO_ROWS = np.zeros(0, dtype=np.int64)
_NO_ROWS.flags.writeable = False
_NO_SHORTFALL = np.zeros(0)
_NO_SHORTFALL.flags.writeable = False
_LAWS = {
    ("sampled", "continuous"): lay.LAW_SAMPLED,
    ("sampled", "semi_implicit_euler"): lay.LAW_EULER,
    ("paper", "continuous"): lay.LAW_PAPER,
    ("paper", "semi_implicit_euler"): lay.LAW_PAPER,
}
#: Measured on a shared 2-core machine: the first call compiles every kernel once.
_COMPILE_SECONDS = 45
#: Why a step left the compiled path, by kernel status (``ShieldStep.python_reason``).
_STATUS_REASONS = {
    lay.STATUS_NOT_POSITIVE_DEFINITE: "M had no Cholesky factor (the reference solves with LU)",
    lay.STATUS_NOT_FINITE: "an input or row was not finite (the reference reports it)",
    lay.STATUS_INFEASIBLE: "the torque problem was infeasible (its slack-QP fallback runs in "
    "Python)",
}
_UNTAKEN = "inputs the kernels do not take (the reference checks them)"
_announced: set[str] = set()


def announce_compile(kernel: Any, what: str, seconds: int) -> None:
    """One log line, once per process for each ``what``, when ``kernel`` is about to be
    compiled (it takes about ``seconds`` s). numba caches next to the module
    (``__pycache__``), or in ``$NUMBA_CACHE_DIR``, or, when the package folder is read-only,
    in the user's cache folder; the index exists once the kernel was compiled here."""
    index = cache_index(kernel)
    if what not in _announced and index is not None and not index.exists():
        logger.warning(
            "compiling %s (once per machine, ~%d s; cached in %s)", what, seconds, index.parent
        )
    _announced.add(what)


def _constants(
    model: RobotModel,
    constraints: ConstraintSet,
    controller: InvarianceController,
    law: int,
    *,
    dt: float,
    lookahead: float,
    tau_reach: FloatArray,
    disturbance_bound: float,
    extra_rows: int,
    chain_iterations: int,
) -> ShieldConstants:
    """What the workspace needs from the shield: sizes, constants and MuJoCo addresses."""
    n, points = len(model.joint_names), constraints.points
    if isinstance(model, MujocoRobotModel):
        bodies, sites, ids = model.point_addresses(points)
        dofs, damping = model.model.nv, model.implicit_damping
        qpos_index, dof_index = model.qpos_index, model.dof_index
    else:
        bodies = sites = ids = np.zeros(len(points), dtype=np.int64)
        dofs, damping = n, np.zeros(n)
        qpos_index = dof_index = np.arange(n)
    lower, upper = controller._bounds if controller._bounds is not None else (None, None)
    assert lower is not None and upper is not None, "a TorqueShield always has bounds"
    dt_law = controller.dt if controller.mode == "sampled" else None
    return ShieldConstants(
        constraints=constraints.constraints,
        points=points,
        joints=n,
        dofs=dofs,
        gamma=controller.gamma,
        degree=controller.relative_degree,
        drift_dt=controller.drift * dt_law
        if dt_law is not None
        else np.zeros_like(controller.drift),
        tau_min=lower,
        tau_max=upper,
        tau_reach=tau_reach,
        dt=dt,
        lookahead=lookahead,
        disturbance_bound=disturbance_bound,
        law=law,
        compiled_qp=controller.solver == "active_set",
        extra_rows=extra_rows,
        feasibility_tol=FEASIBILITY_TOL,
        chain_iterations=chain_iterations,
        damping=damping,
        qpos_index=qpos_index,
        dof_index=dof_index,
        point_body=bodies,
        point_site=sites,
        point_id=ids,
    )


def _static_reasons(
    python_types: list[str],
    *,
    theorem3: bool,
    solver: str | None,
    model: str | None,
    chain_in_python: bool,
    measured: bool,
    disturbed: bool = False,
) -> tuple[str, ...]:
    """Why every step of a compiled shield runs partly in Python (empty: none does):
    constraint types without compiled rows, a Theorem 3 row, a solver other than
    ``active_set``, a model the kernels do not read, an exact chain checked in Python."""
    reasons = [
        f"{name} rows are computed in Python (compiled types: "
        "shield.compiled.registry.COMPILED_TYPES)"
        for name in python_types
    ]
    if theorem3:
        reasons.append("the Theorem 3 row (lyapunov) is computed in Python")
    if solver is not None:
        reasons.append(f"solver {solver!r} runs in Python (the kernels solve with 'active_set')")
    if model is not None:
        reasons.append(
            f"the robot model ({model}) is evaluated in Python (the kernels read a "
            "MujocoRobotModel)"
        )
    if chain_in_python:
        why = [
            *(["spheres with prediction='measured'"] if measured else []),
            *(["disturbance_bound > 0: P3's bound at the predicted state"] if disturbed else []),
        ]
        reasons.append(
            "the exact-chain check runs in Python" + (f" ({'; '.join(why)})" if why else "")
        )
    return tuple(dict.fromkeys(reasons))


def write_centers(
    sphere_blocks: list[tuple[MovingSpheres, slice, tuple[int, int]]],
    t: float,
    centers: np.ndarray,
) -> None:
    """(c, ċ, c̈) of every sphere block (constraint, span, shape) at time t (s) into
    ``centers`` (3, spheres, 3), checked by MovingSpheres."""
    for constraint, span, shape in sphere_blocks:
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
        self._constraint_set = constraints
        self.points = constraints.points
        law = _LAWS[(controller.mode, controller.plant)]
        self._euler = law == lay.LAW_EULER
        self._disturbed = disturbance_bound > 0.0
        self._constants = _constants(
            model, constraints, controller, law, dt=dt, lookahead=lookahead,
            tau_reach=tau_reach, disturbance_bound=disturbance_bound,
            extra_rows=0 if lyapunov is None else 1, chain_iterations=chain_iterations,
        )  # fmt: skip
        self._layout(Workspace(self._constants))
        self._point_index = {name: row for row, name in enumerate(self.points)}
        self._labels = constraints.labels
        self._degree = np.array(controller.relative_degree)
        self._degree.flags.writeable = False
        self._handles = MujocoHandles(self._mujoco) if self._mujoco is not None else None

    def _layout(self, ws: Workspace) -> None:
        """Adopt ``ws`` and its views (also after growing the extra-row capacity)."""
        self.ws = ws
        self.spec, self.consts, self.work, self.iwork = ws.spec, ws.consts, ws.work, ws.iwork
        v = ws.view
        self._tau_no, self._tau_ext = v("tau_nominal"), v("tau_external")
        self._centers, self._extra_g, self._extra_h = v("centers"), v("extra_g"), v("extra_h")
        self._state = tuple(
            v(s)
            for s in ("q", "qdot", "mass", "bias", "positions", "jacobians",
                      "jacobian_dots", "jdot_qdot")
        )  # fmt: skip
        self._y, self._ydot, self._c, self._c_dot, self._d = (
            v("y"), v("ydot"), v("c"), v("c_dot"), v("d")
        )  # fmt: skip
        self._a, self._b, self._a_dot, self._b_dot = v("a"), v("b"), v("a_dot"), v("b_dot")
        self._phi, self._z_max, self._z_nominal = v("phi"), v("z_max"), v("z_nominal")
        self._tau, self._status, self._telemetry = v("tau"), v("status"), v("telemetry")
        # The results a ShieldStep keeps: one contiguous region of ``work``, copied per step.
        self._read = Results(ws.layout, self._constraint_set, self._controller, self._euler,
                             self._dt)  # fmt: skip
        self._results = self._read.span
        self._active_rows, self._warm = v("active_rows"), v("warm")
        self._python_blocks = [b for b in ws.blocks if not b.compiled]
        self._sphere_blocks: list[tuple[MovingSpheres, slice, tuple[int, int]]] = [
            (cast(MovingSpheres, b.constraint), b.sphere_span, (b.spheres, 3))
            for b in ws.blocks
            if b.spheres
        ]
        self._one_call = (
            not self._python_blocks and self._lyapunov is None and self._mujoco is not None
        )
        # measured spheres bound their next output in Python (MovingSpheres.next_values)
        measured = any(c.prediction == "measured" for c, _, _ in self._sphere_blocks)
        # δ > 0: P3's bound at the predicted state (Constraint.disturbance_effect) is
        # computed in Python
        disturbed = self._disturbed
        self.checks_exact_chain = (
            self._exact_chain
            and self._one_call
            and self._euler
            and self._constants.compiled_qp
            and not measured
            and not disturbed
        )
        self.python_reasons = _static_reasons(
            [type(b.constraint).__name__ for b in self._python_blocks],
            theorem3=self._lyapunov is not None,
            solver=None if self._constants.compiled_qp else self._controller.solver,
            model=None if self._mujoco is not None else type(self._model).__name__,
            chain_in_python=self._exact_chain and not self.checks_exact_chain,
            measured=measured,
            disturbed=disturbed,
        )
        self._next_centers, self._history = v("next_centers"), v("chain_history")
        self._chain = tuple(v(s) for s in ("chain_z", "chain_robust", "chain_bound", "chain_tol"))
        self._chain_w = v("chain_w")
        self._state_centers, self._state_y = v("state_centers"), v("state_y")

    #: What :meth:`_layout` derives from the workspace: views into its arrays, which a copy
    #: (deepcopy, pickle) would turn into unrelated arrays, so they are made anew instead.
    _VIEWS = frozenset(
        ("_tau_no", "_tau_ext", "_centers", "_extra_g", "_extra_h", "_state", "_y", "_ydot",
         "_c", "_c_dot", "_d", "_a", "_b", "_a_dot", "_b_dot", "_phi", "_z_max", "_z_nominal",
         "_tau", "_status", "_telemetry", "_active_rows", "_warm", "_next_centers", "_history",
         "_chain", "_chain_w", "_state_centers", "_state_y")
    )  # fmt: skip

    def __getstate__(self) -> dict[str, object]:
        return {name: value for name, value in vars(self).items() if name not in self._VIEWS}

    def __setstate__(self, state: dict[str, object]) -> None:
        vars(self).update(state)
        self._layout(self.ws)

    # -- steps -----------------------------------------------------------------------------

    def from_data(
        self, data: mujoco.MjData, tau_nominal: ArrayLike, tau_external: ArrayLike | None
    ) -> ShieldStep:
        """The shield step for a live ``data`` after ``mj_step1`` (MuJoCo read compiled);
        its ``python_reason`` names why it ran partly in Python, if it did."""
        step = self._from_data(data, tau_nominal, tau_external)
        if step.python_reason is None and self.python_reasons:
            step.python_reason = self.python_reasons[0]
        return step

    def _from_data(
        self, data: mujoco.MjData, tau_nominal: ArrayLike, tau_external: ArrayLike | None
    ) -> ShieldStep:
        start = time.perf_counter()
        tau_no = np.asarray(tau_nominal, dtype=np.float64)
        t = float(data.time)
        written = write_inputs(self._tau_no, self._tau_ext, tau_no, tau_external)
        if self._handles is None or not written:
            state = self._model.evaluate_data(data, self.points)  # type: ignore[attr-defined]
            return self._reference(state, t, tau_no, tau_external)
        self._set_centers(t, self._centers)
        handles, mj = self._handles.live(data)
        if self.checks_exact_chain:
            scratch_handles, scratch = self._chain_inputs(t)
            status = k.shield_data_exact(handles, mj, scratch_handles, scratch, self.spec,
                                         self.consts, self.work, self.iwork, t)  # fmt: skip
            return self._finish(status, None, t, tau_no, tau_external, None, start)
        if self._one_call:
            status = k.shield_data(handles, mj, self.spec, self.consts, self.work, self.iwork)
            return self._finish(status, None, t, tau_no, tau_external, None, start)
        k.read_mujoco(handles, mj, self.spec, self.consts, self.work)
        state = state_from_views(self._state, self._point_index)
        return self._solve(state, t, tau_no, tau_external, start)

    def dynamics(self) -> tuple[np.ndarray, np.ndarray]:
        """Views of M̃ (n, n) and the bias (n,) of the state the latest step read."""
        return self._state[2], self._state[3]

    def from_state(
        self,
        state: RobotState,
        t: float,
        tau_nominal: ArrayLike,
        tau_external: ArrayLike | None,
    ) -> ShieldStep:
        """The shield step for a RobotState the caller has evaluated (``python_reason`` as
        :meth:`from_data`'s, the model evaluation aside: the caller did that)."""
        step = self._from_state(state, t, tau_nominal, tau_external)
        if step.python_reason is None:
            reasons = [r for r in self.python_reasons if not r.startswith("the robot model")]
            step.python_reason = reasons[0] if reasons else None
        return step

    def _from_state(
        self,
        state: RobotState,
        t: float,
        tau_nominal: ArrayLike,
        tau_external: ArrayLike | None,
    ) -> ShieldStep:
        start = time.perf_counter()
        tau_no = np.asarray(tau_nominal, dtype=np.float64)
        if not (
            write_inputs(self._tau_no, self._tau_ext, tau_no, tau_external)
            and write_state(self._state, state, self.points)
        ):
            return self._reference(state, t, tau_no, tau_external)
        self._set_centers(t, self._centers)
        return self._solve(state, t, tau_no, tau_external, start)

    def _solve(
        self,
        state: RobotState,
        t: float,
        tau_no: FloatArray,
        tau_external: ArrayLike | None,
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
        tau_external: ArrayLike | None,
        extra: LinearRows | None,
        start: float,
        degree: np.ndarray | None = None,
    ) -> ShieldStep:
        """The ShieldStep from the kernels' buffers, which the next step reuses: one copy of
        the results now; ``control`` and ``rows`` are built from it only when read."""
        reason = _STATUS_REASONS.get(status)
        if status in (lay.STATUS_NOT_POSITIVE_DEFINITE, lay.STATUS_NOT_FINITE):
            state = state or state_from_views(self._state, self._point_index)
            return self._reference(state, t, tau_no, tau_external, reason=reason)
        if status == lay.STATUS_INFEASIBLE and self.checks_exact_chain:
            # A first solve or a re-solve of the check without a solution: the reference
            # runs the step — its fallback may relax preferences, and its check must then
            # go on from there — on the w the kernel took before moving the history on.
            state = state_from_views(self._state, self._point_index) if state is None else state
            w = self._chain_w.copy()
            return self._reference(state, t, tau_no, tau_external, w, reason=reason)
        results = self.work[self._results].copy()
        degree = self._degree if degree is None else degree
        if status == lay.STATUS_NOMINAL or status == lay.STATUS_SOLVED:
            tau = self._tau.copy()
            _, iterations, _, _, binding, _ = self._status.tolist()
            active_rows = self._active_rows[:binding].copy()
            correction_norm, phi_max = self._telemetry.tolist()
            y = self._read.view(results, "y")
            summary = StepSummary(True, correction_norm, phi_max, active_rows, y)

            def build() -> tuple[InvarianceStep, ConstraintRows]:
                solution = TorqueSolution(
                    tau, True, "active_set", active_rows, _NO_ROWS, _NO_SHORTFALL, iterations
                )
                return self._read.control_and_rows(results, solution, degree)

            return ShieldStep.deferred(tau, tau_no, time.perf_counter() - start, summary, build)
        if status == lay.STATUS_CHAIN_UNMET:
            z, robust, bound, tolerance = (view.copy() for view in self._chain)
            failing = z + robust > bound + tolerance
            binding = int(self._status[STATUS.binding])
            solution = TorqueSolution(
                self._tau.copy(),
                False,
                "active_set",
                self._active_rows[:binding].copy(),
                np.flatnonzero(failing),
                (z + robust - bound)[failing],
                int(self._status[STATUS.iterations]),
            )
            control, rows = self._read.control_and_rows(results, solution, degree)
            return ShieldStep(solution.tau, tau_no, control, rows, time.perf_counter() - start)
        rows = self._read.rows(results, degree)
        z_max = self._read.view(results, "z_max")
        q, qdot = self._state[0], self._state[1]
        problem = self._read.problem(rows, z_max, self._z_nominal.copy(), tau_no, extra, q, qdot)
        if status == lay.STATUS_INFEASIBLE:
            solution = minimum_violation_solution(problem)
        else:
            controller = self._controller
            solution = solve_torque_problem(problem, controller.solver, controller._warm_start)
        control, rows = self._read.control_and_rows(results, solution, degree)
        step = ShieldStep(solution.tau, tau_no, control, rows, time.perf_counter() - start)
        step.python_reason = reason
        return step

    def _reference(
        self,
        state: RobotState,
        t: float,
        tau_no: FloatArray,
        tau_external: ArrayLike | None,
        w: FloatArray | None = None,
        reason: str | None = _UNTAKEN,
    ) -> ShieldStep:
        """The numpy backend's step, sharing this backend's warm start; ``w``: the exact
        chain's velocities if the kernel took them; ``reason``: why (the step's
        ``python_reason``)."""
        warm = self._controller._warm_start
        size, count = int(self._warm[0]), int(self._warm[1])
        warm.size, warm.active = size, self._warm[2 : 2 + max(count, 0)].copy()
        step = self._reference_step(state, t, tau_no, tau_external)
        if self.checks_exact_chain:
            assert self._chain_step is not None, "a shield with exact_chain passes its check"
            step = self._chain_step(state, t, tau_external, step, w)
        self._warm[0], self._warm[1] = warm.size, warm.active.size
        self._warm[2 : 2 + warm.active.size] = warm.active
        step.python_reason = reason
        return step

    # -- inputs ------------------------------------------------------------------------------

    def _set_centers(self, t: float, centers: np.ndarray) -> None:
        """Every sphere block's (c, ċ, c̈) at time t into ``centers`` (:func:`write_centers`)."""
        write_centers(self._sphere_blocks, t, centers)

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
        self.spec[HEADER.extra_rows] = count
        return True

    @property
    def chain_history(self) -> tuple[float, FloatArray] | None:
        """(t_{k−1}, y_{k−1}) the exact chain's next w_k is taken from, or None (no step yet)."""
        if self._history[0] != 1.0:
            return None
        return float(self._history[1]), self._history[2:].copy()

    @chain_history.setter
    def chain_history(self, history: tuple[float, FloatArray] | None) -> None:
        if history is None:  # no previous sample
            self._history[0] = 0.0
            return
        self._history[0], self._history[1] = 1.0, history[0]
        self._history[2:] = history[1]

    @property
    def evaluates_states(self) -> bool:
        """Whether :meth:`values_at` runs compiled (every row compiled, a MuJoCo model)."""
        return self._one_call

    def values_at(self, data: mujoco.MjData) -> FloatArray:
        """y of every row at ``data``'s (qpos, qvel) and time, which MuJoCo need not have
        forwarded (``kernels.state_values``; only when :attr:`evaluates_states`)."""
        assert self._one_call, "values_at needs every row compiled and a MuJoCo model"
        self._set_centers(float(data.time), self._state_centers)
        handles, scratch = self.chain_scratch()
        k.state_values(handles, scratch, data.qpos, data.qvel, self.spec, self.consts, self.work)
        return self._state_y.copy()

    def _chain_inputs(self, t: float) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """The exact chain's inputs from Python: the sphere centres at t + Δt into the
        workspace, and :meth:`chain_scratch`."""
        self._set_centers(t + self._dt, self._next_centers)
        return self.chain_scratch()

    def chain_scratch(self) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """The scratch MjData of the exact chain (:meth:`MujocoHandles.scratch`)."""
        assert self._handles is not None
        return self._handles.scratch()


def write_inputs(
    tau_no_view: FloatArray, tau_ext_view: FloatArray, tau_no: FloatArray, tau_external: Any
) -> bool:
    """τ_no and τ_ext (None: zero) into their workspace views; False if their shapes are
    not the views'."""
    if tau_no.shape != tau_no_view.shape:
        return False
    tau_no_view[:] = tau_no
    if tau_external is None:
        tau_ext_view[:] = 0.0
        return True
    try:
        external = np.asarray(tau_external, dtype=np.float64)
    except (TypeError, ValueError):
        return False
    if external.shape != tau_ext_view.shape:
        return False
    tau_ext_view[:] = external
    return True


def write_state(views: tuple[np.ndarray, ...], state: RobotState, points: tuple[str, ...]) -> bool:
    """A caller's RobotState (its ``points``) into the workspace's model-state views
    (q, q̇, M, bias, p, J, J̇, J̇q̇); False if its sizes do not fit."""
    q, qdot, mass, bias, positions, jacobians, jacobian_dots, jdot_qdot = views
    if state.q.shape != q.shape or state.mass_matrix.shape != mass.shape:
        return False
    rows = state.indices(points)
    q[:], qdot[:], mass[:], bias[:] = state.q, state.qdot, state.mass_matrix, state.bias
    positions[:] = state.positions[rows]
    jacobians[:] = state.jacobians[rows]
    jacobian_dots[:] = state.jacobian_dots[rows]
    jdot_qdot[:] = state.jdot_qdot[rows]
    return True


def state_from_views(views: tuple[np.ndarray, ...], point_index: dict[str, int]) -> RobotState:
    """The model state in the workspace's views as a RobotState (copies), for Python rows."""
    q, qdot, mass, bias, positions, jacobians, jacobian_dots, jdot_qdot = views
    return RobotState(
        q=q.copy(),
        qdot=qdot.copy(),
        mass_matrix=mass.copy(),
        bias=bias.copy(),
        point_index=point_index,
        positions=positions.copy(),
        jacobians=jacobians.copy(),
        jdot_qdot=jdot_qdot.copy(),
        jacobian_dots=jacobian_dots.copy(),
    )
