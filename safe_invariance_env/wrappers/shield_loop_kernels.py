"""The shield's part of a compiled env step, as numba kernels: inputs, telemetry, premises.

An env whose env step has a compiled twin (PandaHuman-v0's ``envs.panda_kernels.env_substeps``)
calls these around the shield kernel at every physics step, in the order the Python path
runs ``InvarianceShield._filter`` and ``PremiseMonitor``:

* :func:`humans_within_bounds`, :func:`humans_outside_cylinder` — the sphere premises
  (references: ``wrappers.premises.humans_within_bounds``, ``humans_outside_cylinder``);
* :func:`breaks_of_step` — what the state after a physics step tells of it: constraint
  force beyond the friction-loss bound (``PremiseMonitor.contact_in_last_step``) and the
  force residual (``PremiseMonitor.breaks_in_last_step``; :func:`predicted_momentum`,
  :func:`force_residual`);
* :func:`unmeasured_torque` — the external-torque premise (``PremiseMonitor._unmeasured_torque``);
* :func:`record_shield_step` — ``InvarianceShield._record`` and ``PremiseMonitor.before_step``;
* :func:`run_shield` — the shield kernel, with the exact chain when the loop has it;
* :func:`record_safety`, :func:`record_end_safety` — ``ConstraintSafety.record``.

``shield_ints`` / ``shield_reals`` hold the telemetry an env step accumulates (fields ``SI``,
``SR``); premise breaks are the ``BREAK_*`` bits; the arrays travel as :class:`ShieldArrays`
and :class:`LiveArrays`, by name.
"""

from __future__ import annotations

import numpy as np
from numba import types

from safe_invariance_env._jit import kernel
from safe_invariance_env.shield.compiled.kernels import (
    shield_data,
    shield_data_exact,
    state_values,
)
from safe_invariance_env.shield.compiled.layout import STATUS, TELEMETRY, S
from safe_invariance_env.shield.compiled.mujoco_api import mj_jac
from safe_invariance_env.shield.compiled.views import head, mat, ten, vec
from safe_invariance_env.wrappers.loop_layout import (
    BREAK_CONTACT,
    BREAK_EXTERNAL_TORQUE,
    BREAK_EXTERNAL_TORQUE_BUDGET,
    BREAK_HUMAN_ACCELERATION,
    BREAK_HUMAN_IN_CYLINDER,
    BREAK_INFEASIBLE,
    BREAK_INTEGRATOR,
    BREAK_UNMODELLED_FORCE,
    LATENCY_BINS,
    LATENCY_FLOOR,
    LATENCY_PER_DECADE,
    SAFETY_INTS,
    SAFETY_REALS,
    SI,
    SR,
)

_CORRECTED = 1e-9  # N·m, a correction as InvarianceShield._record counts it
_ROUND_OFF = 1e-9  # as wrappers/premises.py

#: int clock_gettime(clockid_t, struct timespec*) of the C library (POSIX).
_clock_gettime = types.ExternalFunction("clock_gettime", types.int32(types.int32, types.uint64))


@kernel
def _norm_within(x, y, z, bound):
    return np.sqrt(x * x + y * y + z * z) <= bound * (1.0 + 1e-9) + 1e-12


@kernel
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


@kernel
def humans_outside_cylinder(c, axis_x, axis_y, clearance):
    """See ``envs.premises.humans_outside_cylinder``; clearances < 0 are not declared."""
    ok = True
    for s in range(c.shape[0]):
        if clearance[s] >= 0.0:
            dx, dy = c[s, 0] - axis_x, c[s, 1] - axis_y
            ok &= np.hypot(dx, dy) >= clearance[s] - 1e-9 * (1.0 + clearance[s])
    return ok


@kernel
def clock(clock_id, timespec):
    """Seconds on clock ``clock_id`` (time.perf_counter's, CLOCK_MONOTONIC on Linux)."""
    _clock_gettime(clock_id, timespec.ctypes.data)
    return timespec[0] + 1e-9 * timespec[1]


