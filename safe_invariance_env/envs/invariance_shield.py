"""``InvarianceShield``: a Gymnasium wrapper that corrects the nominal torque at every physics step.

The shield is a :class:`~safe_invariance_env.envs.stepping.TorqueFilter`: installed into
the env, it runs between ``mj_step1`` and ``mj_step2`` of every physics step
(:func:`~safe_invariance_env.envs.stepping.physics_step`). On
``SafeInvariance/PandaHuman-v0`` it takes everything from the env: robot model, human
spheres (c, ċ, c̈), joint and velocity limits, the table, torque limits and the measured
push torque::

    env = InvarianceShield(gym.make("SafeInvariance/PandaHuman-v0"))

Any other Gymnasium ``MujocoEnv`` whose actions drive joint motors gets the same stepping
(then ``mj_rnePostConstraint`` per env step, as Gymnasium does). Give it the joints and
constraints::

    base = gym.make("Pusher-v5")
    model = MujocoRobotModel(base.unwrapped.model, joints=PUSHER_ARM_JOINTS)
    env = InvarianceShield(base, model=model, constraints=[...])

The agent keeps seeing and learning from its own (nominal) action — the question of SB3
issue #607 is settled this way: the executed torque is reported in ``info`` (``tau_applied``,
``tau_nominal``, ``correction_norm``), never substituted for the action.

Telemetry added to ``info`` for the env step (over its physics steps): ``shield_active``
(fraction of physics steps with a correction), ``correction_norm`` (largest ‖τ_c − τ_no‖),
``phi_max`` (largest Φ), ``active_rows`` (labels of rows binding at any physics step),
``feasible`` (False if any physics step needed the slack fallback), ``infeasible_steps``
(how many physics steps did), ``first_infeasible_substep`` (index of the first, −1 if
none), ``fallback_level`` and ``rows_given_up`` (what the prioritised fallback of those
steps kept: the least important level of
:data:`~safe_invariance_env.constraints.base.PRIORITY_LEVELS` — ``"keep_out"``,
``"workspace"``, ``"joint_position"``, ``"speed"`` — whose rows all held at every one of
them, ``"none"`` if a keep-out row was given up, None without a fallback; and the labels of
the rows given up), ``solve_time_us`` (mean shield time per physics step), ``tau_nominal``
and ``tau_applied`` (unless the env reports its own).

Premises of the guarantee, checked at every physics step
(:mod:`~safe_invariance_env.envs.premises`, ``docs/guarantee.md``): ``premise_ok`` (False
if any premise broke during the env step), ``premise_broken`` (sorted reasons from
:data:`~safe_invariance_env.envs.premises.PREMISE_REASONS`) and
``first_premise_break_substep`` (index of the first physics step with a break, −1 if none;
the same convention as the env's ``first_violation_substep``, so a violation at an index
below it had no earlier premise break).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from gymnasium.error import ClosedEnvironmentError
from numpy.typing import ArrayLike

from safe_invariance_env.constraints.base import EXTRA_ROW_PRIORITY, PRIORITY_LEVELS, Constraint
from safe_invariance_env.core.invariance import Mode, Plant
from safe_invariance_env.core.solvers import DEFAULT_SOLVER
from safe_invariance_env.core.validation import require_real, require_vector
from safe_invariance_env.envs.panda_human import PandaHumanEnv
from safe_invariance_env.envs.premises import PremiseMonitor
from safe_invariance_env.envs.stepping import (
    PHYSICS_STEP_PLANT,
    JointMotors,
    env_name,
    install_torque_filter,
    refuse_filtered,
    remove_torque_filter,
    use_euler,
)
from safe_invariance_env.errors import InvalidInputError, InvalidTypeError, SafeInvarianceError
from safe_invariance_env.robots.mujoco_model import MujocoRobotModel
from safe_invariance_env.shield.torque_shield import (
    GammaOverride,
    LyapunovRow,
    ShieldStep,
    TorqueShield,
)
from safe_invariance_env.type_aliases import FloatArray, IntArray


class ClosedShieldError(SafeInvarianceError, ClosedEnvironmentError):
    """A closed :class:`InvarianceShield` was asked to step or reset."""


class InvarianceShield(gym.Wrapper):
    """Wrap a torque-controlled MuJoCo env so that every physics step is shielded.

    Args:
        env: ``SafeInvariance/PandaHuman-v0`` (all defaults from the env) or a Gymnasium
            ``MujocoEnv`` whose actuators are motors on the joints of ``model``.
        constraints: replaces the env's default constraints.
        extra_constraints: added to the defaults (e.g. your own FunctionConstraint).
        gamma: override of the constraints' own γ: one γ < 0 for all rows, or a mapping
            constraint kind → γ (numpy scalars accepted).
        mode: ``"sampled"`` (default) or ``"paper"``.
        solver: torque-problem solver name.
        margin: m added to every human sphere radius and to the table height (the true
            constraints in ``info`` stay without margin).
        disturbance_bound: bound δ on unmeasured external joint torque (N·m).
        drift: bound ρ on the pseudo inputs' change within a physics step.
        torque_limits: symmetric torque bounds (N·m, finite, > 0); default: the env's
            actuator limits (|gear| · ctrlrange), which must then be finite.
        lyapunov: Theorem 3 row from a nominal controller with a Lyapunov function.
        model: robot model for generic MuJoCo envs (PandaHuman supplies its own).
        plant: the discretisation the shield assumes; default ``"semi_implicit_euler"``,
            the one every shielded physics step integrates with.
        exact_chain: check every τ_c against the exact one-step chain of each row and
            re-solve if needed (``docs/guarantee.md`` §4; one extra model evaluation per
            physics step, in Python).
        backend: ``"compiled"`` (numba kernels, the default) or ``"numpy"`` (the
            reference); None: ``$SAFE_INVARIANCE_BACKEND``, else ``"compiled"``.

    A model whose integrator is not Euler (RK4, implicit, implicitfast) is switched to
    ``mjINT_EULER`` at wrap time, with a warning: ``mj_step2`` integrates RK4 with Euler,
    and its ``mj_implicit`` treats more velocity terms implicitly than the Euler plant
    (M + Δt D) the robot model predicts (see
    :func:`~safe_invariance_env.envs.stepping.use_euler`). A ``model`` built on the env's
    MjModel before the switch is rebuilt (same joints and live data) so that it predicts
    Euler's implicit joint damping.

    One shield per env: wrapping an env that already has a shield (or another torque
    filter) is refused. ``close()`` removes the filter, so the base env steps unshielded
    again; a closed shield refuses ``step`` and ``reset``.
    """

    def __init__(
        self,
        env: gym.Env,
        *,
        constraints: Sequence[Constraint] | None = None,
        extra_constraints: Sequence[Constraint] = (),
        gamma: GammaOverride = None,
        mode: Mode = "sampled",
        solver: str = DEFAULT_SOLVER,
        margin: float = 1e-3,
        disturbance_bound: float = 0.0,
        drift: float = 0.0,
        torque_limits: ArrayLike | None = None,
        lyapunov: LyapunovRow | None = None,
        model: MujocoRobotModel | None = None,
        plant: Plant | None = None,
        exact_chain: bool = False,
        backend: str | None = None,
    ) -> None:
        super().__init__(env)
        base = env.unwrapped
        if not isinstance(base, MujocoEnv):
            raise InvalidTypeError(
                f"InvarianceShield needs a Gymnasium MujocoEnv with torque actuators, "
                f"got {type(base).__name__}"
            )
        margin = require_real(margin, "margin", low=0.0, what="a distance", unit="m")
        panda = isinstance(base, PandaHumanEnv)
        if not panda and (model is None or constraints is None):
            raise InvalidInputError(
                f"{type(base).__name__}: pass model=MujocoRobotModel(...) and constraints=[...]"
                " (only PandaHuman-v0 supplies its own)"
            )
        refuse_filtered(base)
        self._base = base
        self._closed = False
        integrator = base.model.opt.integrator
        try:
            switched = use_euler(base.model, env_name(base))
            if panda:
                model = model or base.robot_model()
                defaults = base.shield_constraints(margin)
            else:
                defaults = []
            if switched and model.model is base.model:
                model = MujocoRobotModel(base.model, joints=model.joint_names, data=model.live_data)
            chosen = list(constraints if constraints is not None else defaults) + list(
                extra_constraints
            )
            limits = JointMotors.of(base.model, model.joint_names).torque_limits
            tau_max = require_vector(
                limits if torque_limits is None else torque_limits,
                "torque_limits" if torque_limits is not None else "torque_limits (from ctrlrange)",
                len(model.joint_names),
                low=0.0,
                low_open=True,
                unit="N·m",
            )
            self.model = model
            self.shield = TorqueShield(
                model,
                chosen,
                tau_min=-tau_max,
                tau_max=tau_max,
                gamma=gamma,
                mode=mode,
                dt=float(base.model.opt.timestep),
                solver=solver,
                disturbance_bound=disturbance_bound,
                drift=drift,
                lyapunov=lyapunov,
                plant=plant or PHYSICS_STEP_PLANT,
                exact_chain=exact_chain,
                backend=backend,
            )
            self.premises = PremiseMonitor(
                base.model, model.dof_index, chosen, self.shield.disturbance_bound
            )
        except SafeInvarianceError:  # a refused wrap leaves the env's integrator as it was
            base.model.opt.integrator = integrator
            raise
        self._reset_telemetry()
        self._episode_start = True
        install_torque_filter(base, self._filter, model.joint_names)

    # -- the hot path ----------------------------------------------------------------------

    def _record(self, step: ShieldStep) -> None:
        correction = step.correction_norm
        self._steps += 1
        self._active += correction > 1e-9
        self._correction = max(self._correction, correction)
        self._phi_max = max(self._phi_max, step.phi_max)
        self._feasible &= step.feasible
        if not step.feasible:
            if not self._infeasible:
                self._first_infeasible = self._steps - 1
            self._infeasible += 1
            self._record_given_up(step.control.solution.unmet_rows)
        self._time += step.solve_time
        if step.active_rows.size:
            self._binding.update(step.active_rows.tolist())
        self._tau_nominal, self._tau = step.tau_nominal, step.tau
        self.last_step = step

    def _record_given_up(self, unmet_rows: IntArray) -> None:
        """The rows a prioritised fallback gave up, and the most important level among them."""
        rows = unmet_rows[unmet_rows >= 0]
        self._given_up.update(rows.tolist())
        level = EXTRA_ROW_PRIORITY if rows.size < unmet_rows.size else len(PRIORITY_LEVELS) + 1
        if rows.size:
            level = min(level, int(self.shield.constraints.priorities[rows].min()))
        self._first_given_up_level = min(self._first_given_up_level, level)

    def _fallback_level(self) -> str | None:
        """The least important level every fallback of the env step kept entirely."""
        if not self._infeasible:
            return None
        held = min(self._first_given_up_level, len(PRIORITY_LEVELS))
        return PRIORITY_LEVELS[held - 1] if held else "none"

    def _record_breaks(self, substep: int, reasons: Sequence[str]) -> None:
        if reasons:
            self._broken.update(reasons)
            if self._first_break < 0:
                self._first_break = substep

    def _filter(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        tau_nominal: FloatArray,
        tau_external: FloatArray | None,
    ) -> FloatArray:
        """The shield's torque τ_c (N·m) for the state after ``mj_step1`` (a TorqueFilter)."""
        if self._steps and self.premises.contact_in_last_step(data):
            self._record_breaks(self._steps - 1, ("contact",))
        step = self.shield.from_data(data, tau_nominal, tau_external)
        self._record(step)
        if self._episode_start:  # the invariance argument starts from Φ ≤ 0 (P0)
            self._episode_start = False
            if step.phi_max > 0.0:
                self._record_breaks(0, ("initial_state",))
        self._record_breaks(
            self._steps - 1, self.premises.before_step(data, step.feasible, tau_external)
        )
        return step.tau

    # -- gym API --------------------------------------------------------------------------

    def _reset_telemetry(self) -> None:
        self._steps = self._active = self._infeasible = 0
        self._first_infeasible = -1
        self._correction, self._phi_max, self._time = 0.0, -np.inf, 0.0
        self._feasible = True
        self._broken: set[str] = set()
        self._first_break = -1
        self._binding: set[int] = set()
        self._given_up: set[int] = set()
        self._first_given_up_level = len(PRIORITY_LEVELS) + 1
        n = len(self.model.joint_names)
        self._tau_nominal = self._tau = np.zeros(n)
        self.last_step: ShieldStep | None = None

    def _refuse_if_closed(self, call: str) -> None:
        if self._closed:
            raise ClosedShieldError(
                f"InvarianceShield.{call}(): the shield is closed and no longer filters the "
                "torque, so the env would run unshielded; wrap the env in a new InvarianceShield"
            )

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._refuse_if_closed("reset")
        self._reset_telemetry()
        self.premises.reset()
        self._episode_start = True
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        self._refuse_if_closed("step")
        self._reset_telemetry()
        observation, reward, terminated, truncated, info = self.env.step(action)
        if self._steps and self.premises.contact_in_last_step(self._base.data):
            self._record_breaks(self._steps - 1, ("contact",))
        labels = self.shield.constraints.labels
        info = {
            **info,
            "shield_active": self._active / max(self._steps, 1),
            "correction_norm": self._correction,
            "phi_max": self._phi_max,
            "active_rows": sorted(labels[i] for i in self._binding if i >= 0),
            "feasible": self._feasible,
            "infeasible_steps": self._infeasible,
            "first_infeasible_substep": self._first_infeasible,
            "fallback_level": self._fallback_level(),
            "rows_given_up": sorted(labels[i] for i in self._given_up),
            "solve_time_us": 1e6 * self._time / max(self._steps, 1),
            "tau_nominal": self._tau_nominal,
            "premise_ok": not self._broken,
            "premise_broken": sorted(self._broken),
            "first_premise_break_substep": self._first_break,
        }
        info.setdefault("tau_applied", self._tau)
        return observation, reward, terminated, truncated, info

    def close(self) -> None:
        """Remove the torque filter from the env, then close the env; idempotent."""
        if not self._closed:
            remove_torque_filter(self._base, self._filter)
            self._closed = True
        super().close()
