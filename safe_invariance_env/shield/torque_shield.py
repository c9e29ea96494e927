"""The shield without gym: robot model + constraints + invariance control → τ_c.

    tau_c = shield(t, q, q̇, τ_nominal, τ_ext_measured).tau

Per call: one model evaluation, one stacking of all constraint rows (y, ẏ, a, b), the
pseudo-input bounds z_c (sampled or paper law), and one torque problem (36) with the
torque bounds. Nothing here knows about Gymnasium.

What the result guarantees, under which premises, and which terms are bounds or still
approximations: ``docs/guarantee.md``.

This module is the readable reference (``backend="numpy"``). The default
``backend="compiled"`` runs the same step as numba kernels (``shield/compiled/``), with the
same answers to round-off; see ``shield/backends.py``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env.constraints.base import (
    Constraint,
    ConstraintSet,
    require_gamma,
)
from safe_invariance_env.core.controller import InvarianceController
from safe_invariance_env.core.invariance import Plant
from safe_invariance_env.core.torque_problem import torque_bounds
from safe_invariance_env.core.validation import (
    InvalidInputError,
    require_positive_scalar,
)
from safe_invariance_env.robots.model import PointCurvature, RobotModel, RobotState
from safe_invariance_env.robots.mujoco_model import MujocoRobotModel
from safe_invariance_env.shield.backends import (
    compiled_unavailable,
    requested_backend,
    resolve_backend,
)
from safe_invariance_env.shield.model_error import ModelErrorBound
from safe_invariance_env.shield.numpy_backend import NumpyBackend
from safe_invariance_env.shield.settings import GammaOverride, ShieldSettings, resolve_settings
from safe_invariance_env.shield.step import LyapunovRow, ShieldStep
from safe_invariance_env.type_aliases import FloatArray, IntArray

if TYPE_CHECKING:
    import mujoco

    from safe_invariance_env.shield.compiled.compiled_shield import CompiledShield


def _control_period(model: RobotModel, dt: float | None, plant: Plant) -> float:
    """Δt (s): ``dt``, or a MuJoCo model's timestep; refuses an Euler plant whose step is
    not the MuJoCo model's (the shield would predict a step the simulator does not take)."""
    timestep = float(model.model.opt.timestep) if isinstance(model, MujocoRobotModel) else None
    if dt is None:
        return 1e-3 if timestep is None else timestep
    dt = require_positive_scalar(dt, "dt")
    if plant == "semi_implicit_euler" and timestep is not None and dt != timestep:
        raise InvalidInputError(
            f"dt: the semi-implicit Euler plant steps at the MuJoCo model's timestep "
            f"{timestep} s; got dt={dt} s (leave dt out to take the model's)"
        )
    return dt