@kernel
def record_shield_time(shield, elapsed):
    """A shielded physics step took ``elapsed`` s: the env step's sum and latest time
    (``SR.solve_time``, ``SR.last_time``) and the run's histogram and maximum
    (``LatencyHistogram.record``; its bin, ``latency.bin_of``)."""
    reals = shield.reals
    reals[SR.solve_time] += elapsed
    reals[SR.last_time] = elapsed
    index = 0
    if elapsed > LATENCY_FLOOR:
        index = min(int(LATENCY_PER_DECADE * np.log10(elapsed / LATENCY_FLOOR)), LATENCY_BINS - 1)
    shield.latency[index] += 1
    if elapsed > shield.latency_max[0]:
        shield.latency_max[0] = elapsed


@kernel
def contact_in_step(mj, dofs, friction):
    """``PremiseMonitor.contact_in_last_step``: constraint force on a controlled joint
    beyond its friction-loss bound (``friction``, N·m)."""
    qfrc_bias, qfrc_constraint = mj.qfrc_bias, mj.qfrc_constraint
    bias = 0.0
    for i in dofs:
        bias = max(bias, abs(qfrc_bias[i]))
    above = False
    for j in range(dofs.shape[0]):
        above |= abs(qfrc_constraint[dofs[j]]) > friction[j] * (1.0 + _ROUND_OFF) + _ROUND_OFF * (
            1.0 + bias
        )
    return above


@kernel
def predicted_momentum(mass, bias, qdot, tau, tau_external, dt, out):
    """See ``wrappers.premises.predicted_momentum``: M̃ q̇/Δt + τ + τ_ext − n into ``out``."""
    for i in range(out.shape[0]):
        total = 0.0
        for j in range(out.shape[0]):
            total += mass[i, j] * qdot[j]
        out[i] = total / dt + tau[i] + tau_external[i] - bias[i]


@kernel
def force_residual(mass, momentum, qdot_after, dt):
    """See ``wrappers.premises.force_residual``: (‖M̃ q̇⁺/Δt − momentum‖₂, its scale)."""
    residual = realised = predicted = 0.0
    for i in range(momentum.shape[0]):
        total = 0.0
        for j in range(momentum.shape[0]):
            total += mass[i, j] * qdot_after[j]
        total /= dt
        residual += (total - momentum[i]) * (total - momentum[i])
        realised += total * total
        predicted += momentum[i] * momentum[i]
    return np.sqrt(residual), np.sqrt(realised) + np.sqrt(predicted)


@kernel
def breaks_of_step(mj, shield, dt):
    """The premise bits the state after a physics step of Δt = ``dt`` (s) tells of it (after
    :func:`record_shield_step` kept its prediction): ``BREAK_CONTACT`` for constraint force
    beyond the friction-loss bound, ``BREAK_UNMODELLED_FORCE`` for ‖r‖₂ > δ + ‖b‖₂,
    ``BREAK_INTEGRATOR`` for q⁺ ≠ q + Δt q̇⁺ (``PremiseMonitor.breaks_in_last_step``)."""
    bits = 0
    if contact_in_step(mj, shield.dofs, shield.friction):
        bits |= BREAK_CONTACT
    n = shield.momentum.shape[0]
    qdot = np.empty(n)
    for j in range(n):
        qdot[j] = mj.qvel[shield.dofs[j]]
    residual, scale = force_residual(shield.mass, shield.momentum, qdot, dt)
    bound = shield.reals[SR.force_bound]
    if residual > bound * (1.0 + _ROUND_OFF) + _ROUND_OFF * (1.0 + scale):
        bits |= BREAK_UNMODELLED_FORCE
    for j in range(n):
        after = mj.qpos[shield.qpos_index[j]]
        if abs(after - (shield.position[j] + dt * qdot[j])) > 1e-12 * (1.0 + abs(after)):
            bits |= BREAK_INTEGRATOR
    return bits


