"""PandaHuman-v0's per-physics-step Python as numba kernels (compiled once, cached).

Each kernel repeats the operations of the env's numpy code in the same order, so its
results are bitwise those of the numpy code (``tests/test_panda_human_env.py`` checks):

* :func:`safety` — ``PandaHumanEnv._safety_numpy`` (clearance to the human spheres and the
  largest joint/table constraint value);
* :func:`gravity_torque` — ``robots.mujoco_model.compute_gravity`` (MuJoCo's own
  kinematics, com and RNE calls, made from compiled code);
* :func:`minimum_jerk` — ``MinimumJerkHuman._segment_numpy`` (c, ċ, c̈ on one segment);
* :func:`humans_within_bounds` — ``envs.premises.humans_within_bounds`` (the human premise).
* :func:`humans_outside_cylinder` — ``envs.premises.humans_outside_cylinder`` (the free
  cylinder).

:func:`env_substeps` runs a whole env step on them and the shield kernels. numba's cache
keys each kernel on its own file, not on the files of the kernels it calls, so the
module's caches are dropped when any kernel source changed
(:mod:`safe_invariance_env.shield.compiled.cache`).

Imported only when numba is available (see :mod:`safe_invariance_env.envs.acceleration`);
the env falls back to its numpy code otherwise.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types

from safe_invariance_env.shield.compiled.kernels import (
    H_SPHERES,
    HEADER,
    I_ACTIVE_ROWS,
    I_STATUS,
    STATUS_NOMINAL,
    STATUS_SOLVED,
    W_CENTERS,
    W_NEXT_CENTERS,
    W_TAU,
    W_TAU_EXTERNAL,
    W_TAU_NOMINAL,
    W_TELEMETRY,
    _tensor,
    _vector,
    borrowed,
    shield_data,
    shield_data_exact,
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


@njit(cache=True)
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


@njit(cache=True)
def gravity_torque(handles, qpos, scratch_qpos, scratch_qvel, out):
    """g(q) (N·m) into ``out`` on the scratch MjData ``handles[1]`` (at q̇ = 0), as
    ``compute_gravity``: kinematics, com positions and velocities, then RNE."""
    _gravity_into(handles[0], handles[1], qpos, scratch_qpos, scratch_qvel, out)


@njit(cache=True)
def _gravity_into(model, data, qpos, scratch_qpos, scratch_qvel, out):
    for i in range(qpos.shape[0]):
        scratch_qpos[i] = qpos[i]
    for i in range(scratch_qvel.shape[0]):
        scratch_qvel[i] = 0.0
    mj_kinematics(model, data)
    mj_comPos(model, data)
    mj_comVel(model, data)
    mj_rne(model, data, 0, out.ctypes.data)


@njit(cache=True)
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


@njit(cache=True)
def _norm_within(x, y, z, bound):
    return np.sqrt(x * x + y * y + z * z) <= bound * (1.0 + 1e-9) + 1e-12


@njit(cache=True)
def humans_within_bounds(c, c_dot, c_ddot, c_before, c_dot_before, consecutive, v_max, a_max, dt):
    """See ``envs.premises.humans_within_bounds``; bounds < 0 are not declared."""
    ok = True
    for s in range(c.shape[0]):
        if v_max >= 0.0:
            ok &= _norm_within(c_dot[s, 0], c_dot[s, 1], c_dot[s, 2], v_max)
        if a_max >= 0.0:
            ok &= _norm_within(c_ddot[s, 0], c_ddot[s, 1], c_ddot[s, 2], a_max)
            if consecutive:
                ok &= _norm_within(
                    c_dot[s, 0] - c_dot_before[s, 0],
                    c_dot[s, 1] - c_dot_before[s, 1],
                    c_dot[s, 2] - c_dot_before[s, 2],
                    a_max * dt,
                )
                ok &= _norm_within(
                    c[s, 0] - c_before[s, 0] - dt * c_dot_before[s, 0],
                    c[s, 1] - c_before[s, 1] - dt * c_dot_before[s, 1],
                    c[s, 2] - c_before[s, 2] - dt * c_dot_before[s, 2],
                    0.5 * a_max * dt * dt,
                )
    return ok


@njit(cache=True)
def humans_outside_cylinder(c, axis_x, axis_y, clearance):
    """See ``envs.premises.humans_outside_cylinder``; clearances < 0 are not declared."""
    ok = True
    for s in range(c.shape[0]):
        if clearance[s] >= 0.0:
            dx, dy = c[s, 0] - axis_x, c[s, 1] - axis_y
            ok &= np.hypot(dx, dy) >= clearance[s] - 1e-9 * (1.0 + clearance[s])
    return ok


@njit(cache=True)
def joint_torque_of_force(jac, force, out):
    """τ = Jᵀ f (N·m) of a force f (N) at a point with Jacobian ``jac`` (3, nv)."""
    for i in range(out.shape[0]):
        out[i] = jac[0, i] * force[0] + jac[1, i] * force[1] + jac[2, i] * force[2]


# ---- the compiled env step: frame_skip physics steps end to end ---------------------------------

# loop_ints: where the loop is, its switches and the env's integer telemetry.
L_SUBSTEP = 0  # physics step of this env step being run
L_PHASE = 1  # P_* where the loop resumes
L_FRAMES = 2  # physics steps per env step
L_SHIELDED = 3  # 1: the shield kernel filters τ
L_GRAVITY = 4  # 1: τ_nominal = a ⊙ τ_max + g(q)
L_MEASURED = 5  # 1: the push is measured, τ_ext = Jᵀ f
L_PUSH_BODY = 6  # body the current push acts on
L_SEGMENT = 7  # the human's segment found last (a hint)
L_SEGMENTS = 8  # the human's segments so far
L_VIOLATIONS = 9  # physics steps with a human sphere violated
L_LIMIT_VIOLATIONS = 10  # physics steps with a joint or table limit violated
L_FIRST_VIOLATION = 11  # first violating physics step (−1: none)
LOOP_INTS = 12
# loop_reals: time, the current push and the env's real telemetry.
R_TIME = 0  # simulation time (s), advanced as mj_step2 advances data.time
R_DT = 1  # Δt (s)
R_TABLE = 2  # table height (m)
R_PUSH_START = 3  # the current push: start and end (s), peak force (N, 3)
R_PUSH_END = 4
R_PUSH_PEAK = 5
R_MIN_DISTANCE = 8  # smallest clearance to the human spheres (m)
R_H_MAX = 9  # largest true constraint value
R_HUMAN_TIME = 10  # time of the human state in its buffer (s; NaN: none)
LOOP_REALS = 11
# shield_ints: the shield's and the premise monitor's integer telemetry.
SI_STATUS = 0  # the shield kernel's status at the latest physics step (kernels.STATUS_*)
SI_FEASIBLE = 1  # 1: the latest physics step's torque problem was feasible
SI_STEPS = 2  # shielded physics steps
SI_ACTIVE = 3  # of them corrected (‖τ_c − τ_no‖ > 1e-9 N·m)
SI_INFEASIBLE = 4  # of them infeasible
SI_FIRST_INFEASIBLE = 5  # first infeasible physics step (−1: none)
SI_BROKEN = 6  # premises broken: BREAK_* bits
SI_FIRST_BREAK = 7  # first physics step with a premise break (−1: none)
SI_CLOCK = 8  # clock id for clock_gettime (the solve time)
SHIELD_INTS = 9
# shield_reals.
SR_CORRECTION = 0  # largest ‖τ_c − τ_no‖ (N·m)
SR_PHI_MAX = 1  # largest Φ
SR_SOLVE_TIME = 2  # shield time summed over the shielded physics steps (s)
SR_STEP_START = 3  # clock at the start of the latest shield step (s)
SR_DISTURBANCE = 4  # δ (N·m)
SR_LAST_TIME = 5  # shield time of the latest physics step (s)
SHIELD_REALS = 6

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

# Premise-break bits, one per reason of envs/premises.py that the loop checks.
BREAK_CONTACT = 1
BREAK_EXTERNAL_TORQUE = 2
BREAK_HUMAN_ACCELERATION = 4
BREAK_INFEASIBLE = 8
BREAK_HUMAN_IN_CYLINDER = 16

_CORRECTED = 1e-9  # N·m, a correction as InvarianceShield._record counts it
_ROUND_OFF = 1e-9  # as envs/premises.py

#: int clock_gettime(clockid_t, struct timespec*) of the C library (POSIX).
_clock_gettime = types.ExternalFunction("clock_gettime", types.int32(types.int32, types.uint64))


@njit(cache=True)
def _clock(clock_id, timespec):
    """Seconds on clock ``clock_id`` (time.perf_counter's, CLOCK_MONOTONIC on Linux)."""
    _clock_gettime(clock_id, timespec.ctypes.data)
    return timespec[0] + 1e-9 * timespec[1]


@njit(cache=True)
def _human_at(t, ints, reals, segments, offsets, human):
    """(c, ċ, c̈) at time t into ``human`` (3, S, 3), as ``MinimumJerkHuman._evaluate``;
    False if the segments end at or before t (the human must extend first)."""
    count = ints[L_SEGMENTS]
    if count == 0 or segments[count - 1, 0] + segments[count - 1, 1] <= t:
        return False
    k = ints[L_SEGMENT]
    if k >= count or segments[k, 0] > t:
        k = 0
    while segments[k, 0] + segments[k, 1] <= t:
        k += 1
    ints[L_SEGMENT] = k
    minimum_jerk(t, segments[k, 0], segments[k, 1], segments[k, 2:5], segments[k, 5:8], offsets,
                 human[0], human[1], human[2])  # fmt: skip
    reals[R_HUMAN_TIME] = t
    return True


@njit(cache=True)
def _apply_push(t, handles, mj, ints, reals, tau_external, push_force, jac):
    """``PandaHumanEnv._apply_push``: this step's push into xfrc_applied, τ_ext = Jᵀ f."""
    xfrc_applied, xipos = mj[3], mj[4]
    xfrc_applied[:] = 0.0
    tau_external[:] = 0.0
    push_force[:] = 0.0
    start, end = reals[R_PUSH_START], reals[R_PUSH_END]
    if t < start:
        return
    phase = (t - start) / (end - start)
    profile = 0.5 * (1.0 - np.cos(2.0 * np.pi * phase))
    body = ints[L_PUSH_BODY]
    for j in range(3):
        push_force[j] = reals[R_PUSH_PEAK + j] * profile
        xfrc_applied[body, j] = push_force[j]
    if ints[L_MEASURED]:
        mj_jac(handles[0], handles[1], jac.ctypes.data, 0, xipos[body].ctypes.data, body)
        joint_torque_of_force(jac, push_force, tau_external)


@njit(cache=True)
def _contact(mj, dofs):
    """``PremiseMonitor.contact_in_last_step``: constraint force on a controlled joint."""
    qfrc_bias, qfrc_constraint = mj[7], mj[9]
    force = bias = 0.0
    for i in dofs:
        force = max(force, abs(qfrc_constraint[i]))
        bias = max(bias, abs(qfrc_bias[i]))
    return force > _ROUND_OFF * (1.0 + bias)


@njit(cache=True)
def _unmeasured_torque(handles, mj, dofs, measured, jac, jac_rotation, applied):
    """``PremiseMonitor._unmeasured_torque``: ‖applied external joint torque − τ_ext‖₂ (N·m);
    ``applied`` is scratch (n,)."""
    xfrc_applied, xipos, qfrc_applied = mj[3], mj[4], mj[10]
    for j in range(dofs.shape[0]):
        applied[j] = qfrc_applied[dofs[j]]
    for body in range(xfrc_applied.shape[0]):
        wrench = xfrc_applied[body]
        pushed = False
        for r in range(6):
            pushed |= wrench[r] != 0.0
        if not pushed:
            continue
        mj_jac(handles[0], handles[1], jac.ctypes.data, jac_rotation.ctypes.data,
               xipos[body].ctypes.data, body)  # fmt: skip
        for j in range(dofs.shape[0]):
            for r in range(3):
                applied[j] += jac[r, dofs[j]] * wrench[r] + jac_rotation[r, dofs[j]] * wrench[3 + r]
    total = 0.0
    for j in range(dofs.shape[0]):
        total += (applied[j] - measured[j]) * (applied[j] - measured[j])
    return np.sqrt(total)


@njit(cache=True)
def _break(shield_ints, substep, bit):
    shield_ints[SI_BROKEN] |= bit
    if shield_ints[SI_FIRST_BREAK] < 0:
        shield_ints[SI_FIRST_BREAK] = substep


@njit(cache=True)
def _record_shield_step(substep, t, dt, handles, mj, shield, tau_external, human, applied):
    """``InvarianceShield._record`` and ``PremiseMonitor.before_step`` of this physics step
    (its shield summary in the workspace: τ_c, ‖τ_c − τ_no‖, max Φ, binding rows);
    ``applied`` is scratch (n,)."""
    spec, work, iwork, binding_mask = shield[0], shield[2], shield[3], shield[5]
    dofs, bounds, previous_time, previous = shield[6], shield[7], shield[8], shield[9]
    jac, jac_rotation, shield_ints, shield_reals = shield[11], shield[12], shield[13], shield[14]
    telemetry = _vector(work, spec, W_TELEMETRY, 2)
    shield_ints[SI_STEPS] += 1
    shield_ints[SI_ACTIVE] += telemetry[0] > _CORRECTED
    shield_reals[SR_CORRECTION] = max(shield_reals[SR_CORRECTION], telemetry[0])
    shield_reals[SR_PHI_MAX] = max(shield_reals[SR_PHI_MAX], telemetry[1])
    if shield_ints[SI_FEASIBLE] == 0:
        if shield_ints[SI_INFEASIBLE] == 0:
            shield_ints[SI_FIRST_INFEASIBLE] = substep
        shield_ints[SI_INFEASIBLE] += 1
        _break(shield_ints, substep, BREAK_INFEASIBLE)
    binding = iwork[spec[HEADER + I_STATUS] + 4]
    for row in _vector(iwork, spec, I_ACTIVE_ROWS, binding):
        if row >= 0:
            binding_mask[row] = 1
    bound = shield_reals[SR_DISTURBANCE]
    unmeasured = _unmeasured_torque(handles, mj, dofs, tau_external, jac, jac_rotation, applied)
    if unmeasured > bound * (1.0 + _ROUND_OFF) + _ROUND_OFF:
        _break(shield_ints, substep, BREAK_EXTERNAL_TORQUE)
    within = outside = True
    for k in range(bounds.shape[0]):
        consecutive = abs(t - previous_time[k] - dt) <= 1e-9 * dt
        within &= humans_within_bounds(human[0], human[1], human[2], previous[k, 0],
                                       previous[k, 1], consecutive, bounds[k, 0], bounds[k, 1],
                                       dt)  # fmt: skip
        outside &= humans_outside_cylinder(human[0], bounds[k, 2], bounds[k, 3], bounds[k, 4:])
        previous_time[k] = t
        previous[k, 0] = human[0]
        previous[k, 1] = human[1]
    if not within:
        _break(shield_ints, substep, BREAK_HUMAN_ACCELERATION)
    if not outside:
        _break(shield_ints, substep, BREAK_HUMAN_IN_CYLINDER)


@njit(cache=True)
def _shield_inputs(spec, work, sphere_first, tau_motor, tau_external, human):
    """τ_no, τ_ext and every sphere block's (c, ċ, c̈) into the shield's workspace."""
    _vector(work, spec, W_TAU_NOMINAL, tau_motor.shape[0])[:] = tau_motor
    _vector(work, spec, W_TAU_EXTERNAL, tau_external.shape[0])[:] = tau_external
    spheres = spec[H_SPHERES]
    centers = _tensor(work, spec, W_CENTERS, 3, spheres, 3)
    for first in sphere_first:
        centers[:, first : first + human.shape[1], :] = human


@njit(cache=True)
def _next_centers(spec, work, sphere_first, human_next):
    """Every sphere block's (c, ċ, c̈) at t + Δt into the shield's W_NEXT_CENTERS."""
    spheres = spec[H_SPHERES]
    centers = _tensor(work, spec, W_NEXT_CENTERS, 3, spheres, 3)
    for first in sphere_first:
        centers[:, first : first + human_next.shape[1], :] = human_next


@njit(cache=True)
def env_substeps(handles, mj, ints, reals, env, shield):
    """Run (or resume) the physics steps of one PandaHuman-v0 env step; returns a ``Y_*``.

    Each physics step as ``PandaHumanEnv._step_mujoco_simulation`` runs it through
    ``stepping.physics_step`` with ``InvarianceShield._filter`` (when ``L_SHIELDED``):
    τ_no = a ⊙ τ_max (+ g(q)) → ``mj_step1`` → contact check of the step before → push,
    τ_ext = Jᵀ f → shield kernel (``shield.compiled.kernels.shield_data``) → shield
    telemetry and premises → ctrl → ``mj_step2`` → ``mj_kinematics`` → (c, ċ, c̈) at the
    new time → true-constraint telemetry. ``Y_DONE`` after the last step; otherwise what
    Python must do first, and ``ints[L_PHASE]`` is where the loop resumes.

    ``handles``: (mjModel*, mjData*, scratch mjData* for g(q)). ``mj``: the live MjData's
    qpos, qvel, ctrl, xfrc_applied, xipos, site_xpos, xpos, qfrc_bias, qfrc_passive,
    qfrc_constraint, qfrc_applied and the scratch's qpos, qvel. ``env``: a ⊙ τ_max, τ_no
    (nu,), τ_ext (nv,), push force (3,), Jacobian scratch (3, nv), human segments (K, 8:
    t₀, T, A, B), sphere offsets (S, 3), radii (S,), human state (3, S, 3), point_site,
    point_id, limits (3, n), actuators, gear. ``shield``: spec, consts, work, iwork, first
    sphere of each sphere block, binding-row mask, dofs, monitor bounds (K, 2: v_max,
    a_max), monitor previous time (K,) and (c, ċ) (K, 2, S, 3), timespec, two Jacobian
    scratches (3, nv), shield_ints, shield_reals, and for the exact chain
    (``kernels.exact_chain``; none: an empty first array) (mjModel*, scratch mjData*), the
    scratch's qpos, site_xpos, xpos and the human at t + Δt (3, S, 3).
    """
    handles, mj, ints, reals = borrowed(handles), borrowed(mj), borrowed(ints), borrowed(reals)
    env, shield = borrowed(env), borrowed(shield)
    qpos, qvel, ctrl, site_xpos, xpos = mj[0], mj[1], mj[2], mj[5], mj[6]
    model, data, scratch = handles[0], handles[1], handles[2]
    action, tau_nominal, tau_external, push_force, jac = env[0], env[1], env[2], env[3], env[4]
    segments, offsets, radii, human = env[5], env[6], env[7], env[8]
    point_site, point_id, limits, actuators, gear = env[9], env[10], env[11], env[12], env[13]
    spec, consts, work, iwork, sphere_first = shield[0], shield[1], shield[2], shield[3], shield[4]
    dofs, timespec, shield_ints, shield_reals = shield[6], shield[10], shield[13], shield[14]
    chain_handles, chain_scratch, human_next = shield[15], shield[16:19], shield[19]
    exact = chain_handles.shape[0] > 0
    shielded = ints[L_SHIELDED] == 1
    dt = reals[R_DT]
    n = actuators.shape[0]
    tau_motor, applied = np.empty(n), np.empty(dofs.shape[0])
    while ints[L_SUBSTEP] < ints[L_FRAMES]:
        substep, t, phase = ints[L_SUBSTEP], reals[R_TIME], ints[L_PHASE]
        if phase == P_BEGIN:
            if ints[L_GRAVITY]:
                _gravity_into(model, scratch, qpos, mj[11], mj[12], tau_nominal)
                for i in range(tau_nominal.shape[0]):
                    tau_nominal[i] = action[i] + tau_nominal[i]
            else:
                tau_nominal[:] = action
            mj_step1(model, data)
            if shielded and substep > 0 and _contact(mj, dofs):
                _break(shield_ints, substep - 1, BREAK_CONTACT)
            phase = ints[L_PHASE] = P_PUSH
        if phase == P_PUSH:
            if t >= reals[R_PUSH_END]:
                return Y_PUSH
            _apply_push(t, handles, mj, ints, reals, tau_external, push_force, jac)
            phase = ints[L_PHASE] = P_SHIELD
        for i in range(n):
            tau_motor[i] = tau_nominal[actuators[i]] * gear[i]
        if phase == P_SHIELD:
            if shielded:
                shield_reals[SR_STEP_START] = _clock(shield_ints[SI_CLOCK], timespec)
                if reals[R_HUMAN_TIME] != t and not _human_at(t, ints, reals, segments, offsets,
                                                              human):  # fmt: skip
                    return Y_HUMAN
                _shield_inputs(spec, work, sphere_first, tau_motor, tau_external, human)
                live = (qpos, qvel, mj[7], mj[8], site_xpos, xpos)
                if exact:
                    found = _human_at(t + dt, ints, reals, segments, offsets, human_next)
                    reals[R_HUMAN_TIME] = t  # ``human`` still holds the human at t
                    if not found:
                        return Y_HUMAN_NEXT
                    _next_centers(spec, work, sphere_first, human_next)
                    status = shield_data_exact(handles[:2], live, chain_handles, chain_scratch,
                                               spec, consts, work, iwork, t)  # fmt: skip
                else:
                    status = shield_data(handles[:2], live, spec, consts, work, iwork)
                shield_ints[SI_STATUS] = status
                phase = ints[L_PHASE] = P_APPLY
                if status != STATUS_NOMINAL and status != STATUS_SOLVED:
                    return Y_FALLBACK
                shield_ints[SI_FEASIBLE] = 1
                elapsed = _clock(shield_ints[SI_CLOCK], timespec) - shield_reals[SR_STEP_START]
                shield_reals[SR_SOLVE_TIME] += elapsed
                shield_reals[SR_LAST_TIME] = elapsed
            phase = ints[L_PHASE] = P_APPLY
        if phase == P_APPLY:
            ctrl[:] = tau_nominal
            if shielded:
                _record_shield_step(substep, t, dt, handles, mj, shield, tau_external, human,
                                    applied)  # fmt: skip
                tau = _vector(work, spec, W_TAU, n)
                for i in range(n):
                    if tau[i] != tau_motor[i]:
                        ctrl[actuators[i]] = tau[i] / gear[i]
            mj_step2(model, data)
            reals[R_TIME] = t = t + dt
            mj_kinematics(model, data)
            phase = ints[L_PHASE] = P_SAFETY
        if phase == P_SAFETY:
            if reals[R_HUMAN_TIME] != t and not _human_at(t, ints, reals, segments, offsets,
                                                          human):  # fmt: skip
                return Y_HUMAN
            clearance, h_limits = safety(site_xpos, xpos, point_site, point_id, human[0], radii,
                                         qpos, qvel, limits, reals[R_TABLE])  # fmt: skip
            reals[R_MIN_DISTANCE] = min(reals[R_MIN_DISTANCE], clearance)
            reals[R_H_MAX] = max(reals[R_H_MAX], -clearance, h_limits)
            ints[L_VIOLATIONS] += clearance < 0.0
            ints[L_LIMIT_VIOLATIONS] += h_limits > 0.0
            if ints[L_FIRST_VIOLATION] < 0 and (clearance < 0.0 or h_limits > 0.0):
                ints[L_FIRST_VIOLATION] = substep
            ints[L_SUBSTEP] = substep + 1
            ints[L_PHASE] = P_BEGIN
    if shielded and ints[L_FRAMES] > 0 and _contact(mj, dofs):
        _break(shield_ints, ints[L_FRAMES] - 1, BREAK_CONTACT)
    return Y_DONE


def no_shield_arrays(dofs: int, spheres: int) -> tuple[np.ndarray, ...]:
    """``env_substeps``' shield arrays for an unshielded env step (never read; the same
    types as a shield's, so that one compiled specialisation serves both)."""
    ints = np.zeros(SHIELD_INTS, dtype=np.int64)
    return (
        np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros(0), np.zeros(0, dtype=np.int64),
        np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64),
        np.zeros((0, 2)), np.zeros(0), np.zeros((0, 2, spheres, 3)),
        np.zeros(2, dtype=np.int64), np.zeros((3, dofs)), np.zeros((3, dofs)), ints,
        np.zeros(SHIELD_REALS), *no_chain_arrays(spheres),
    )  # fmt: skip


def no_chain_arrays(spheres: int) -> tuple[np.ndarray, ...]:
    """``env_substeps``' exact-chain arrays for a shield without the compiled exact chain."""
    return (
        np.zeros(0, dtype=np.uint64), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)),
        np.zeros((3, spheres, 3)),
    )  # fmt: skip
