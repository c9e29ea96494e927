"""PandaHuman-v0's per-physics-step Python as numba kernels (compiled once, cached).

Each kernel repeats the operations of the env's numpy code in the same order, so its
results are bitwise those of the numpy code (``tests/test_panda_human_env.py`` checks):

* :func:`safety` — ``PandaHumanEnv._safety_numpy`` (clearance to the human spheres and the
  largest joint/table constraint value);
* :func:`gravity_torque` — ``robots.mujoco_model.compute_gravity`` (MuJoCo's own
  kinematics, com and RNE calls, made from compiled code);
* :func:`minimum_jerk` — ``MinimumJerkHuman._segment_numpy`` (c, ċ, c̈ on one segment).

:func:`env_substeps` runs a whole env step on them, the shield kernels and the shield's
part of the env step (:mod:`safe_invariance_env.wrappers.shield_loop_kernels`). numba's cache
keys each kernel on its own file, not on the files of the kernels it calls, so the
module's caches are dropped when any kernel source changed (``_jit.KERNEL_SOURCES``).

Imported only when numba is available (``shield.backends.compiled_module``);
the env falls back to its numpy code otherwise.
"""

from __future__ import annotations

from collections import namedtuple
from typing import Any

import numpy as np

from safe_invariance_env._jit import kernel
from safe_invariance_env.shield.compiled.layout import (
    STATUS_NOMINAL,
    STATUS_SOLVED,
    S,
    record_fields,
)
from safe_invariance_env.shield.compiled.mujoco_api import (
    mj_comPos,
    mj_comVel,
    mj_jac,
    mj_kinematics,
    mj_rne,
    mj_step1,
    mj_step2,
)
from safe_invariance_env.shield.compiled.views import borrowed, vec
from safe_invariance_env.wrappers.loop_layout import SI, SR
from safe_invariance_env.wrappers.shield_loop_kernels import (
    clock,
    record_breaks_of_step,
    record_shield_step,
    record_shield_time,
    run_shield,
    write_next_centers,
    write_shield_inputs,
)


@kernel
def safety(site_xpos, xpos, point_site, point_id, centers, radii, qpos, qvel, limits, table):
    """(clearance in m, largest joint/table constraint value) of the state in MjData.

    ``point_site``/``point_id``: per protected point, 1 and its site id, or 0 and its body
    id; ``limits`` (3, n): position lower, position upper, velocity; ``table`` height (m).
    """
    clearance = np.inf
    lowest = np.inf
    for p in range(point_id.shape[0]):
        source = site_xpos if point_site[p] else xpos
        x, y, z = source[point_id[p], 0], source[point_id[p], 1], source[point_id[p], 2]
        lowest = min(lowest, z)
        for s in range(radii.shape[0]):
            dx, dy, dz = x - centers[s, 0], y - centers[s, 1], z - centers[s, 2]
            clearance = min(clearance, np.sqrt(dx * dx + dy * dy + dz * dz) - radii[s])
    position = -np.inf
    for i in range(qpos.shape[0]):
        position = max(position, max(qpos[i] - limits[1, i], limits[0, i] - qpos[i]))
    velocity = -np.inf
    for i in range(qvel.shape[0]):
        velocity = max(velocity, abs(qvel[i]) - limits[2, i])
    return clearance, max(max(position, velocity), table - lowest)


@kernel
def gravity_torque(handles, qpos, scratch_qpos, scratch_qvel, out):
    """g(q) (N·m) into ``out`` on the scratch MjData ``handles[1]`` (at q̇ = 0), as
    ``compute_gravity``: kinematics, com positions and velocities, then RNE."""
    _gravity_into(handles[0], handles[1], qpos, scratch_qpos, scratch_qvel, out)


@kernel
def _gravity_into(model, data, qpos, scratch_qpos, scratch_qvel, out):
    for i in range(qpos.shape[0]):
        scratch_qpos[i] = qpos[i]
    for i in range(scratch_qvel.shape[0]):
        scratch_qvel[i] = 0.0
    mj_kinematics(model, data)
    mj_comPos(model, data)
    mj_comVel(model, data)
    mj_rne(model, data, 0, out.ctypes.data)