@kernel
def record_breaks_of_step(mj, shield, substep, dt):
    """:func:`breaks_of_step` of physics step ``substep`` (Δt = ``dt``, s), recorded."""
    bits = breaks_of_step(mj, shield, dt)
    if bits & BREAK_CONTACT:
        record_break(shield.ints, substep, BREAK_CONTACT)
    if bits & BREAK_UNMODELLED_FORCE:
        record_break(shield.ints, substep, BREAK_UNMODELLED_FORCE)
    if bits & BREAK_INTEGRATOR:
        record_break(shield.ints, substep, BREAK_INTEGRATOR)


@kernel
def unmeasured_torque(handles, mj, dofs, measured, jac, jac_rotation, applied):
    """``PremiseMonitor._unmeasured_torque``: ‖applied external joint torque − τ_ext‖₂ (N·m);
    ``applied`` is scratch (n,)."""
    xfrc_applied, xipos, qfrc_applied = mj.xfrc_applied, mj.xipos, mj.qfrc_applied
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


@kernel
def record_break(shield_ints, substep, bit):
    """Premise ``bit`` broke at physics step ``substep``."""
    shield_ints[SI.broken] |= bit
    if shield_ints[SI.first_break] < 0:
        shield_ints[SI.first_break] = substep


@kernel
def record_safety(substep, y, shield):
    """``ConstraintSafety.record``: the state physics step ``substep`` ended in has row
    values ``y`` (the next step's); the true rows are y − room."""
    room, keep_out, spheres = shield.safety_room, shield.safety_keep_out, shield.safety_spheres
    ints, reals = shield.safety_ints, shield.safety_reals
    keep, other = False, False
    nearest, largest = -np.inf, -np.inf
    for r in range(room.shape[0]):
        true = y[r] - room[r]
        if keep_out[r]:
            keep = keep or true > 0.0
        else:
            other = other or true > 0.0
        if spheres[r]:
            nearest = max(nearest, true)
        largest = max(largest, true)
    ints[SAFETY_INTS.violations] += keep
    ints[SAFETY_INTS.limit_violations] += other
    if (keep or other) and ints[SAFETY_INTS.first_violation] < 0:
        ints[SAFETY_INTS.first_violation] = substep
    if nearest > -np.inf:
        reals[SAFETY_REALS.min_distance] = min(reals[SAFETY_REALS.min_distance], -nearest)
    reals[SAFETY_REALS.h_max] = max(reals[SAFETY_REALS.h_max], largest)


@kernel
def record_shield_step(substep, t, dt, handles, mj, shield, tau_external, human, applied):
    """``InvarianceShield._record`` and ``PremiseMonitor.before_step`` of this physics step
    (its shield summary in the workspace: τ_c, ‖τ_c − τ_no‖, max Φ, binding rows);
    ``applied`` is scratch (n,)."""
    spec, work, iwork, binding_mask = shield.spec, shield.work, shield.iwork, shield.binding
    dofs, bounds = shield.dofs, shield.bounds
    previous_time, previous = shield.previous_time, shield.previous
    jac, jac_rotation, shield_ints, shield_reals = (
        shield.jac, shield.jac_rotation, shield.ints, shield.reals
    )  # fmt: skip
    telemetry = vec(work, spec, S.telemetry)
    shield_ints[SI.steps] += 1
    shield_ints[SI.active] += telemetry[TELEMETRY.correction_norm] > _CORRECTED
    shield_reals[SR.correction] = max(
        shield_reals[SR.correction], telemetry[TELEMETRY.correction_norm]
    )
    shield_reals[SR.phi_max] = max(shield_reals[SR.phi_max], telemetry[TELEMETRY.phi_max])
    if shield_ints[SI.feasible] == 0:
        if shield_ints[SI.infeasible] == 0:
            shield_ints[SI.first_infeasible] = substep
        shield_ints[SI.infeasible] += 1
        record_break(shield_ints, substep, BREAK_INFEASIBLE)
    binding = vec(iwork, spec, S.status)[STATUS.binding]
    for row in head(iwork, spec, S.active_rows, binding):
        if row >= 0:
            binding_mask[row] = 1
    bound = shield_reals[SR.disturbance]
    unmeasured = unmeasured_torque(handles, mj, dofs, tau_external, jac, jac_rotation, applied)
    if unmeasured > bound * (1.0 + _ROUND_OFF) + _ROUND_OFF:
        record_break(shield_ints, substep, BREAK_EXTERNAL_TORQUE)
    budget = shield.external_budget
    for j in range(budget.shape[0]):
        if abs(tau_external[j]) > budget[j] * (1.0 + _ROUND_OFF) + _ROUND_OFF:
            record_break(shield_ints, substep, BREAK_EXTERNAL_TORQUE_BUDGET)
            break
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
        record_break(shield_ints, substep, BREAK_HUMAN_ACCELERATION)
    if not outside:
        record_break(shield_ints, substep, BREAK_HUMAN_IN_CYLINDER)
    if shield.safety_room.shape[0] and substep > 0:  # the state the previous step ended in
        record_safety(substep - 1, vec(work, spec, S.y), shield)
    mass = mat(work, spec, S.mass)
    shield.mass[:] = mass
    qdot = vec(work, spec, S.qdot)
    predicted_momentum(mass, vec(work, spec, S.bias), qdot, vec(work, spec, S.tau),
                       tau_external, dt, shield.momentum)  # fmt: skip
    shield.position[:] = vec(work, spec, S.q)


