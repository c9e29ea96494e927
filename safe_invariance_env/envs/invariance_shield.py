"""``InvarianceShield``: a Gymnasium wrapper that corrects the nominal torque at every physics step.

The shield is a :class:`~safe_invariance_env.envs.stepping.TorqueFilter`: installed into
the env, it runs between ``mj_step1`` and ``mj_step2`` of every physics step
(:func:`~safe_invariance_env.envs.stepping.physics_step`). On
``SafeInvariance/PandaHuman-v0`` it takes everything from the env: robot model, human
spheres (c, ċ, c̈), joint and velocity limits, the table, torque limits and the measured
push torque::

    env = InvarianceShield(gym.make("SafeInvariance/PandaHuman-v0"))

There, on the compiled backend with only compiled constraints whose spheres are the env's
human, the shield also hands the env its part of the compiled env step (a
:class:`~safe_invariance_env.envs.stepping.ShieldLoop`): all physics steps of an env step
then run in one compiled call, with the same torques and telemetry as the filter gives
(see ``PandaHumanEnv._step_mujoco_simulation``).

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
the rows given up — in the fallback's plan, which holds joints at their stops when the
constraints know them, ``docs/guarantee.md`` §5; MuJoCo forces it does not model can still
make the arm differ), ``preference_steps`` and ``preferences_relaxed`` (physics steps
whose fallback relaxed preference rows to the guarantee behind them — feasible if that was
all it gave up — and those rows' labels), ``solve_time_us`` (mean shield time per physics
step), ``tau_nominal`` and ``tau_applied`` (unless the env reports its own).

Premises of the guarantee, checked at every physics step
(:mod:`~safe_invariance_env.envs.premises`, ``docs/guarantee.md``): ``premise_ok`` (False
if any premise broke during the env step), ``premise_broken`` (sorted reasons from
:data:`~safe_invariance_env.envs.premises.PREMISE_REASONS`) and
``first_premise_break_substep`` (index of the first physics step with a break, −1 if none;
the same convention as the env's ``first_violation_substep``, so a violation at an index
below it had no earlier premise break).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from gymnasium.error import ClosedEnvironmentError
from gymnasium.wrappers import OrderEnforcing
from numpy.typing import ArrayLike

from safe_invariance_env.constraints.base import EXTRA_ROW_PRIORITY, PRIORITY_LEVELS, Constraint
from safe_invariance_env.core.invariance import Mode, Plant
from safe_invariance_env.core.solvers import DEFAULT_SOLVER
from safe_invariance_env.core.validation import require_real, require_vector
from safe_invariance_env.envs.acceleration import loaded_kernels
from safe_invariance_env.envs.panda_human import PandaHumanEnv
from safe_invariance_env.envs.premises import ModelWatch, PremiseMonitor
from safe_invariance_env.envs.stepping import (
    PHYSICS_STEP_PLANT,
    JointMotors,
    checked_torque,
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

#: ``on_infeasible(t, step, tau_external)``: time (s), the infeasible ShieldStep, the
#: measured external joint torque (N·m) or None.
InfeasibleObserver = Callable[[float, ShieldStep, FloatArray | None], None]


class ClosedShieldError(SafeInvarianceError, ClosedEnvironmentError):
    """A closed :class:`InvarianceShield` was asked to step or reset."""


def _refuse_above_the_motors(
    tau_max: FloatArray, motor_limits: FloatArray, joint_names: Sequence[str]
) -> None:
    """P4 is checked against the shield's box, so the box must be one the motors apply:
    MuJoCo clamps ctrl (ctrlrange), the actuator force (forcerange) and the joint torque
    (actuatorfrcrange), and a torque above those would be cut after the shield checked it."""
    above = np.flatnonzero(tau_max > motor_limits)
    if above.size:
        names = [joint_names[j] for j in above]
        raise InvalidInputError(
            f"torque_limits: expected at most the motors' limits {motor_limits[above].tolist()} "
            f"N·m on {names} (MuJoCo clamps ctrlrange, forcerange and actuatorfrcrange, so "
            f"the shield would plan torques that are not applied), got {tau_max[above].tolist()}"
        )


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
        torque_limits: symmetric torque bounds (N·m, finite, > 0, at most the motors'
            limits); default: the motors' limits (|gear| · ctrlrange, |gear| · forcerange,
            the joint's actuatorfrcrange, the smallest), which must then be finite.
        lyapunov: Theorem 3 row from a nominal controller with a Lyapunov function.
        model: robot model for generic MuJoCo envs (PandaHuman supplies its own).
        plant: the discretisation the shield assumes; default ``"semi_implicit_euler"``,
            the one every shielded physics step integrates with.
        exact_chain: check every τ_c against the exact one-step chain of each row and
            re-solve if needed (default None: on for the sampled law, off for the paper's;
            ``docs/guarantee.md`` §4; one forward kinematics at the predicted next state per
            check, compiled on the compiled backend, in PandaHuman-v0's compiled env step
            too). Off, the shield runs outside the guarantee and warns once at wrap time.
        backend: ``"compiled"`` (numba kernels, the default) or ``"numpy"`` (the
            reference); None: ``$SAFE_INVARIANCE_BACKEND``, else ``"compiled"``.
        on_infeasible: called as ``on_infeasible(t, step, tau_external)`` at every physics
            step whose torque problem had no solution (or whose exact-chain check did not
            settle), with the time (s), the :class:`ShieldStep` (rows, bounds, the fallback's
            τ) and the measured external torque (N·m, or None), before the step is applied
            and on both physics loops; for analysis (``python -m
            safe_invariance_env.census``). Settable as the attribute of the same name.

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
        exact_chain: bool | None = None,
        backend: str | None = None,
        on_infeasible: InfeasibleObserver | None = None,
    ) -> None:
        super().__init__(env)
        if on_infeasible is not None and not callable(on_infeasible):
            raise InvalidTypeError(
                f"on_infeasible: expected None or a callable (t, step, tau_external), "
                f"got {on_infeasible!r}"
            )
        self.on_infeasible = on_infeasible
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
                "torque_limits" if torque_limits is not None else "torque_limits (from the motors)",
                len(model.joint_names),
                low=0.0,
                low_open=True,
                unit="N·m",
            )
            _refuse_above_the_motors(tau_max, limits, model.joint_names)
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
        self._loop = _CompiledShieldLoop.of(self, base)
        self._reset_telemetry()
        # P0 is checked at the first step after wrapping (the env may have been reset or run
        # before, under another filter) and at the first step after every reset().
        self._episode_begins = True
        self._state_left: tuple[bytes, bytes, float] | None = None
        self._model_watch = ModelWatch(base.model)
        self._model_change_told = False
        if not self.shield.exact_chain:
            warnings.warn(
                f"InvarianceShield: exact_chain is off (mode={mode!r}, exact_chain="
                f"{exact_chain!r}, plant={plant!r}); the guarantee covers only torques checked "
                "against the exact chain (docs/guarantee.md §4), and no premise monitor "
                "reports what the approximation misses",
                stacklevel=2,
            )
        motors = install_torque_filter(base, self._filter, model.joint_names)
        if self._loop is not None:
            self._loop.motors = motors
            base.shield_loop = self._loop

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
        if step.preferences_relaxed.size:
            self._record_preferences(step.preferences_relaxed)
        self._time += step.solve_time
        if step.active_rows.size:
            self._binding.update(step.active_rows.tolist())
        self._tau_nominal, self._tau = step.tau_nominal, step.tau
        self._last_step = step

    def _record_given_up(self, unmet_rows: IntArray) -> None:
        """The rows a prioritised fallback gave up, and the most important level among them."""
        rows = unmet_rows[unmet_rows >= 0]
        self._given_up.update(rows.tolist())
        level = EXTRA_ROW_PRIORITY if rows.size < unmet_rows.size else len(PRIORITY_LEVELS) + 1
        if rows.size:
            level = min(level, int(self.shield.constraints.priorities[rows].min()))
        self._first_given_up_level = min(self._first_given_up_level, level)

    def _record_preferences(self, rows: IntArray) -> None:
        """A step whose fallback relaxed the preference rows ``rows``."""
        self._preference_steps += 1
        self._preferences.update(rows.tolist())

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

    def _record_breaks_of_last_step(self, data: mujoco.MjData) -> None:
        """What only the state after a physics step tells of it: constraint forces during it
        (P2), and whether the sphere centres it was checked with (P5′) came true."""
        last = self._steps - 1
        if self.premises.contact_in_last_step(data):
            self._record_breaks(last, ("contact",))
        if self.premises.predicted and self.premises.prediction_broken(float(data.time)):
            self._record_breaks(last, ("human_prediction",))

    def _filter(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        tau_nominal: FloatArray,
        tau_external: FloatArray | None,
    ) -> FloatArray:
        """The shield's torque τ_c (N·m) for the state after ``mj_step1`` (a TorqueFilter)."""
        if self._steps:
            self._record_breaks_of_last_step(data)
        step = self.shield.from_data(data, tau_nominal, tau_external)
        self._record(step)
        if not step.feasible and self.on_infeasible is not None:
            self.on_infeasible(float(data.time), step, tau_external)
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
        self._preference_steps = 0
        self._preferences: set[int] = set()
        self._first_given_up_level = len(PRIORITY_LEVELS) + 1
        n = len(self.model.joint_names)
        self._tau_nominal = self._tau = np.zeros(n)
        self._last_step: ShieldStep | None = None
        if self._loop is not None:
            self._loop.ran = False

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
        self._episode_begins = True
        self._state_left = None
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        self._refuse_if_closed("step")
        self._reset_telemetry()
        starts = self._episode_begins or self._state_was_set()
        start_outside = starts and self._reset_done() and self._starts_outside()
        start_reason = "initial_state" if self._episode_begins else "state_set"
        self._episode_begins = False
        model_changed = self._model_watch.changed()
        if model_changed and not self._model_change_told:
            self._model_change_told = True
            warnings.warn(
                f"InvarianceShield: {', '.join(model_changed)} of the model changed after the "
                "shield was built on it; its plant, motors and torque box are the old ones, so "
                "every env step now reports premise 'model_changed'. Wrap the env anew after "
                "changing these fields.",
                stacklevel=2,
            )
        observation, reward, terminated, truncated, info = self.env.step(action)
        self._state_left = self._simulation_state()
        if self._loop is not None and self._loop.ran:
            self._take_loop_telemetry(self._loop)
        elif self._steps:
            self._record_breaks_of_last_step(self._base.data)
        if start_outside:
            self._broken.add(start_reason)
            self._first_break = 0
        if model_changed:
            self._broken.add("model_changed")
            self._first_break = 0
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
            "preference_steps": self._preference_steps,
            "preferences_relaxed": sorted(labels[i] for i in self._preferences),
            "solve_time_us": 1e6 * self._time / max(self._steps, 1),
            "tau_nominal": self._tau_nominal,
            "premise_ok": not self._broken,
            "premise_broken": sorted(self._broken),
            "first_premise_break_substep": self._first_break,
        }
        info.setdefault("tau_applied", self._tau)
        return observation, reward, terminated, truncated, info

    @property
    def last_step(self) -> ShieldStep | None:
        """The ShieldStep of the latest physics step (None before the first). After a
        compiled env step it is built on first read, from the shield's buffers, which hold
        that physics step until the shield runs again."""
        if self._last_step is None and self._loop is not None and self._loop.ran:
            self._last_step = self._loop.last_step()
        return self._last_step

    def _reset_done(self) -> bool:
        """False if the env below will refuse ``step()`` for want of a reset (gymnasium's
        OrderEnforcing, PandaHuman-v0's own check): its error then answers, not P0's."""
        env: gym.Env = self.env
        while isinstance(env, gym.Wrapper):
            if isinstance(env, OrderEnforcing) and not env.has_reset:
                return False
            env = env.env
        return not (isinstance(self._base, PandaHumanEnv) and self._base.human is None)

    def _simulation_state(self) -> tuple[bytes, bytes, float]:
        """(qpos, qvel, time) of the env's MjData, bit for bit."""
        data = self._base.data
        return data.qpos.tobytes(), data.qvel.tobytes(), data.time

    def _state_was_set(self) -> bool:
        """Whether someone other than the physics step changed qpos, qvel or the time since
        the previous env step (a user's domain randomisation, ``set_state``, a reset that
        bypassed the shield): a new start of the induction, where P0 is checked again."""
        left = self._state_left
        return left is not None and left != self._simulation_state()

    def _starts_outside(self) -> bool:
        """P0: whether some row has Φ > 0 — a preference row: Φ above its room — at the
        state the first physics step after wrapping or after ``reset`` starts from (with
        anything a caller set since; τ plays no part in Φ)."""
        base = self._base
        mujoco.mj_forward(base.model, base.data)
        start = self.shield.from_data(base.data, np.zeros(len(self.model.joint_names)))
        room = self.shield.constraints.preference_room
        if room is None:
            return start.phi_max > 0.0
        return bool((start.phi - room > 0.0).any())  # degree 1 where room > 0: Φ = y

    def _take_loop_telemetry(self, loop: _CompiledShieldLoop) -> None:
        """What :meth:`_record` and :meth:`_record_breaks` would have kept, from the
        compiled env step's telemetry."""
        k, (ints, reals) = loop.kernels, (loop.ints.tolist(), loop.reals.tolist())
        self._steps, self._active = ints[k.SI_STEPS], ints[k.SI_ACTIVE]
        self._infeasible, self._first_infeasible = (
            ints[k.SI_INFEASIBLE],
            ints[k.SI_FIRST_INFEASIBLE],
        )
        self._feasible = self._infeasible == 0
        self._correction, self._phi_max = reals[k.SR_CORRECTION], reals[k.SR_PHI_MAX]
        self._time = reals[k.SR_SOLVE_TIME]
        self._binding = set(np.flatnonzero(loop.binding_mask).tolist())
        bits = ints[k.SI_BROKEN]
        self._broken = {reason for bit, reason in loop.breaks if bits & bit} if bits else set()
        self._first_break = ints[k.SI_FIRST_BREAK]
        compiled = loop.compiled
        self._tau_nominal, self._tau = compiled._tau_no.copy(), compiled._tau.copy()

    def close(self) -> None:
        """Remove the torque filter from the env, then close the env; idempotent."""
        if not self._closed:
            if getattr(self._base, "shield_loop", None) is self._loop:
                self._base.shield_loop = None
            remove_torque_filter(self._base, self._filter)
            self._closed = True
        super().close()


