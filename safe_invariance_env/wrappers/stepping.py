"""The one physics step of every env here: ``mj_step1`` → torque filter → ctrl → ``mj_step2``.

A :class:`TorqueFilter` sees every physics step between MuJoCo's two halves: ``data`` then
holds the kinematics, M and bias of the current state, and the filter returns the torque
to apply on the controlled joints (N·m). :func:`physics_step` is that step in Python;
``SafeInvariance/PandaHuman-v0`` calls it from its ``_step_mujoco_simulation`` (Gymnasium's
override point of ``do_simulation``), and
:class:`~safe_invariance_env.wrappers.shieldable.MujocoArm` gives any other Gymnasium
``MujocoEnv`` the same stepping.

The same step has one compiled implementation: PandaHuman-v0's env step
``envs.panda_kernels.env_substeps`` runs its ``frame_skip`` physics steps in numba (MuJoCo's
``mj_step1``/``mj_step2`` called from compiled code), when everything in the step is
compiled and the filter, if any, offers a :class:`ShieldLoop`. So ``mj_step2`` has two
call sites outside tests and benchmarks, one per implementation: :func:`physics_step`
(Python; it must run without numba) and ``env_substeps`` (compiled). They are kept
identical by ``tests/test_compiled_loop.py``, which requires bitwise equal observations
and telemetry from both over rollouts with pushes, human motion, infeasible steps and
premise breaks.

``mj_step2`` integrates with semi-implicit Euler (joint damping D implicit: M + Δt D)
unless the model asks for ``implicit``/``implicitfast``, and never with RK4 (only
``mj_step`` runs RK4). :func:`use_euler` switches a model to Euler so that the physics
that runs is the plant the shield assumes, :data:`PHYSICS_STEP_PLANT`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import mujoco
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from numpy.typing import NDArray

from safe_invariance_env.core.invariance import Plant
from safe_invariance_env.core.validation import InvalidInputError
from safe_invariance_env.type_aliases import FloatArray

#: The discretisation :func:`physics_step` integrates with on a model that :func:`use_euler`
#: prepared: q̇⁺ = q̇ + Δt q̈, q⁺ = q + Δt q̇⁺.
PHYSICS_STEP_PLANT: Plant = "semi_implicit_euler"


class TorqueFilter(Protocol):
    """Per-physics-step torque correction on the controlled joints."""

    def __call__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        tau_nominal: FloatArray,
        tau_external: FloatArray | None,
    ) -> FloatArray:
        """Torque τ (N·m) to apply now, one per controlled joint.

        Called after ``mj_step1``: ``data`` holds the kinematics, M and bias at the
        current state and time ``data.time``. ``tau_nominal`` is the env's torque,
        ``tau_external`` the measured external joint torque (None if the env measures
        none); the filter must not modify either.
        """
        ...


class ShieldLoop(Protocol):
    """A torque filter's part of PandaHuman-v0's compiled env step
    (``envs.panda_kernels.env_substeps``, see ``PandaHumanEnv._step_mujoco_simulation``)."""

    torque_filter: TorqueFilter
    """The filter whose physics steps the compiled loop runs in its place."""

    def begin(self) -> tuple[np.ndarray, ...]:
        """The arrays the compiled loop reads and writes this env step, telemetry zeroed."""
        ...

    def fallback(self, substep: int, t: float) -> None:
        """Finish in Python the shield step the compiled loop could not (physics step
        ``substep`` at time t, s), leaving its τ and summary where the loop reads them."""
        ...


@dataclass(frozen=True)
class JointMotors:
    """The motors driving the controlled joints: τ_j = gear_j · ctrl[actuators_j] (N·m),
    ``gear`` being MuJoCo's gear times the actuator's fixed gain (``gainprm[0]``, 1 for a
    ``<motor>``)."""

    joint_names: tuple[str, ...]
    actuators: NDArray[np.intp]
    gear: FloatArray
    torque_limits: FloatArray
    """The largest symmetric joint torque (N·m) MuJoCo passes on unclamped: the smallest of
    |gear| · min |ctrlrange|, |gear| · min |forcerange| and the joint's min |actuatorfrcrange|
    (each where limited); inf where none is."""

    @classmethod
    def of(cls, model: mujoco.MjModel, joint_names: Sequence[str]) -> JointMotors:
        """Find the one motor actuator on each joint in ``joint_names``."""
        if model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_ACTUATION):
            raise InvalidInputError(
                "model.opt.disableflags: actuation is disabled (mjDSBL_ACTUATION), so the "
                "motors apply no torque; expected it enabled"
            )
        actuators, gears, limits = [], [], []
        for name in joint_names:
            joint = model.joint(name).id
            found = [
                i
                for i in range(model.nu)
                if model.actuator_trntype[i] == int(mujoco.mjtTrn.mjTRN_JOINT)
                and model.actuator_trnid[i, 0] == joint
            ]
            if len(found) != 1:
                labels = [model.actuator(a).name or f"#{a}" for a in found]
                raise InvalidInputError(
                    f"joint {name!r}: expected exactly one joint actuator (its motor), found "
                    f"{len(found)}{': ' + ', '.join(labels) if labels else ''}; a second one "
                    "(a position servo, a damper actuator) applies a torque the shield does "
                    "not plan: remove it or drive the joint through one <motor>"
                )
            i = found[0]
            if model.actuator_biastype[i] != 0 or model.actuator_gaintype[i] != 0:
                raise InvalidInputError(
                    f"actuator {model.actuator(i).name or i}: expected a motor "
                    "(force = gear · ctrl)"
                )
            label = model.actuator(i).name or str(i)
            group = int(model.actuator_group[i])
            if 0 <= group < 31 and model.opt.disableactuator & (1 << group):
                raise InvalidInputError(
                    f"actuator {label}: its group {group} is disabled "
                    f"(model.opt.disableactuator = {model.opt.disableactuator}), so it applies "
                    "no torque; expected its group enabled"
                )
            if model.actuator_dyntype[i] != int(mujoco.mjtDyn.mjDYN_NONE):
                raise InvalidInputError(
                    f"actuator {label}: expected no activation dynamics (dyntype none), got "
                    f"{mujoco.mjtDyn(model.actuator_dyntype[i]).name}: its force would follow "
                    "ctrl with a lag, not within the physics step it is set in"
                )
            _refuse_motor_extras(model, i, label)
            gain = float(model.actuator_gainprm[i, 0])
            if not (np.isfinite(gain) and gain != 0.0):
                raise InvalidInputError(
                    f"actuator {label}: expected a finite non-zero gain (gainprm[0]), got {gain}"
                )
            transmission = float(model.actuator_gear[i, 0])
            gear = transmission * gain
            actuators.append(i)
            gears.append(gear)
            limit = np.inf
            if model.actuator_ctrllimited[i]:
                limit = abs(gear) * float(np.abs(model.actuator_ctrlrange[i]).min())
            if model.actuator_forcelimited[i]:  # clamps gain · ctrl, before the gear
                limit = min(
                    limit, abs(transmission) * float(np.abs(model.actuator_forcerange[i]).min())
                )
            if model.jnt_actfrclimited[joint]:  # clamps the joint's total actuator torque
                limit = min(limit, float(np.abs(model.jnt_actfrcrange[joint]).min()))
            limits.append(limit)
        return cls(
            tuple(joint_names),
            np.array(actuators, dtype=np.intp),
            np.array(gears, dtype=np.float64),
            np.array(limits, dtype=np.float64),
        )

    def same_as(self, other: JointMotors) -> bool:
        """Whether ``other`` drives the same joints through the same actuators, gears and
        torque limits."""
        return (
            self.joint_names == other.joint_names
            and np.array_equal(self.actuators, other.actuators)
            and np.array_equal(self.gear, other.gear)
            and np.array_equal(self.torque_limits, other.torque_limits)
        )


def _refuse_motor_extras(model: mujoco.MjModel, actuator: int, label: str) -> None:
    """A motor's own damping (``damping``, ``dampingpoly``) or a delay (``delay``) would
    apply a force other than gear · ctrl within the physics step it is set in."""
    damping = getattr(model, "actuator_damping", None)
    if damping is not None and damping[actuator] != 0.0:
        raise InvalidInputError(
            f'actuator {label}: expected no actuator damping (damping="0"), got '
            f"{float(damping[actuator])}: its force −damping · q̇ is not the torque the shield "
            "plans; give the joint damping instead (modelled)"
        )
    poly = getattr(model, "actuator_dampingpoly", None)
    if poly is not None and np.any(poly[actuator] != 0.0):
        raise InvalidInputError(
            f"actuator {label}: expected no polynomial actuator damping, got "
            f"{poly[actuator].tolist()}"
        )
    delay = getattr(model, "actuator_delay", None)
    if delay is not None and delay[actuator] > 0.0:
        raise InvalidInputError(
            f"actuator {label}: expected no actuation delay, got delay="
            f"{float(delay[actuator])} s: the shield's torque would be applied later than "
            "the physics step it is planned for"
        )


def physics_step(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    ctrl: FloatArray,
    motors: JointMotors,
    torque_filter: TorqueFilter | None = None,
    measure_external: Callable[[], FloatArray] | None = None,
    actuation: Callable[[FloatArray, mujoco.MjData], FloatArray] | None = None,
) -> None:
    """Advance ``data`` by one physics step Δt = ``model.opt.timestep`` (s).

    ``mj_step1`` → ``measure_external()`` → ``torque_filter`` → ``data.ctrl`` → ``mj_step2``.

    Args:
        ctrl: actuator controls, shape (nu,); on the motors of ``motors`` they give the
            nominal torque τ_no = gear ⊙ ctrl (N·m).
        torque_filter: replaces τ_no by its τ; None applies ``ctrl`` as given.
        measure_external: the env's work that needs this step's fresh kinematics and
            must precede the filter (e.g. apply a push to ``data.xfrc_applied``); returns
            the measured external joint torque (N·m) handed to the filter.
        actuation: the plant's motors, τ ↦ the torque they really apply (N·m, at ``data``'s
            state), when they are not the model's (``envs.plant.PerturbedPlant.applied``);
            None: they apply τ.

    A control whose torque the filter leaves unchanged is written back as given (not as
    τ / gear), so an unchanged step is bitwise the unfiltered physics.
    """
    mujoco.mj_step1(model, data)
    tau_external = None if measure_external is None else measure_external()
    data.ctrl[:] = ctrl
    if torque_filter is not None:
        actuators, gear = motors.actuators, motors.gear
        tau_nominal = ctrl[actuators] * gear
        tau = checked_torque(torque_filter(model, data, tau_nominal, tau_external), motors)
        data.ctrl[actuators] = np.where(tau == tau_nominal, ctrl[actuators], tau / gear)
    if actuation is not None:
        actuators, gear = motors.actuators, motors.gear
        data.ctrl[actuators] = actuation(data.ctrl[actuators] * gear, data) / gear
    mujoco.mj_step2(model, data)


def checked_torque(tau: FloatArray, motors: JointMotors) -> FloatArray:
    """A filter's τ as float64, one finite torque (N·m) per motor; else InvalidInputError."""
    torque = np.asarray(tau, dtype=np.float64)
    if torque.shape != motors.gear.shape or not np.isfinite(torque).all():
        raise InvalidInputError(
            f"torque filter: expected {motors.gear.size} finite torques (N·m), got {torque!r}"
        )
    return torque