@kernel
def minimum_jerk(t, t0, duration, start, end, offsets, center, velocity, acceleration):
    """c, ċ, c̈ (S, 3) of every sphere at time t on the segment start → end (Flash & Hogan):
    the hand's c + offsets, and the hand's ċ, c̈ for every sphere."""
    s = (t - t0) / duration
    position = s**3.0 * (10 - 15 * s + 6 * s * s)
    speed = s * s * (30 - 60 * s + 30 * s * s) / duration
    accel = s * (60 - 180 * s + 120 * s * s) / duration**2.0
    for j in range(3):
        delta = end[j] - start[j]
        hand = start[j] + delta * position
        for k in range(offsets.shape[0]):
            center[k, j] = hand + offsets[k, j]
            velocity[k, j] = delta * speed
            acceleration[k, j] = delta * accel


@kernel
def joint_torque_of_force(jac, force, out):
    """τ = Jᵀ f (N·m) of a force f (N) at a point with Jacobian ``jac`` (3, nv)."""
    for i in range(out.shape[0]):
        out[i] = jac[0, i] * force[0] + jac[1, i] * force[1] + jac[2, i] * force[2]


# ---- the compiled env step: frame_skip physics steps end to end ---------------------------------

#: ``loop_ints``: where the loop is, its switches and the env's integer telemetry: the
#: physics step being run, the phase (P_*) it resumes at, physics steps per env step,
#: shielded (1: the shield kernel filters τ), gravity (1: τ_no = a ⊙ τ_max + g(q)),
#: measured (1: the push is measured, τ_ext = Jᵀ f), the body the current push acts on,
#: the human's segment found last (a hint) and its segments so far, physics steps with a
#: human sphere violated and with a joint or table limit violated, the first violating
#: physics step (−1: none).
L: Any = record_fields(
    "PandaInts",
    "substep phase frames shielded gravity measured push_body segment segments violations "
    "limit_violations first_violation",
)
#: ``loop_reals``: simulation time (s, advanced as mj_step2 advances data.time), Δt (s),
#: table height (m), the current push's start and end (s) and peak force (N, 3 slots), the
#: smallest clearance to the human spheres (m), the largest true constraint value, the
#: time of the human state in its buffer (s; NaN: none).
R: Any = record_fields(
    "PandaReals",
    "time dt table push_start push_end push_peak push_peak_y push_peak_z min_distance h_max "
    "human_time",
)
#: The env's arrays: a ⊙ τ_max, τ_no (nu,), τ_ext (nv,), push force (3,), a Jacobian
#: scratch (3, nv), the human's segments (K, 8: t₀, T, A, B), sphere offsets (S, 3), radii
#: (S,), the human state (3, S, 3), point_site, point_id, limits (3, n), the motors'
#: actuators and gears, and the g(q) scratch MjData's qpos and qvel.
PandaArrays = namedtuple(
    "PandaArrays",
    "action tau_nominal tau_external push_force jac segments offsets radii human point_site "
    "point_id limits actuators gear gravity_qpos gravity_qvel",
)

# Phases of one physics step (where a resumed loop continues).
P_BEGIN = 0  # τ_nominal, mj_step1, the contact check of the step before
P_PUSH = 1  # this step's push and measured τ_ext
P_SHIELD = 2  # the shield kernel
P_APPLY = 3  # shield telemetry and premises, ctrl, mj_step2, mj_kinematics
P_SAFETY = 4  # the human at the new time, the true-constraint telemetry

# What the loop returns: done, or what Python must do before it resumes.
Y_DONE = 0
Y_PUSH = 1  # the push process draws its next push (PushProcess.force)
Y_HUMAN = 2  # the human extends its motion (MinimumJerkHuman.__call__)
Y_FALLBACK = 3  # the shield step needs Python (slack-QP fallback, the reference)
Y_HUMAN_NEXT = 4  # the human extends its motion past t + Δt (the exact chain's centres)
_GO_ON = -1  # a phase finished; the loop goes on