class _CompiledShieldLoop:
    """The shield's part of PandaHuman-v0's compiled env step (a
    :class:`~safe_invariance_env.envs.stepping.ShieldLoop`): the compiled shield's
    workspace, the premise monitor's state and the telemetry the loop accumulates for
    :meth:`InvarianceShield.step`."""

    def __init__(self, wrapper: InvarianceShield, base: PandaHumanEnv, kernels: ModuleType) -> None:
        compiled, premises = wrapper.shield._compiled, wrapper.premises
        assert compiled is not None
        k = kernels
        self.compiled, self.torque_filter = compiled, wrapper._filter
        self.wrapper = wrapper
        self.motors: JointMotors = base.joint_motors
        nv = base.model.nv
        self.ints = np.zeros(k.SHIELD_INTS, dtype=np.int64)
        self.reals = np.zeros(k.SHIELD_REALS)
        # The telemetry an env step starts from, copied in by ``begin``.
        self._ints_start, self._reals_start = self.ints.copy(), self.reals.copy()
        self._ints_start[k.SI_FIRST_INFEASIBLE] = self._ints_start[k.SI_FIRST_BREAK] = -1
        self._ints_start[k.SI_CLOCK] = time.CLOCK_MONOTONIC
        self._reals_start[k.SR_PHI_MAX] = -np.inf
        self._reals_start[k.SR_DISTURBANCE] = premises.disturbance_bound
        self.binding_mask = np.zeros(compiled.ws.rows, dtype=np.int64)
        spheres = np.array([span.start for _, span, _ in compiled._sphere_blocks], dtype=np.int64)
        self.arrays = (
            compiled.spec, compiled.consts, compiled.work, compiled.iwork, spheres,
            self.binding_mask, premises.dofs.astype(np.int64), premises.bounds,
            premises.previous_time, premises.previous, np.zeros(2, dtype=np.int64),
            np.zeros((3, nv)), np.zeros((3, nv)), self.ints, self.reals,
        )  # fmt: skip
        self.breaks = (
            (k.BREAK_CONTACT, "contact"),
            (k.BREAK_EXTERNAL_TORQUE, "external_torque"),
            (k.BREAK_HUMAN_ACCELERATION, "human_acceleration"),
            (k.BREAK_INFEASIBLE, "infeasible"),
            (k.BREAK_HUMAN_IN_CYLINDER, "human_in_cylinder"),
        )
        self.ran = False
        self._fallback: tuple[int, ShieldStep] | None = None
        self._human_next = np.zeros((3, len(base.human_radii), 3))
        self._no_chain = k.no_chain_arrays(len(base.human_radii))

    @property
    def kernels(self) -> ModuleType:
        """``envs.kernels`` (looked up, not kept: a module cannot be copied or pickled)."""
        kernels = loaded_kernels()
        assert kernels is not None
        return kernels

    @classmethod
    def of(cls, wrapper: InvarianceShield, base: gym.Env) -> _CompiledShieldLoop | None:
        """The loop part for ``wrapper`` on ``base``, or None if its physics steps must run
        in Python: not PandaHuman-v0, the numpy backend, rows computed in Python
        (``FunctionConstraint``) or a Theorem 3 row, ``exact_chain`` where the compiled
        backend checks it in Python (or with a Δt not the env's, or a model with
        ``live_data``), spheres (shielded or monitored) that are not the env's human, or no
        POSIX clock for the solve time."""
        kernels = loaded_kernels()
        compiled = wrapper.shield._compiled
        if (
            kernels is None
            or not isinstance(base, PandaHumanEnv)
            or not base._compiled
            or compiled is None
            or not compiled._one_call
            or compiled._mujoco is None
            or compiled._mujoco.model is not base.model
            or not hasattr(time, "clock_gettime")
        ):
            return None
        if wrapper.shield.exact_chain and not (
            compiled.checks_exact_chain
            and compiled._dt == base.model.opt.timestep
            and compiled._mujoco.live_data is None
        ):
            return None
        human = (len(base.human_radii), 3)
        shielded = all(
            c.centers == base.human_state and shape == human
            for c, _, shape in compiled._sphere_blocks
        )
        monitored = all(
            c.centers == base.human_state and c.radii.shape == human[:1]
            for c in wrapper.premises.spheres
        )
        return cls(wrapper, base, kernels) if shielded and monitored else None

    def begin(self) -> tuple[np.ndarray, ...]:
        """The arrays for ``env_substeps``, telemetry zeroed (an env step starts)."""
        self.ints[:] = self._ints_start
        self.reals[:] = self._reals_start
        self.binding_mask[:] = 0
        self._fallback = None
        self.ran = True
        compiled = self.compiled
        if not compiled.checks_exact_chain:
            return self.arrays + self._no_chain
        handles, scratch = compiled.chain_scratch()  # made again for a copied shield
        return (*self.arrays, handles, *scratch, self._human_next)

    def fallback(self, substep: int, t: float) -> None:
        """The shield step the kernel left to Python (``CompiledShield._finish``: slack-QP
        fallback, a Python solver or the reference), written back where the loop reads
        τ_c, ‖τ_c − τ_no‖, max Φ, the binding rows and the feasibility."""
        k, compiled = self.kernels, self.compiled
        status = int(self.ints[k.SI_STATUS])
        start = time.perf_counter()
        step = compiled._finish(
            status, None, t, compiled._tau_no.copy(), compiled._tau_ext.copy(), None, start
        )
        compiled._tau[:] = checked_torque(step.tau, self.motors)
        compiled._telemetry[:] = (step.correction_norm, step.phi_max)
        rows = step.active_rows
        compiled._active_rows[: rows.size] = rows
        compiled._status[4] = rows.size
        self.ints[k.SI_FEASIBLE] = step.feasible
        if not step.feasible:
            self.wrapper._record_given_up(step.control.solution.unmet_rows)
            if self.wrapper.on_infeasible is not None:
                self.wrapper.on_infeasible(t, step, compiled._tau_ext.copy())
        if step.preferences_relaxed.size:
            self.wrapper._record_preferences(step.preferences_relaxed)
        elapsed = time.clock_gettime(time.CLOCK_MONOTONIC) - self.reals[k.SR_STEP_START]
        self.reals[k.SR_SOLVE_TIME] += elapsed
        self.reals[k.SR_LAST_TIME] = elapsed
        self._fallback = (substep, step)

    def last_step(self) -> ShieldStep:
        """The ShieldStep of the env step's last physics step."""
        k, compiled = self.kernels, self.compiled
        frames = int(self.ints[k.SI_STEPS])
        if self._fallback is not None and self._fallback[0] == frames - 1:
            return self._fallback[1]
        status = int(self.ints[k.SI_STATUS])
        tau_no, tau_ext = compiled._tau_no.copy(), compiled._tau_ext.copy()
        step = compiled._finish(status, None, np.nan, tau_no, tau_ext, None, 0.0)
        step.solve_time = float(self.reals[k.SR_LAST_TIME])
        return step