def use_euler(model: mujoco.MjModel, owner: str) -> bool:
    """Switch ``model`` to Euler if :func:`physics_step` would not run its integrator.

    ``mj_step2`` integrates RK4 models with Euler (RK4 needs ``mj_step``), so stepping an
    RK4 env through :func:`physics_step` silently changes its physics; ``implicit`` and
    ``implicitfast`` run ``mj_implicit``, which treats the velocity derivatives of the
    actuator and passive forces (for ``implicit`` also of Coriolis) implicitly, while the
    shield's robot model predicts Euler's M + Δt D with joint damping D only. Switching
    (rather than refusing) keeps such envs usable, with the plant the shield predicts
    exactly. All three are switched to ``mjINT_EULER`` with a warning naming ``owner``;
    returns whether the model was switched.
    """
    integrator = mujoco.mjtIntegrator(model.opt.integrator)
    if integrator == mujoco.mjtIntegrator.mjINT_EULER:
        return False
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    why = _WHY_NOT.get(integrator, "it is not the Euler plant (M + Δt D) the shield predicts")
    warnings.warn(
        f"{owner}: integrator {integrator.name} switched to mjINT_EULER, because every "
        f"physics step runs mj_step1 → torque filter → mj_step2 and {why}; "
        "the env's dynamics now differ from its unwrapped default",
        UserWarning,
        stacklevel=3,
    )
    return True