@kernel
def _human_at(t, ints, reals, segments, offsets, human):
    """(c, ċ, c̈) at time t into ``human`` (3, S, 3), as ``MinimumJerkHuman._evaluate``;
    False if the segments end at or before t (the human must extend first)."""
    count = ints[L.segments]
    if count == 0 or segments[count - 1, 0] + segments[count - 1, 1] <= t:
        return False
    k = ints[L.segment]
    if k >= count or segments[k, 0] > t:
        k = 0
    while segments[k, 0] + segments[k, 1] <= t:
        k += 1
    ints[L.segment] = k
    minimum_jerk(t, segments[k, 0], segments[k, 1], segments[k, 2:5], segments[k, 5:8], offsets,
                 human[0], human[1], human[2])  # fmt: skip
    reals[R.human_time] = t
    return True


@kernel
def _apply_push(t, handles, mj, ints, reals, env):
    """``PandaHumanEnv._apply_push``: this step's push into xfrc_applied, τ_ext = Jᵀ f."""
    mj.xfrc_applied[:] = 0.0
    env.tau_external[:] = 0.0
    env.push_force[:] = 0.0
    start, end = reals[R.push_start], reals[R.push_end]
    if t < start:
        return
    phase = (t - start) / (end - start)
    profile = 0.5 * (1.0 - np.cos(2.0 * np.pi * phase))
    body = ints[L.push_body]
    for j in range(3):
        env.push_force[j] = reals[R.push_peak + j] * profile
        mj.xfrc_applied[body, j] = env.push_force[j]
    if ints[L.measured]:
        mj_jac(handles[0], handles[1], env.jac.ctypes.data, 0, mj.xipos[body].ctypes.data, body)
        joint_torque_of_force(env.jac, env.push_force, env.tau_external)


@kernel
def _begin(substep, handles, mj, ints, reals, env, shield):
    """τ_no = a ⊙ τ_max (+ g(q)), ``mj_step1``, the premise checks of the step before."""
    if ints[L.gravity]:
        _gravity_into(handles[0], handles[2], mj.qpos, env.gravity_qpos, env.gravity_qvel,
                      env.tau_nominal)  # fmt: skip
        for i in range(env.tau_nominal.shape[0]):
            env.tau_nominal[i] = env.action[i] + env.tau_nominal[i]
    else:
        env.tau_nominal[:] = env.action
    mj_step1(handles[0], handles[1])
    if ints[L.shielded] and substep > 0:
        record_breaks_of_step(mj, shield, substep - 1, reals[R.dt])


@kernel
def _shield(t, handles, mj, ints, reals, env, shield, tau_motor):
    """The shield kernel at time t; ``_GO_ON``, or what Python must do first."""
    shield_ints, shield_reals = shield.ints, shield.reals
    spec, work = shield.spec, shield.work
    shield_reals[SR.step_start] = clock(shield_ints[SI.clock], shield.timespec)
    if reals[R.human_time] != t and not _human_at(t, ints, reals, env.segments, env.offsets,
                                                  env.human):  # fmt: skip
        return Y_HUMAN
    write_shield_inputs(spec, work, shield.sphere_first, tau_motor, env.tau_external, env.human)
    if shield.exact[0]:
        found = _human_at(t + reals[R.dt], ints, reals, env.segments, env.offsets,
                          shield.human_next)  # fmt: skip
        reals[R.human_time] = t  # ``env.human`` still holds the human at t
        if not found:
            return Y_HUMAN_NEXT
        write_next_centers(spec, work, shield.sphere_first, shield.human_next)
    status = run_shield(t, handles[:2], mj, shield)
    shield_ints[SI.status] = status
    ints[L.phase] = P_APPLY
    if status != STATUS_NOMINAL and status != STATUS_SOLVED:
        return Y_FALLBACK
    shield_ints[SI.feasible] = 1
    record_shield_time(
        shield, clock(shield_ints[SI.clock], shield.timespec) - shield_reals[SR.step_start]
    )
    return _GO_ON


@kernel
def _apply(substep, t, handles, mj, ints, reals, env, shield, tau_motor, applied):
    """Shield telemetry and premises, ctrl, ``mj_step2``, ``mj_kinematics``."""
    mj.ctrl[:] = env.tau_nominal
    if ints[L.shielded]:
        record_shield_step(substep, t, reals[R.dt], handles, mj, shield, env.tau_external,
                           env.human, applied)  # fmt: skip
        tau = vec(shield.work, shield.spec, S.tau)
        for i in range(tau_motor.shape[0]):
            if tau[i] != tau_motor[i]:
                mj.ctrl[env.actuators[i]] = tau[i] / env.gear[i]
    mj_step2(handles[0], handles[1])
    reals[R.time] = t + reals[R.dt]
    mj_kinematics(handles[0], handles[1])


