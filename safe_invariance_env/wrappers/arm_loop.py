"""The driver of a shielded ``MujocoArm``'s compiled env step (``arm_kernels.arm_substeps``).

:class:`ArmLoop` holds the arrays the kernel reads, runs an env step's physics steps in it
and finishes in Python the shield steps the kernels leave to it; ``MujocoArm`` runs its
env steps here whenever the shield hands it a loop part
(:class:`~safe_invariance_env.wrappers.compiled_loop.CompiledShieldLoop`).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from safe_invariance_env.constraints.motions import COMPILED_MOTIONS
from safe_invariance_env.constraints.sphere import MovingSpheres
from safe_invariance_env.shield.backends import kernels_of
from safe_invariance_env.type_aliases import FloatArray
from safe_invariance_env.wrappers.loop_layout import live_arrays
from safe_invariance_env.wrappers.stepping import JointMotors, ShieldLoop

_ARM_KERNELS = ("safe_invariance_env.wrappers.arm_kernels", "arm_substeps")


def compiled_motions(spheres: Sequence[MovingSpheres]) -> bool:
    """Whether every sphere constraint's centres are a motion the kernels evaluate."""
    return all(type(c.centers) in COMPILED_MOTIONS for c in spheres)


class ArmLoop:
    """The compiled env step of a ``MujocoArm`` on ``model`` and ``data``."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, motors: JointMotors) -> None:
        k = kernels_of(*_ARM_KERNELS)
        self.model, self.data, self.motors = model, data, motors
        self._ints = np.zeros(len(k.A), dtype=np.int64)
        self._reals = np.zeros(len(k.AR))
        self._reals[k.AR.dt] = model.opt.timestep
        self._ctrl = np.zeros(model.nu)
        self._views_of = (0, 0)
        self._shield_of: object = None

    def _views(self) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """(mjModel*, mjData*) and the live arrays, made again for new MjData objects."""
        key = (self.model._address, self.data._address)
        if self._views_of != key:
            self._handles = np.array(key, dtype=np.uint64)
            self._live = live_arrays(self.data)
            self._views_of = key
        return self._handles, self._live

    def _arm_arrays(self, shield_loop: ShieldLoop) -> tuple[np.ndarray, ...]:
        """The kernel's ``ArmArrays`` for the shield of ``shield_loop`` (made once per shield)."""
        if self._shield_of is not shield_loop:
            k = kernels_of(*_ARM_KERNELS)
            blocks = shield_loop.compiled._sphere_blocks  # type: ignore[attr-defined]
            motions = [constraint.centers for constraint, _, _ in blocks]
            offsets = np.cumsum([0, *(m.parameters().size for m in motions)])[:-1]
            parameters = [m.parameters() for m in motions]
            self._arm = k.ArmArrays(
                ctrl=self._ctrl,
                actuators=self.motors.actuators.astype(np.int64),
                gear=self.motors.gear,
                motion_kind=np.array([m.kind for m in motions], dtype=np.int64),
                motion_offset=offsets.astype(np.int64),
                motion_count=np.array([m.count for m in motions], dtype=np.int64),
                motion_parameters=np.concatenate(parameters) if parameters else np.zeros(0),
                tau_external=np.zeros(len(self.motors.joint_names)),
                applied=np.zeros(len(self.motors.joint_names)),
            )
            self._shield_of = shield_loop
        return self._arm

    def run(self, ctrl: FloatArray, n_frames: int, shield_loop: ShieldLoop) -> None:
        """``n_frames`` physics steps from the controls ``ctrl``, in ``arm_substeps``."""
        k = kernels_of(*_ARM_KERNELS)
        ints, reals = self._ints, self._reals
        ints[k.A.substep], ints[k.A.phase], ints[k.A.frames] = 0, k.P_BEGIN, n_frames
        reals[k.AR.time] = self.data.time
        self._ctrl[:] = ctrl
        arm = self._arm_arrays(shield_loop)
        handles, live = self._views()
        shield = shield_loop.begin()
        while k.arm_substeps(handles, live, ints, reals, arm, shield) != k.Y_DONE:
            shield_loop.fallback(int(ints[k.A.substep]), float(reals[k.AR.time]))
        mujoco.mj_rnePostConstraint(self.model, self.data)
