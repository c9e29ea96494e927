"""What an env must offer to be shielded: the :class:`Shieldable` protocol, and
:class:`MujocoArm`, which gives it to any Gymnasium ``MujocoEnv``.

An :class:`~safe_invariance_env.wrappers.InvarianceShield` knows its env only through this
protocol. ``SafeInvariance/PandaHuman-v0`` implements it itself (its own model, default
constraints and stepping, which also has a compiled twin); for any other ``MujocoEnv`` —
Gymnasium's ``Reacher-v5`` or ``Pusher-v5``, a user's MJCF arm — the shield builds a
:class:`MujocoArm` from the robot model and constraints the user passes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import mujoco
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv

from safe_invariance_env.constraints.base import Constraint
from safe_invariance_env.constraints.sphere import MovingSpheres
from safe_invariance_env.errors import InvalidInputError
from safe_invariance_env.robots.mujoco_model import MujocoRobotModel
from safe_invariance_env.shield.backends import use_compiled
from safe_invariance_env.wrappers.arm_loop import ArmLoop, compiled_motions
from safe_invariance_env.wrappers.stepping import (
    JointMotors,
    ShieldLoop,
    TorqueFilter,
    env_name,
    physics_step,
    refuse_filtered,
)

_EULER = int(mujoco.mjtIntegrator.mjINT_EULER)


@runtime_checkable
class Shieldable(Protocol):
    """The part of an env that a shield needs.

    Attributes:
        model, data: the MuJoCo model and data that run.
        torque_filter: the physics-step hook: the env's stepping calls it between
            ``mj_step1`` and ``mj_step2`` of every physics step
            (:func:`~safe_invariance_env.wrappers.stepping.physics_step`); None: unfiltered.
        joint_motors: the motors the filter's torques drive.
        shield_loop: where the shield puts its part of the env's compiled env step (read by
            an env whose :meth:`compiled_step_for` is not None).
        reports_safety: whether the env's ``info`` reports its own true constraints
            (``cost``, ``violations``, ``limit_violations``, ``min_distance``, ``h_max``,
            ``first_violation_substep``); otherwise the shield reports them for its own
            constraints (:mod:`~safe_invariance_env.wrappers.constraint_safety`).

    Optional: ``external_torque_budget`` (n,) in N·m, the measured |τ_ext,j| the env's
    design is certified to carry (the shield's default ``external_torque_budget``);
    ``model_error``, a :class:`~safe_invariance_env.shield.model_error.ModelError` bounding
    how far the env's plant differs from :meth:`robot_model` (the shield's default
    ``model_error``; PandaHuman declares its ``plant_perturbation``'s ranges);
    ``actuation_delay``, the physics steps the motors apply a torque late (a shield refuses
    any > 0).
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    torque_filter: TorqueFilter | None
    joint_motors: JointMotors
    shield_loop: ShieldLoop | None
    reports_safety: bool

    def robot_model(self) -> MujocoRobotModel:
        """The shield's model of the robot (its joints, live on the env's MjModel — or on a
        nominal copy of it when the env declares a ``model_error``)."""
        ...

    def shield_constraints(self, margin: float) -> list[Constraint]:
        """The constraints a shield keeps by default, keep-out rows enlarged by ``margin`` (m)."""
        ...

    def ready_to_step(self) -> bool:
        """False if the env will refuse ``step()`` for want of a reset (its own error then
        answers, not the shield's start check)."""
        ...

    def compiled_step_for(
        self, spheres: Sequence[MovingSpheres], monitored: Sequence[MovingSpheres]
    ) -> int | None:
        """Whether the env's env step has a compiled twin that can run the shield in it,
        with ``spheres`` (the shield's sphere constraints) and ``monitored`` (those whose
        declared bounds the premise monitor checks) evaluated there: the number of spheres
        of the env's own moving human that the twin feeds its monitors (0: none), or None
        (the env step runs in Python)."""
        ...


class MujocoArm:
    """:class:`Shieldable` for any Gymnasium ``MujocoEnv`` whose actions drive joint motors.

    Replaces the env's ``_step_mujoco_simulation`` (one ``mj_step`` for all frames) by
    frames of :func:`~safe_invariance_env.wrappers.stepping.physics_step` on the motors of
    ``model``'s joints, then ``mj_rnePostConstraint`` (as Gymnasium's stepping leaves
    ``cacc``, ``cfrc_*``). Refused: an env that overrides ``_step_mujoco_simulation``
    (a filter could not reach its physics steps), one that already has a filter, and
    joints that are not each driven by exactly one motor.

    Args:
        env: the unwrapped ``MujocoEnv``.
        model: the robot model on ``env.model`` (its joints are the controlled ones).
        constraints: the constraints to keep (the env has no defaults of its own).
    """

    shield_loop: ShieldLoop | None = None
    reports_safety = False

    def __init__(
        self, env: MujocoEnv, model: MujocoRobotModel, constraints: Sequence[Constraint]
    ) -> None:
        refuse_filtered(env)
        if type(env)._step_mujoco_simulation is not MujocoEnv._step_mujoco_simulation:
            raise InvalidInputError(
                f"{env_name(env)}: overrides _step_mujoco_simulation, so a torque filter "
                "cannot reach its physics steps; implement the Shieldable protocol "
                "(safe_invariance_env.wrappers.shieldable) instead"
            )
        self.env = env
        self.model, self.data = env.model, env.data
        self._robot = model
        self._constraints = list(constraints)
        self.joint_motors = JointMotors.of(env.model, model.joint_names)
        self._loop: ArmLoop | None = None
        self._install()

    @property
    def torque_filter(self) -> TorqueFilter | None:
        """The filter the env's stepping calls, kept on the env itself so that a second
        shield on the same env is refused (``stepping.refuse_filtered``)."""
        installed: TorqueFilter | None = getattr(self.env, "torque_filter", None)
        return installed

    @torque_filter.setter
    def torque_filter(self, torque_filter: TorqueFilter | None) -> None:
        setattr(self.env, "torque_filter", torque_filter)  # noqa: B010 (read by the stepping)

    def _install(self) -> None:
        arm, env, model, data, motors = self, self.env, self.model, self.data, self.joint_motors

        def step_mujoco_simulation(ctrl: Any, n_frames: int) -> None:
            controls = np.asarray(ctrl, dtype=np.float64)
            torque_filter = getattr(env, "torque_filter", None)
            loop = arm.shield_loop
            if (
                loop is not None
                and loop.torque_filter == torque_filter
                and model.opt.integrator == _EULER
            ):
                arm._compiled_loop().run(controls, n_frames, loop)
                return
            for _ in range(n_frames):
                physics_step(model, data, controls, motors, torque_filter)
            mujoco.mj_rnePostConstraint(model, data)

        env._step_mujoco_simulation = step_mujoco_simulation  # type: ignore[method-assign]
        setattr(env, "torque_filter", None)  # noqa: B010 (what refuse_filtered reads)

    def uninstall(self) -> None:
        """Give the env back Gymnasium's own stepping (``mj_step`` for all frames)."""
        vars(self.env).pop("_step_mujoco_simulation", None)
        vars(self.env).pop("torque_filter", None)

    def robot_model(self) -> MujocoRobotModel:
        return self._robot

    def shield_constraints(self, margin: float) -> list[Constraint]:
        return list(self._constraints)

    def ready_to_step(self) -> bool:
        return True

    def compiled_step_for(
        self, spheres: Sequence[MovingSpheres], monitored: Sequence[MovingSpheres]
    ) -> int | None:
        """0 (the arm has no human of its own) if the compiled env step
        (``arm_kernels.arm_substeps``) can run: numba works here, every sphere's centres
        are a compiled motion (``constraints.motions``) and none is monitored; else None."""
        if use_compiled() and not monitored and compiled_motions(spheres):
            return 0
        return None

    def _compiled_loop(self) -> ArmLoop:
        """The compiled env step's driver, made at its first use."""
        if self._loop is None:
            self._loop = ArmLoop(self.model, self.data, self.joint_motors)
        return self._loop