@kernel
def _record_safety(substep, mj, ints, reals, env):
    """The true-constraint telemetry of the state physics step ``substep`` ended in."""
    clearance, h_limits = safety(mj.site_xpos, mj.xpos, env.point_site, env.point_id,
                                 env.human[0], env.radii, mj.qpos, mj.qvel, env.limits,
                                 reals[R.table])  # fmt: skip
    reals[R.min_distance] = min(reals[R.min_distance], clearance)
    reals[R.h_max] = max(reals[R.h_max], -clearance, h_limits)
    ints[L.violations] += clearance < 0.0
    ints[L.limit_violations] += h_limits > 0.0
    if ints[L.first_violation] < 0 and (clearance < 0.0 or h_limits > 0.0):
        ints[L.first_violation] = substep


@kernel
def env_substeps(handles, mj, ints, reals, env, shield):
    """Run (or resume) the physics steps of one PandaHuman-v0 env step; returns a ``Y_*``.

    Each physics step as ``PandaHumanEnv._step_mujoco_simulation`` runs it through
    ``stepping.physics_step`` with ``InvarianceShield._filter`` (when ``shielded``):
    τ_no = a ⊙ τ_max (+ g(q)) → ``mj_step1`` → contact check of the step before → push,
    τ_ext = Jᵀ f → shield kernel (``shield.compiled.kernels.shield_data``) → shield
    telemetry and premises → ctrl → ``mj_step2`` → ``mj_kinematics`` → (c, ċ, c̈) at the
    new time → true-constraint telemetry. ``Y_DONE`` after the last step; otherwise what
    Python must do first, and ``ints[L.phase]`` is where the loop resumes.

    ``handles``: (mjModel*, mjData*, scratch mjData* for g(q)); ``mj``: the live
    ``LiveArrays``; ``ints``, ``reals``: fields :data:`L`, :data:`R`; ``env``:
    :class:`PandaArrays`; ``shield``: ``ShieldArrays`` (``wrappers.loop_layout``).
    """
    handles, mj, ints, reals = borrowed(handles), borrowed(mj), borrowed(ints), borrowed(reals)
    env, shield = borrowed(env), borrowed(shield)
    n = env.actuators.shape[0]
    tau_motor, applied = np.empty(n), np.empty(shield.dofs.shape[0])
    while ints[L.substep] < ints[L.frames]:
        substep, t, phase = ints[L.substep], reals[R.time], ints[L.phase]
        if phase == P_BEGIN:
            _begin(substep, handles, mj, ints, reals, env, shield)
            phase = ints[L.phase] = P_PUSH
        if phase == P_PUSH:
            if t >= reals[R.push_end]:
                return Y_PUSH
            _apply_push(t, handles, mj, ints, reals, env)
            phase = ints[L.phase] = P_SHIELD
        for i in range(n):
            tau_motor[i] = env.tau_nominal[env.actuators[i]] * env.gear[i]
        if phase == P_SHIELD:
            if ints[L.shielded]:
                code = _shield(t, handles, mj, ints, reals, env, shield, tau_motor)
                if code != _GO_ON:
                    return code
            phase = ints[L.phase] = P_APPLY
        if phase == P_APPLY:
            _apply(substep, t, handles, mj, ints, reals, env, shield, tau_motor, applied)
            t = reals[R.time]
            phase = ints[L.phase] = P_SAFETY
        if phase == P_SAFETY:
            if reals[R.human_time] != t and not _human_at(t, ints, reals, env.segments,
                                                          env.offsets, env.human):  # fmt: skip
                return Y_HUMAN
            _record_safety(substep, mj, ints, reals, env)
            ints[L.substep] = substep + 1
            ints[L.phase] = P_BEGIN
    if ints[L.shielded] and ints[L.frames] > 0:
        record_breaks_of_step(mj, shield, ints[L.frames] - 1, reals[R.dt])
    return Y_DONE