_WHY_NOT = {
    mujoco.mjtIntegrator.mjINT_RK4: "mj_step2 integrates RK4 models with Euler (RK4 needs mj_step)",
    mujoco.mjtIntegrator.mjINT_IMPLICIT: "mj_step2's mj_implicit treats Coriolis, actuator and "
    "passive velocity terms implicitly, the Euler plant the shield predicts only joint damping",
    mujoco.mjtIntegrator.mjINT_IMPLICITFAST: "mj_step2's mj_implicit treats actuator and "
    "passive velocity terms implicitly, the Euler plant the shield predicts only joint damping",
}


def refuse_filtered(env: MujocoEnv) -> None:
    """Raise if ``env`` already has a torque filter: a second one would silently replace it."""
    installed = getattr(env, "torque_filter", None)
    if installed is not None:
        raise InvalidInputError(
            f"{env_name(env)}: a torque filter is already installed "
            f"({_filter_name(installed)}); one InvarianceShield per env: pass all "
            "constraints to that one shield (constraints=[...] or extra_constraints=[...]) "
            "instead of wrapping it again"
        )


def env_name(env: MujocoEnv) -> str:
    """The env's registered id, else its class name (for messages)."""
    spec = getattr(env, "spec", None)
    return spec.id if spec is not None else type(env).__name__


def _filter_name(torque_filter: TorqueFilter) -> str:
    owner = getattr(torque_filter, "__self__", torque_filter)
    return type(owner).__name__
