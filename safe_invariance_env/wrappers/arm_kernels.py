"""The compiled env step of a shielded ``MujocoArm``: every physics step in one call.

:func:`arm_substeps` runs the physics steps of one env step of any Gymnasium ``MujocoEnv``
that :class:`~safe_invariance_env.wrappers.shieldable.MujocoArm` shields, as its Python
stepping runs them (``stepping.physics_step`` with ``InvarianceShield._filter``):
τ_no = gear ⊙ ctrl → ``mj_step1`` → contact check of the step before → sphere centres
(compiled motions, ``constraints.motions``) at t (and t + Δt for the exact chain) → shield
kernel → shield telemetry, premises and the safety of the state the step before ended in
→ ctrl → ``mj_step2``. It returns ``Y_DONE`` after the last physics step, or
``Y_FALLBACK`` when the shield step must be finished in Python; ``ints[A.phase]`` is
where it resumes. ``tests/test_arm_loop.py`` holds it in lockstep with the Python loop.
"""

from __future__ import annotations

from collections import namedtuple
from typing import Any

import numpy as np

from safe_invariance_env._jit import kernel
from safe_invariance_env.constraints.motions import motion_states
from safe_invariance_env.shield.compiled.layout import (
    STATUS_NOMINAL,
    STATUS_SOLVED,
    S,
    record_fields,
)
from safe_invariance_env.shield.compiled.mujoco_api import mj_step1, mj_step2
from safe_invariance_env.shield.compiled.views import borrowed, ten, vec
from safe_invariance_env.wrappers.loop_layout import SI, SR
from safe_invariance_env.wrappers.shield_loop_kernels import (
    clock,
    record_breaks_of_step,
    record_end_safety,
    record_shield_step,
    record_shield_time,
    run_shield,
)

#: Where the loop is: the physics step being run, where it resumes, the physics steps of
#: the env step.
A: Any = record_fields("ArmInts", "substep phase frames")
#: Its time (s, advanced as ``mj_step2`` advances ``data.time``) and Δt (s).
AR: Any = record_fields("ArmReals", "time dt")
#: The arm's arrays: the controls (nu,), the motors' actuators and gears, and per sphere
#: block its motion's kind, the offset of its parameters in ``motion_parameters`` and its
#: sphere count; τ_ext (zeros: an arm measures none) and a scratch (n,) for the monitor.
ArmArrays = namedtuple(
    "ArmArrays",
    "ctrl actuators gear motion_kind motion_offset motion_count motion_parameters "
    "tau_external applied",
)

P_BEGIN, P_APPLY = 0, 1  # where a physics step resumes
Y_DONE, Y_FALLBACK = 0, 1


@kernel
def _write_centers(t, shield, arm, centers):
    """(c, ċ, c̈) of every sphere block's motion at time t into ``centers`` (3, S, 3)."""
    for b in range(arm.motion_kind.shape[0]):
        first, count = shield.sphere_first[b], arm.motion_count[b]
        parameters = arm.motion_parameters[arm.motion_offset[b] :]
        motion_states(arm.motion_kind[b], parameters, t, centers[:, first : first + count, :])


@kernel
def _shield_step(t, dt, handles, mj, shield, arm, tau_motor):
    """The shield kernel at time t on the live data; its status."""
    spec, work = shield.spec, shield.work
    vec(work, spec, S.tau_nominal)[:] = tau_motor
    vec(work, spec, S.tau_external)[:] = arm.tau_external
    _write_centers(t, shield, arm, ten(work, spec, S.centers))
    if shield.exact[0]:
        _write_centers(t + dt, shield, arm, ten(work, spec, S.next_centers))
    return run_shield(t, handles, mj, shield)


@kernel
def arm_substeps(handles, mj, ints, reals, arm, shield):
    """Run (or resume) the physics steps of one env step; returns ``Y_DONE`` or
    ``Y_FALLBACK`` (see the module docstring). ``handles`` = (mjModel*, mjData*); ``mj``:
    the live ``LiveArrays``; ``arm``: ``ArmArrays``; ``shield``: ``ShieldArrays``."""
    handles, mj, ints, reals = borrowed(handles), borrowed(mj), borrowed(ints), borrowed(reals)
    arm, shield = borrowed(arm), borrowed(shield)
    shield_ints, shield_reals = shield.ints, shield.reals
    dt, n = reals[AR.dt], arm.actuators.shape[0]
    tau_motor = np.empty(n)
    while ints[A.substep] < ints[A.frames]:
        substep, t, phase = ints[A.substep], reals[AR.time], ints[A.phase]
        for i in range(n):
            tau_motor[i] = arm.ctrl[arm.actuators[i]] * arm.gear[i]
        if phase == P_BEGIN:
            mj_step1(handles[0], handles[1])
            if substep > 0:
                record_breaks_of_step(mj, shield, substep - 1, dt)
            shield_reals[SR.step_start] = clock(shield_ints[SI.clock], shield.timespec)
            status = _shield_step(t, dt, handles, mj, shield, arm, tau_motor)
            shield_ints[SI.status] = status
            phase = ints[A.phase] = P_APPLY
            if status != STATUS_NOMINAL and status != STATUS_SOLVED:
                return Y_FALLBACK
            shield_ints[SI.feasible] = 1
            record_shield_time(
                shield, clock(shield_ints[SI.clock], shield.timespec) - shield_reals[SR.step_start]
            )
        mj.ctrl[:] = arm.ctrl
        # no sphere is monitored (``MujocoArm.compiled_step_for``): the human is not read
        record_shield_step(substep, t, dt, handles, mj, shield, arm.tau_external,
                           shield.human_next, arm.applied)  # fmt: skip
        tau = vec(shield.work, shield.spec, S.tau)
        for i in range(n):
            if tau[i] != tau_motor[i]:
                mj.ctrl[arm.actuators[i]] = tau[i] / arm.gear[i]
        mj_step2(handles[0], handles[1])
        reals[AR.time] = t + dt
        ints[A.substep], ints[A.phase] = substep + 1, P_BEGIN
    if ints[A.frames] > 0:
        record_breaks_of_step(mj, shield, ints[A.frames] - 1, dt)
    if ints[A.frames] > 0 and shield.safety_room.shape[0]:
        _write_centers(reals[AR.time], shield, arm, ten(shield.work, shield.spec, S.state_centers))
        record_end_safety(ints[A.frames] - 1, mj, shield)
    return Y_DONE