class TorqueShield:
    """Invariance control for a robot model and a set of constraints.

    Args:
        model: a robot model (``evaluate(q, q̇, points)``).
        constraints: constraint objects; each carries its γ (``Constraint.gamma``).
        tau_min, tau_max: torque bounds in N·m (required: a shield must know its limits).
        dt: control period Δt in s, the physics step (None: a ``MujocoRobotModel``'s
            ``opt.timestep``, else 1e-3). On the semi-implicit Euler plant a MuJoCo model's
            timestep must equal it: that plant's step is the physics step.
        lyapunov: optional Theorem 3 row from the nominal controller.
        settings: a :class:`~safe_invariance_env.shield.settings.ShieldSettings` (or a
            mapping of its fields); ``overrides`` are more of its fields by name (e.g.
            ``mode="paper"``). Its ``plant`` defaults to ``"continuous"`` here (a real
            robot); ``exact_chain`` (None: on exactly for the sampled law on the Euler
            plant) checks τ_c against the exact discrete chain of every row one step ahead
            (``docs/guarantee.md`` §4), compiled on the compiled backend (in Python with rows
            computed in Python, a Theorem 3 row, a solver other than ``active_set`` or a
            model other than ``MujocoRobotModel``); ``backend`` None is
            ``$SAFE_INVARIANCE_BACKEND``, else ``"compiled"`` (``"numpy"`` with a warning
            when numba is missing).
    """

    def __init__(
        self,
        model: RobotModel,
        constraints: Sequence[Constraint],
        *,
        tau_min: ArrayLike,
        tau_max: ArrayLike,
        dt: float | None = None,
        lyapunov: LyapunovRow | None = None,
        settings: ShieldSettings | Mapping[str, Any] | None = None,
        **overrides: Any,
    ) -> None:
        self.settings = chosen = resolve_settings(settings, overrides)
        plant: Plant = chosen.plant or "continuous"
        dt = _control_period(model, dt, plant)
        self.backend = resolve_backend(chosen.backend)
        self.model = model
        self.constraints = ConstraintSet(constraints)
        if not self.constraints.constraints:
            raise InvalidInputError("constraints: a shield needs at least one constraint")
        self.gamma = self._row_gammas(chosen.gamma)
        self.controller = InvarianceController(
            self.gamma,
            self._relative_degrees(),
            mode=chosen.mode,
            dt=dt,
            solver=chosen.solver,
            tau_min=tau_min,
            tau_max=tau_max,
            drift=chosen.drift,
            plant=plant,
            priority=self.constraints.priorities,
            preference_room=self.constraints.preference_room,
        )
        self.disturbance_bound = chosen.disturbance_bound
        self.lyapunov = lyapunov
        self._last_state: RobotState | None = None
        self.dt = float(dt)
        euler = plant == "semi_implicit_euler" and chosen.mode == "sampled"
        self.exact_chain = euler if chosen.exact_chain is None else chosen.exact_chain
        self.exact_chain_iterations = chosen.exact_chain_iterations
        if self.exact_chain and not euler:
            raise InvalidInputError(
                "exact_chain: the exact discrete chain is that of the sampled law on the "
                f"semi-implicit Euler plant; got mode={chosen.mode!r}, plant={plant!r}"
            )
        tau_reach = np.maximum(
            np.abs(np.asarray(tau_min, dtype=float)), np.abs(np.asarray(tau_max, dtype=float))
        )
        lower, upper = torque_bounds(tau_min, tau_max, len(model.joint_names))
        self.model_error = (
            None
            if chosen.model_error is None
            else ModelErrorBound(model, chosen.model_error, lower, upper)
        )
        self.reference = NumpyBackend(
            model,
            self.constraints,
            self.controller,
            dt=self.dt,
            disturbance_bound=self.disturbance_bound,
            lyapunov=lyapunov,
            euler=euler,
            tau_reach=tau_reach,
            chain_iterations=self.exact_chain_iterations,
            model_error=self.model_error,
        )
        if self.exact_chain and (self.disturbance_bound > 0.0 or self.model_error is not None):
            self.reference.curvature = self._curvature_for_disturbance()
        # with the exact chain, each torque is checked against its own model-error bound
        self.reference.checks_torque_bound = self.exact_chain
        robust = self.backend == "compiled" and self.model_error is not None
        self._compiled = (
            self._compiled_backend(euler, tau_reach)
            if self.backend == "compiled" and not robust
            else None
        )
        self.python_reasons: tuple[str, ...] = (
            self._compiled.python_reasons if self._compiled is not None else ()
        )
        """Why this shield's steps run partly in Python although it was asked for the
        compiled backend (empty: they run compiled; steps may still leave the compiled path
        one by one, ``ShieldStep.python_reason``)."""
        if robust:
            self.python_reasons = ("model_error: the model-error bound ρ runs in Python",)
        if self.backend == "numpy" and requested_backend(chosen.backend) == "compiled":
            self.python_reasons = (
                f"the compiled backend is unavailable: {compiled_unavailable()}",
            )

    def _compiled_backend(self, euler: bool, tau_reach: FloatArray) -> CompiledShield:
        """The compiled backend over the same model, rows and controller, handing what it
        does not take to :attr:`reference`."""
        from safe_invariance_env.shield.compiled.compiled_shield import CompiledShield

        compiled = CompiledShield(
            self.model,
            self.constraints,
            self.controller,
            dt=self.dt,
            lookahead=2.0 * self.dt if euler else 0.0,
            tau_reach=tau_reach,
            disturbance_bound=self.disturbance_bound,
            lyapunov=self.lyapunov,
            reference_step=self.reference.step,
            exact_chain=self.exact_chain,
            chain_iterations=self.exact_chain_iterations,
            chain_step=self.reference.exact_chain_step,
        )
        if compiled.checks_exact_chain:  # a step it hands over is checked on its history
            self.reference.history = compiled
        return compiled

    def _curvature_for_disturbance(self) -> dict[str, PointCurvature]:
        """The points' curvature bounds that the exact chain needs for δ > 0 (P3), after
        checking that every constraint type and the model can bound their curvature."""
        missing = self.constraints.without_disturbance_bounds()
        given = (
            f"disturbance_bound={self.disturbance_bound}"
            if self.disturbance_bound > 0.0
            else "model_error"
        )
        if missing:
            raise InvalidInputError(
                f"{given}: {', '.join(missing)} states no "
                "bound on its rows' curvature (Constraint.disturbance_effect), which the "
                "exact chain needs to keep y ≤ 0 under unmeasured torque (docs/guarantee.md, "
                "P3); use disturbance_bound=0 with it, or state its curvature "
                "(FunctionConstraint(..., curvature=H̄) for rows of relative degree 2)"
            )
        curvature = getattr(self.model, "point_curvature", None)
        if curvature is None:
            raise InvalidInputError(
                f"{given}: the robot model "
                f"{type(self.model).__name__} gives no point curvature bounds "
                "(point_curvature, as MujocoRobotModel's), which the exact chain needs under "
                "unmeasured torque (docs/guarantee.md, P3)"
            )
        bounds: dict[str, PointCurvature] = curvature(self.points)
        return bounds

    def _row_gammas(self, gamma: GammaOverride) -> FloatArray:
        """γ of every stacked row: the override's if it names the row's kind, else its own."""
        constraints = self.constraints.constraints
        if gamma is None:
            overrides: dict[str, float] = {}
        elif isinstance(gamma, Mapping):
            kinds = sorted({c.kind for c in constraints})
            unknown = sorted(set(gamma) - set(kinds))
            if unknown:
                raise InvalidInputError(
                    f"gamma: unknown constraint kind(s) {unknown}; kinds in this shield: {kinds}"
                )
            overrides = {
                kind: require_gamma(value, f"gamma[{kind!r}]") for kind, value in gamma.items()
            }
        else:
            value = require_gamma(gamma, "gamma")
            overrides = {c.kind: value for c in constraints}
        values: list[float] = []
        for constraint in constraints:
            own = overrides.get(constraint.kind)
            values.extend(constraint.row_gammas if own is None else [own] * len(constraint.labels))
        return np.array(values, dtype=float)

    def _relative_degrees(self) -> IntArray:
        return np.concatenate(
            [
                np.full(len(c.labels), c.relative_degree, dtype=np.int64)
                for c in self.constraints.constraints
            ]
        )

    @property
    def points(self) -> tuple[str, ...]:
        """Robot points the constraints need."""
        return self.constraints.points

    def __call__(
        self,
        t: float,
        q: ArrayLike,
        qdot: ArrayLike,
        tau_nominal: ArrayLike,
        tau_external: ArrayLike | None = None,
    ) -> ShieldStep:
        """Corrected torque at time t (s) for the state (q, q̇) and nominal torque (N·m)."""
        state = self.model.evaluate(q, qdot, self.points)
        return self.from_state(state, t, tau_nominal, tau_external)

    def from_state(
        self,
        state: RobotState,
        t: float,
        tau_nominal: ArrayLike,
        tau_external: ArrayLike | None = None,
    ) -> ShieldStep:
        """As :meth:`__call__`, for a state the caller has already evaluated."""
        self._last_state = state
        if self._compiled is not None:
            step = self._compiled.from_state(state, t, tau_nominal, tau_external)
            if self._compiled.checks_exact_chain or not self.exact_chain:
                return step
            reason = step.python_reason
            step = self.reference.exact_chain_step(state, t, tau_external, step)
            step.python_reason = reason or "the exact-chain check runs in Python"
            return step
        step = self.reference.step(state, t, tau_nominal, tau_external)
        return (
            self.reference.exact_chain_step(state, t, tau_external, step)
            if self.exact_chain
            else step
        )

    def last_dynamics(self) -> tuple[FloatArray, FloatArray]:
        """M̃ = M + Δt D (n, n) and the bias n = C q̇ + g − passive forces (n,) of the state
        the latest step was computed for: the model's prediction M̃ q̈ = τ + τ_ext − n (read
        before the next step; the compiled backend's are views of its workspace)."""
        if self._last_state is not None:
            return self._last_state.mass_matrix, self._last_state.bias
        assert self._compiled is not None, "last_dynamics before the first step"
        return self._compiled.dynamics()

    def values_at(self, data: mujoco.MjData) -> FloatArray:
        """y of every row at a live ``data``'s (qpos, qvel) and ``data.time``, forwarded or
        not (the state a physics step ended in); compiled when every row is."""
        if self._compiled is not None and self._compiled.evaluates_states:
            return self._compiled.values_at(data)
        model = self.model
        assert isinstance(model, MujocoRobotModel), "values_at needs a MujocoRobotModel"
        q, qdot = data.qpos[model.qpos_index], data.qvel[model.dof_index]
        state = model.evaluate(q, qdot, self.points)
        return self.constraints.values(state, float(data.time))

    def from_data(
        self,
        data: mujoco.MjData,
        tau_nominal: ArrayLike,
        tau_external: ArrayLike | None = None,
    ) -> ShieldStep:
        """As :meth:`__call__`, for a live ``MjData`` of the model's MjModel after ``mj_step1``
        (or ``mj_forward``) at time ``data.time``: the 1 kHz path of a simulation. Needs a
        ``MujocoRobotModel``; the compiled backend reads MuJoCo from compiled code.
        """
        if self._compiled is not None and (
            not self.exact_chain or self._compiled.checks_exact_chain
        ):
            self._last_state = None
            return self._compiled.from_data(data, tau_nominal, tau_external)
        state = self.model.evaluate_data(data, self.points)  # type: ignore[attr-defined]
        return self.from_state(state, float(data.time), tau_nominal, tau_external)