@kernel
def write_shield_inputs(spec, work, sphere_first, tau_motor, tau_external, human):
    """τ_no, τ_ext and every sphere block's (c, ċ, c̈) into the shield's workspace."""
    vec(work, spec, S.tau_nominal)[:] = tau_motor
    vec(work, spec, S.tau_external)[:] = tau_external
    centers = ten(work, spec, S.centers)
    for first in sphere_first:
        centers[:, first : first + human.shape[1], :] = human


@kernel
def write_next_centers(spec, work, sphere_first, human_next):
    """Every sphere block's (c, ċ, c̈) at t + Δt into the shield's ``work[next_centers]``."""
    centers = ten(work, spec, S.next_centers)
    for first in sphere_first:
        centers[:, first : first + human_next.shape[1], :] = human_next


@kernel
def run_shield(t, handles, mj, shield):
    """The shield kernel on the live data at time t, with the exact chain when the loop has
    it (the inputs and, for the chain, the centres at t + Δt already in the workspace);
    its status (layout.STATUS_*)."""
    live = (mj.qpos, mj.qvel, mj.qfrc_bias, mj.qfrc_passive, mj.site_xpos, mj.xpos)
    if shield.exact[0] == 0:
        return shield_data(handles, live, shield.spec, shield.consts, shield.work, shield.iwork)
    scratch = _scratch(shield)
    return shield_data_exact(handles, live, shield.scratch_handles, scratch, shield.spec,
                             shield.consts, shield.work, shield.iwork, t)  # fmt: skip


@kernel
def _scratch(shield):
    """The scratch MjData's (qpos, site_xpos, xpos), its other degrees of freedom set as
    ``MujocoHandles.scratch`` sets them."""
    if shield.scratch_live_qpos.shape[0] > 0:
        shield.scratch_qpos[:] = shield.scratch_live_qpos
    return (shield.scratch_qpos, shield.scratch_site_xpos, shield.scratch_xpos)


@kernel
def record_end_safety(substep, mj, shield):
    """``ConstraintSafety.record`` of the state the env step's last physics step
    (``substep``) ended in, as ``InvarianceShield.step`` records it
    (``TorqueShield.values_at``); the sphere centres at its time must be in
    ``work[state_centers]``."""
    scratch = _scratch(shield)
    state_values(shield.scratch_handles, scratch, mj.qpos, mj.qvel, shield.spec, shield.consts,
                 shield.work)  # fmt: skip
    record_safety(substep, vec(shield.work, shield.spec, S.state_y), shield)
