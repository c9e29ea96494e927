"""``InvarianceShield``: a Gymnasium wrapper that corrects the nominal torque at every physics step.

The shield is a :class:`~safe_invariance_env.wrappers.stepping.TorqueFilter`: installed into
the env, it runs between ``mj_step1`` and ``mj_step2`` of every physics step
(:func:`~safe_invariance_env.wrappers.stepping.physics_step`). On
``SafeInvariance/PandaHuman-v0`` it takes everything from the env: robot model, human
spheres (c, ċ, c̈), joint and velocity limits, the table, torque limits and the measured
push torque::

    env = InvarianceShield(gym.make("SafeInvariance/PandaHuman-v0"))

There, on the compiled backend with only compiled constraints whose spheres are the env's
human, the shield also hands the env its part of the compiled env step (a
:class:`~safe_invariance_env.wrappers.stepping.ShieldLoop`): all physics steps of an env step
then run in one compiled call, with the same torques and telemetry as the filter gives
(see ``Shieldable.compiled_step_for``). A ``MujocoArm`` (below) gets one too when its
spheres move on compiled motions (``constraints.motions``) and the integrator is Euler.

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
step, with ``timing`` on; the run's p50 / p99 / max are :attr:`InvarianceShield.latency`),
``tau_nominal`` (the torque the shield was given, in place of an env's own) and
``tau_applied`` (unless the env reports its own).

Premises of the guarantee, checked at every physics step
(:mod:`~safe_invariance_env.wrappers.premises`, ``docs/guarantee.md``): ``premise_ok`` (False
if any premise broke during the env step), ``premise_broken`` (sorted reasons from
:data:`~safe_invariance_env.wrappers.premises.PREMISE_REASONS`) and
``first_premise_break_substep`` (index of the first physics step with a break, −1 if none;
the same convention as the env's ``first_violation_substep``, so a violation at an index
below it had no earlier premise break).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from gymnasium.wrappers import OrderEnforcing

from safe_invariance_env.constraints.base import Constraint
from safe_invariance_env.core.validation import require_vector
from safe_invariance_env.errors import (
    ClosedShieldError,
    InvalidInputError,
    InvalidTypeError,
)
from safe_invariance_env.robots.mujoco_model import MujocoRobotModel
from safe_invariance_env.shield.backends import requested_backend
from safe_invariance_env.shield.settings import ShieldSettings, resolve_settings
from safe_invariance_env.shield.torque_shield import LyapunovRow, ShieldStep, TorqueShield
from safe_invariance_env.type_aliases import FloatArray
from safe_invariance_env.wrappers.compiled_loop import CompiledShieldLoop
from safe_invariance_env.wrappers.constraint_safety import ConstraintSafety
from safe_invariance_env.wrappers.latency import LatencyHistogram
from safe_invariance_env.wrappers.model_audit import friction_bound, refuse_unmodelled
from safe_invariance_env.wrappers.premises import (
    KINEMATIC_MODEL_FIELDS,
    ModelWatch,
    PremiseMonitor,
)
from safe_invariance_env.wrappers.shieldable import MujocoArm, Shieldable
from safe_invariance_env.wrappers.stepping import (
    PHYSICS_STEP_PLANT,
    JointMotors,
    env_name,
    refuse_filtered,
    use_euler,
)
from safe_invariance_env.wrappers.telemetry import EnvStepTelemetry

_LOOP_KERNELS = ("safe_invariance_env.wrappers.shield_loop_kernels", "humans_within_bounds")
"""The compiled kernels this module runs (``compiled_module``)."""

#: ``on_infeasible(t, step, tau_external)``: time (s), the infeasible ShieldStep, the
#: measured external joint torque (N·m) or None.
InfeasibleObserver = Callable[[float, ShieldStep, FloatArray | None], None]


def _refuse_above_the_motors(
    tau_max: FloatArray, motor_limits: FloatArray, joint_names: Sequence[str]
) -> None:
    """P4 is checked against the shield's box, so the box must be one the motors apply:
    MuJoCo clamps ctrl (ctrlrange), the actuator force (forcerange) and the joint torque
    (actuatorfrcrange), and a torque above those would be cut after the shield checked it."""
    above = np.flatnonzero(tau_max > motor_limits)
    if above.size:
        names = [joint_names[int(j)] for j in above]
        raise InvalidInputError(
            f"torque_limits: expected at most the motors' limits {motor_limits[above].tolist()} "
            f"N·m on {names} (MuJoCo clamps ctrlrange, forcerange and actuatorfrcrange, so "
            f"the shield would plan torques that are not applied), got {tau_max[above].tolist()}"
        )


def _plant_addresses(
    plant: mujoco.MjModel, joint_names: Sequence[str]
) -> tuple[np.ndarray, np.ndarray]:
    """The ``qpos`` and ``qvel`` addresses of the model's joints in the plant's MjModel."""
    names = {plant.joint(i).name for i in range(plant.njnt)}
    missing = [name for name in joint_names if name not in names]
    if missing:
        raise InvalidInputError(
            f"model: joints {missing} are not joints of the env's MjModel; valid: {sorted(names)}"
        )
    ids = [plant.joint(name).id for name in joint_names]
    return (
        np.array([plant.jnt_qposadr[j] for j in ids], dtype=np.intp),
        np.array([plant.jnt_dofadr[j] for j in ids], dtype=np.intp),
    )


def _checked_motors(
    target: Shieldable, joint_names: Sequence[str], current: JointMotors
) -> JointMotors:
    """The motors ``target``'s stepping drives, which must be ``current``, those of
    ``joint_names`` as the model has them now (an env that read them when it was built
    may be out of date)."""
    motors = target.joint_motors
    name = type(target).__name__
    if motors.joint_names != tuple(joint_names):
        raise InvalidInputError(
            f"{name}: the shield's joints {tuple(joint_names)} differ from the joints the env "
            f"drives {motors.joint_names}"
        )
    if not motors.same_as(current):
        raise InvalidInputError(
            f"{name}: its motors (gear · gain, torque limits) were read from the model when "
            "its stepping was built, and the model's actuators have changed since; build the "
            "env anew after changing them"
        )
    return motors


class InvarianceShield(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Wrap a torque-controlled MuJoCo env so that every physics step is shielded.

    The wrapper knows its env only through the
    :class:`~safe_invariance_env.wrappers.shieldable.Shieldable` protocol: an env that
    implements it (``SafeInvariance/PandaHuman-v0``) supplies its robot model, default
    constraints and stepping; any other Gymnasium ``MujocoEnv`` whose actions drive joint
    motors gets them from a :class:`~safe_invariance_env.wrappers.shieldable.MujocoArm`
    built from ``model`` and ``constraints``.

    Args:
        env: the env to shield (wrapped or not).
        settings: a :class:`~safe_invariance_env.shield.settings.ShieldSettings` or a
            mapping of its fields (None: the defaults); ``overrides`` are more of its fields
            by name (``margin=2e-3``, ``mode="paper"``, ``backend="numpy"``, ...). Its
            ``torque_limits`` must be finite, > 0 and at most the motors' limits (default:
            those limits, |gear| · ctrlrange, |gear| · forcerange, the joint's
            actuatorfrcrange, the smallest, which must then be finite); ``exact_chain``
            off runs the shield outside the guarantee and warns once at wrap time.
        constraints: replaces the env's default constraints (required for an env that is
            not :class:`Shieldable`).
        extra_constraints: added to the defaults (e.g. your own FunctionConstraint).
        lyapunov: Theorem 3 row from a nominal controller with a Lyapunov function.
        model: the robot model (a ``MujocoRobotModel`` on the env's MjModel; required for
            an env that is not :class:`Shieldable`). With a ``model_error`` (the settings',
            else the env's own, ``Shieldable.model_error``) it may be another model of the
            same joints — a ``MujocoRobotModel`` on a nominal MjModel, a
            ``PinocchioRobotModel`` from the URDF — evaluated at the plant's (q, q̇) each
            physics step; the robust term ρ covers the difference (docs/guarantee.md P1′).
        on_infeasible: called as ``on_infeasible(t, step, tau_external)`` at every physics
            step whose torque problem had no solution (or whose exact-chain check did not
            settle), with the time (s), the :class:`ShieldStep` (rows, bounds, the fallback's
            τ) and the measured external torque (N·m, or None), before the step is applied
            and on both physics loops; for analysis (``python -m
            safe_invariance_env.cli.census``). Settable as the attribute of the same name.

    A model whose integrator is not Euler (RK4, implicit, implicitfast) is switched to
    ``mjINT_EULER`` at wrap time, with a warning: ``mj_step2`` integrates RK4 with Euler,
    and its ``mj_implicit`` treats more velocity terms implicitly than the Euler plant
    (M + Δt D) the robot model predicts (see
    :func:`~safe_invariance_env.wrappers.stepping.use_euler`). A ``model`` built on the env's
    MjModel before the switch is rebuilt (same joints and live data) so that it predicts
    Euler's implicit joint damping.

    One shield per env: wrapping an env that already has a shield (or another torque
    filter) is refused. ``close()`` removes the filter, so the base env steps unshielded
    again; a closed shield refuses ``step`` and ``reset``.
    """

    def __init__(
        self,
        env: gym.Env,
        settings: ShieldSettings | Mapping[str, Any] | None = None,
        *,
        constraints: Sequence[Constraint] | None = None,
        extra_constraints: Sequence[Constraint] = (),
        lyapunov: LyapunovRow | None = None,
        model: MujocoRobotModel | None = None,
        on_infeasible: InfeasibleObserver | None = None,
        **overrides: Any,
    ) -> None:
        super().__init__(env)
        if on_infeasible is not None and not callable(on_infeasible):
            raise InvalidTypeError(
                f"on_infeasible: expected None or a callable (t, step, tau_external), "
                f"got {on_infeasible!r}"
            )
        self.on_infeasible = on_infeasible
        self.settings = chosen = resolve_settings(settings, overrides)
        gym.utils.RecordConstructorArgs.__init__(
            self,
            settings=chosen.as_dict(),
            constraints=constraints,
            extra_constraints=extra_constraints,
            lyapunov=lyapunov,
            model=model,
            on_infeasible=on_infeasible,
        )
        base = env.unwrapped
        if not isinstance(base, MujocoEnv):
            raise InvalidTypeError(
                f"InvarianceShield needs a Gymnasium MujocoEnv with torque actuators, "
                f"got {type(base).__name__}"
            )
        if not isinstance(base, Shieldable) and (model is None or constraints is None):
            raise InvalidInputError(
                f"{type(base).__name__}: pass model=MujocoRobotModel(...) and constraints=[...]"
                " (an env that implements the Shieldable protocol, such as PandaHuman-v0, "
                "supplies its own)"
            )
        refuse_filtered(base)
        self._base = base
        self._closed = False
        target, motors = self._build(base, model, constraints, extra_constraints, lyapunov)
        self._target = target
        # (without numba, resolve_backend has said so once per process already)
        self.telemetry = EnvStepTelemetry(
            self.shield.constraints,
            len(self.model.joint_names),
            numpy_backend=self.shield.backend == "numpy",
            safety=None if target.reports_safety else ConstraintSafety(self.shield.constraints),
            warn_python=requested_backend(chosen.backend) == "compiled"
            and self.shield.backend == "compiled",
        )
        for reason in self.shield.python_reasons:
            self.telemetry.note_python(reason)
        self._loop = CompiledShieldLoop.of(self, target)
        self._reset_telemetry()
        # P0 is checked at the first step after wrapping (the env may have been reset or run
        # before, under another filter) and at the first step after every reset().
        self._episode_begins = True
        self._state_left: tuple[bytes, bytes, float, bytes] | None = None
        self._kinematic_fields = [getattr(base.model, name) for name in KINEMATIC_MODEL_FIELDS]
        self._model_watch = ModelWatch(base.model)
        self._model_change_told = False
        if not self.shield.exact_chain:
            warnings.warn(
                f"InvarianceShield: exact_chain is off (mode={chosen.mode!r}, exact_chain="
                f"{chosen.exact_chain!r}, plant={chosen.plant!r}); the guarantee covers only "
                "torques checked against the exact chain (docs/guarantee.md §4), and no premise "
                "monitor reports what the approximation misses",
                stacklevel=2,
            )
        target.torque_filter = self._filter
        if self._loop is not None:
            self._loop.motors = motors
            target.shield_loop = self._loop

    def _build(
        self,
        base: MujocoEnv,
        model: MujocoRobotModel | None,
        constraints: Sequence[Constraint] | None,
        extra_constraints: Sequence[Constraint],
        lyapunov: LyapunovRow | None,
    ) -> tuple[Shieldable, JointMotors]:
        """The env's Shieldable part, the model (rebuilt if the integrator was switched),
        the shield, the premise monitor and the motors; a refused wrap leaves the env as it
        was (its integrator and stepping)."""
        integrator = base.model.opt.integrator
        target: Shieldable | None = base if isinstance(base, Shieldable) else None
        try:
            delay = int(getattr(target, "actuation_delay", 0) or 0)
            if delay:
                raise InvalidInputError(
                    f"{env_name(base)}: actuation_delay={delay}: its motors apply each torque "
                    f"{delay} physics step(s) after the shield computed it, which the guarantee "
                    "does not cover (docs/guarantee.md §6); make the env with "
                    "actuation_delay=0 to shield it"
                )
            switched = use_euler(base.model, env_name(base))
            model = model or (target.robot_model() if target is not None else None)
            assert model is not None
            declared = getattr(target, "model_error", None)  # the env's own (Shieldable)
            if self.settings.model_error is None and declared is not None:
                self.settings = self.settings.replace(model_error=declared)
            on_plant = getattr(model, "model", None) is base.model
            if not on_plant and self.settings.model_error is None:
                raise InvalidInputError(
                    f"model: a robot model of another MjModel than {env_name(base)}'s (or not "
                    "of MuJoCo); build it on env.unwrapped.model (the shield must predict the "
                    "model that runs), or state how far it may differ from the plant "
                    "(model_error={'mass': ..., ...}, docs/guarantee.md P1′)"
                )
            if switched and on_plant:
                model = MujocoRobotModel(base.model, joints=model.joint_names, data=model.live_data)
            if target is None:
                assert constraints is not None
                if not isinstance(model, MujocoRobotModel):
                    raise InvalidInputError(
                        f"model: {env_name(base)} is not Shieldable, so the shield steps it "
                        f"through a MujocoArm, which needs a MujocoRobotModel on its MjModel; "
                        f"got a {type(model).__name__}"
                    )
                target = MujocoArm(base, model, constraints)
            defaults = target.shield_constraints(self.settings.margin)
            rows = [*(constraints if constraints is not None else defaults), *extra_constraints]
            self.model = model
            qpos_index, dof_index = _plant_addresses(base.model, model.joint_names)
            self._plant_state = None if on_plant else (qpos_index, dof_index)
            dofs = dof_index.tolist()
            motors = JointMotors.of(base.model, model.joint_names)
            refuse_unmodelled(base.model, dofs, model.joint_names, motors.actuators.tolist())
            friction = friction_bound(base.model, dofs, model.joint_names)
            self.shield = self._build_shield(
                model, rows, lyapunov, friction, motors.torque_limits, base.model.opt.timestep
            )
            self.premises = PremiseMonitor(
                base.model, dofs, self.shield.constraints.constraints,
                self.settings.disturbance_bound, friction, qpos_index.tolist(),
                self._external_torque_budget(target, model.joint_names),
            )  # fmt: skip
            return target, _checked_motors(target, model.joint_names, motors)
        except BaseException:  # a refused wrap (or any failure) leaves the env as it was
            base.model.opt.integrator = integrator
            if isinstance(target, MujocoArm):
                target.uninstall()
            raise

    def _external_torque_budget(
        self, target: Shieldable, joints: Sequence[str]
    ) -> FloatArray | None:
        """T (n,) in N·m: the settings' ``external_torque_budget``, else the env's own
        (``Shieldable.external_torque_budget``), else None (not monitored)."""
        given = self.settings.external_torque_budget
        name = "external_torque_budget"
        if given is None:
            given = getattr(target, "external_torque_budget", None)
            name = f"{type(target).__name__}.external_torque_budget"
            if given is None:
                return None
        return require_vector(
            list(given), name, len(joints), low=0.0, low_open=True, finite=False, unit="N·m"
        )

    def _build_shield(
        self,
        model: MujocoRobotModel,
        constraints: Sequence[Constraint],
        lyapunov: LyapunovRow | None,
        friction: FloatArray,
        limits: FloatArray,
        dt: float,
    ) -> TorqueShield:
        """The TorqueShield of this wrapper: the settings, the torque box within the motors'
        ``limits`` (N·m), Δt = ``dt`` (s), and δ + ‖b‖₂ as its P3 bound (b: the friction-loss
        bound, ``model_audit.friction_bound``)."""
        chosen = self.settings
        given = chosen.torque_limits
        tau_max = require_vector(
            limits if given is None else list(given),
            "torque_limits" if given is not None else "torque_limits (from the motors)",
            len(model.joint_names),
            low=0.0,
            low_open=True,
            unit="N·m",
        )
        _refuse_above_the_motors(tau_max, limits, model.joint_names)
        return TorqueShield(
            model,
            constraints,
            tau_min=-tau_max,
            tau_max=tau_max,
            dt=float(dt),
            lyapunov=lyapunov,
            settings=chosen.replace(
                plant=chosen.plant or PHYSICS_STEP_PLANT,
                disturbance_bound=chosen.disturbance_bound + float(np.linalg.norm(friction)),
            ),
        )

    # -- the hot path ----------------------------------------------------------------------

    @property
    def python_reasons(self) -> tuple[str, ...]:
        """Why physics steps of this shield ran in Python although the compiled backend was
        asked for: the reasons that hold for every step (a ``FunctionConstraint``, a
        solver other than ``active_set``, ...) and those seen so far for single steps (an
        infeasible step's slack-QP fallback, ...), each warned about once."""
        return self.telemetry.python_reasons

    @property
    def latency(self) -> LatencyHistogram:
        """The shield's time of every shielded physics step since the wrapper was made (or
        last cleared), compiled and Python paths alike: ``latency.summary()`` gives p50 /
        p99 / max in µs (:mod:`~safe_invariance_env.wrappers.latency`). Wall-clock, so it
        differs between runs; ``info`` carries the mean only when ``timing`` is on."""
        return self.telemetry.latency

    def _record_breaks_of_last_step(self, data: mujoco.MjData) -> None:
        """What only the state after a physics step tells of it: constraint forces during it
        (P2), the torque it really applied (P3), and whether the sphere centres it was
        checked with (P5′) came true."""
        telemetry = self.telemetry
        last = telemetry.steps - 1
        if self.premises.contact_in_last_step(data):
            telemetry.record_breaks(last, ("contact",))
        broken = self.premises.breaks_in_last_step(data)
        if broken:
            telemetry.record_breaks(last, broken)
        if self.premises.predicted and self.premises.prediction_broken(float(data.time)):
            telemetry.record_breaks(last, ("human_prediction",))

    def _filter(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        tau_nominal: FloatArray,
        tau_external: FloatArray | None,
    ) -> FloatArray:
        """The shield's torque τ_c (N·m) for the state after ``mj_step1`` (a TorqueFilter)."""
        telemetry = self.telemetry
        if telemetry.steps:
            self._record_breaks_of_last_step(data)
        step = self._shield_step(data, tau_nominal, tau_external)
        telemetry.record(step)
        if not step.feasible and self.on_infeasible is not None:
            self.on_infeasible(float(data.time), step, tau_external)
        telemetry.record_breaks(
            telemetry.steps - 1, self.premises.before_step(data, step.feasible, tau_external)
        )
        self.premises.predict(
            data, self.shield.last_dynamics(), step.tau, tau_external, step.unmodelled
        )
        return step.tau

    def _shield_step(
        self, data: mujoco.MjData, tau_nominal: FloatArray, tau_external: FloatArray | None
    ) -> ShieldStep:
        """The shield's step at the plant's state in ``data`` (after ``mj_step1``): read
        from ``data`` itself when the model is the plant's, else the model evaluated at
        the plant's (q, q̇)."""
        if self._plant_state is None:
            return self.shield.from_data(data, tau_nominal, tau_external)
        qpos_index, dof_index = self._plant_state
        q, qdot = data.qpos[qpos_index], data.qvel[dof_index]
        return self.shield(float(data.time), q, qdot, tau_nominal, tau_external)

    def _values_at(self, data: mujoco.MjData) -> FloatArray:
        """y of every row at the plant's state in ``data`` (the state a step ended in)."""
        if self._plant_state is None:
            return self.shield.values_at(data)
        qpos_index, dof_index = self._plant_state
        shield = self.shield
        state = shield.model.evaluate(data.qpos[qpos_index], data.qvel[dof_index], shield.points)
        return shield.constraints.values(state, float(data.time))

    # -- gym API --------------------------------------------------------------------------

    def _reset_telemetry(self) -> None:
        self.telemetry.begin()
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
        if starts:
            self._refuse_non_finite_state()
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
        telemetry = self.telemetry
        if self._loop is not None and self._loop.ran:
            self._loop.report(telemetry)
        elif telemetry.steps:
            self._record_breaks_of_last_step(self._base.data)
        if start_outside:
            telemetry.record_breaks(0, (start_reason,))
            telemetry.first_break = 0
        if model_changed:
            telemetry.record_breaks(0, ("model_changed",))
            telemetry.first_break = 0
        info = {**info, **telemetry.info(self.settings.timing)}
        if telemetry.safety is not None and telemetry.steps:
            if not (self._loop is not None and self._loop.ran):  # else the loop counted it
                telemetry.safety.record(telemetry.steps - 1, self._values_at(self._base.data))
            info.update(telemetry.safety.info())
        info.setdefault("tau_applied", telemetry.tau)
        return observation, float(reward), terminated, truncated, info

    @property
    def last_step(self) -> ShieldStep | None:
        """The ShieldStep of the latest physics step (None before the first). After a
        compiled env step it is built on first read, from the shield's buffers, which hold
        that physics step until the shield runs again."""
        telemetry = self.telemetry
        if telemetry.last_step is None and self._loop is not None and self._loop.ran:
            telemetry.last_step = self._loop.last_step()
        return telemetry.last_step

    def _reset_done(self) -> bool:
        """False if the env below will refuse ``step()`` for want of a reset (gymnasium's
        OrderEnforcing, the env's own check): its error then answers, not P0's."""
        env: gym.Env = self.env
        while isinstance(env, gym.Wrapper):
            if isinstance(env, OrderEnforcing) and not env.has_reset:
                return False
            env = env.env
        return self._target.ready_to_step()

    def _simulation_state(self) -> tuple[bytes, bytes, float, bytes]:
        """(qpos, qvel, time) of the env's MjData and the model's kinematic fields
        (:data:`~safe_invariance_env.wrappers.premises.KINEMATIC_MODEL_FIELDS`), bit for
        bit: moving a body, joint or site moves the arm's points as a qpos change does."""
        data = self._base.data
        kinematics = b"".join(field.tobytes() for field in self._kinematic_fields)
        return data.qpos.tobytes(), data.qvel.tobytes(), data.time, kinematics

    def _state_was_set(self) -> bool:
        """Whether someone other than the physics step changed qpos, qvel, the time or the
        model's kinematics since the previous env step (a user's domain randomisation,
        ``set_state``, a reset that bypassed the shield, a moved body): a new start of the
        induction, where P0 is checked again."""
        left = self._state_left
        return left is not None and left != self._simulation_state()

    def _refuse_non_finite_state(self) -> None:
        """A state someone set between env steps must be numbers the physics can step."""
        data = self._base.data
        for name in ("qpos", "qvel"):
            values = getattr(data, name)
            bad = np.flatnonzero(~np.isfinite(values))
            if bad.size:
                raise InvalidInputError(
                    f"{name}: the simulation state holds {values[bad[0]]} at index "
                    f"{bad[:8].tolist()} (set since the last env step: set_state, a reset, "
                    "domain randomisation); expected finite numbers"
                )

    def _starts_outside(self) -> bool:
        """P0: whether some row has Φ > 0 — a preference row: Φ above its room — at the
        state the first physics step after wrapping or after ``reset`` starts from (with
        anything a caller set since; τ plays no part in Φ)."""
        base = self._base
        mujoco.mj_forward(base.model, base.data)
        start = self._shield_step(base.data, np.zeros(len(self.model.joint_names)), None)
        room = self.shield.constraints.preference_room
        if room is None:
            return start.phi_max > 0.0
        return bool((start.phi - room > 0.0).any())  # a preference row: Φ beyond its room r

    def close(self) -> None:
        """Remove the torque filter from the env, then close the env; idempotent."""
        if not self._closed:
            target = self._target
            if target.shield_loop is self._loop:
                target.shield_loop = None
            if target.torque_filter == self._filter:
                target.torque_filter = None
            if isinstance(target, MujocoArm):
                target.uninstall()
            self._closed = True
        super().close()
