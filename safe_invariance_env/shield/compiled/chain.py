"""The exact-chain check of ``docs/guarantee.md`` §4 in compiled code, and row values at
a state from its kinematics alone.

Reference: ``NumpyBackend.exact_chain_step`` and ``_chain_input``: y at the predicted
q⁺ of the Euler step, Lemma 2's condition on every row's chain input, and re-solves of
(36) with the bounds lowered by the measured model error; :func:`state_values` is
``ConstraintSet.values`` at a MjData's (qpos, qvel) on the same scratch MjData.
"""

from __future__ import annotations

import numpy as np

from safe_invariance_env._jit import kernel
from safe_invariance_env.core.invariance import EXACT_CHAIN_MIN_SLOPE, EXACT_CHAIN_TOLERANCE
from safe_invariance_env.shield.compiled.law import euler_bound
from safe_invariance_env.shield.compiled.layout import (
    HISTORY,
    SCALARS,
    STATUS,
    STATUS_CHAIN_UNMET,
    STATUS_INFEASIBLE,
    STATUS_NOMINAL,
    STATUS_NOT_FINITE,
    STATUS_NOT_POSITIVE_DEFINITE,
    STATUS_SOLVED,
    S,
)
from safe_invariance_env.shield.compiled.linalg import row_norm
from safe_invariance_env.shield.compiled.mujoco_api import mj_comPos, mj_jac, mj_kinematics
from safe_invariance_env.shield.compiled.qp import assemble, solve_and_record
from safe_invariance_env.shield.compiled.reads import read_points
from safe_invariance_env.shield.compiled.registry import (
    NEXT_JACOBIANS,
    RowInputs,
    block_values,
)
from safe_invariance_env.shield.compiled.views import mat, ten, vec


@kernel
def _predicted_state(handles, qpos, spec, consts, work):
    """q⁺, v⁺ of the Euler step for τ_c (P1): q̈ = M̃⁻¹(τ_c + τ_ext − n), v⁺ = v + Δt q̈,
    q⁺ = q + Δt v⁺, written into the scratch MjData's ``qpos``; its kinematics computed."""
    dt = vec(consts, spec, S.scalars)[SCALARS.dt]
    q, qdot = vec(work, spec, S.q), vec(work, spec, S.qdot)
    inverse = mat(work, spec, S.mass_inverse)
    bias, tau_ext = vec(work, spec, S.bias), vec(work, spec, S.tau_external)
    tau = vec(work, spec, S.tau)
    q_next, qdot_next = vec(work, spec, S.next_q), vec(work, spec, S.next_qdot)
    qpos_index = vec(spec, spec, S.qpos_index)
    n = q.shape[0]
    for j in range(n):
        acceleration = 0.0
        for i in range(n):
            acceleration += inverse[j, i] * (tau[i] + tau_ext[i] - bias[i])
        qdot_next[j] = qdot[j] + dt * acceleration
        q_next[j] = q[j] + dt * qdot_next[j]
        qpos[qpos_index[j]] = q_next[j]
    mj_kinematics(handles[0], handles[1])


@kernel
def _point_jacobians(handles, spec, work, positions, jacobians):
    """J of every point at ``positions`` into ``jacobians`` (points, 3, n), on the scratch
    MjData whose kinematics are computed."""
    model, data = handles[0], handles[1]
    mj_comPos(model, data)
    jac = mat(work, spec, S.full_jac)
    dof, body = vec(spec, spec, S.dof_index), vec(spec, spec, S.point_body)
    for r in range(body.shape[0]):
        mj_jac(model, data, jac.ctypes.data, 0, positions.ctypes.data + 24 * r, body[r])
        for j in range(3):
            for i in range(dof.shape[0]):
                jacobians[r, j, i] = jac[j, dof[i]]


@kernel
def _values_need_jacobians(spec):
    """Whether some block's values need J at the evaluated state (``NEXT_JACOBIANS``)."""
    blocks = mat(spec, spec, S.blocks)
    needed = False
    for b in range(blocks.shape[0]):
        needed = needed or (blocks[b, 0] >= 0 and NEXT_JACOBIANS[blocks[b, 0]])
    return needed


@kernel
def next_outputs(handles, scratch, spec, consts, work):
    """NumpyBackend._chain_input's prediction: y_{k+1} = h(q⁺, t + Δt) of every row for τ_c.

    The points at q⁺ from ``mj_kinematics`` (and J(q⁺) from ``mj_comPos`` + ``mj_jac`` when
    a block needs it) on the scratch MjData ``handles`` = (mjModel*, mjData*), whose other
    degrees of freedom the caller has set; ``scratch`` = (qpos, site_xpos, xpos) of it. The
    sphere centres at t + Δt must be in ``work[next_centers]``.
    """
    qpos, site_xpos, xpos = scratch
    _predicted_state(handles, qpos, spec, consts, work)
    positions = mat(work, spec, S.next_positions)
    read_points(site_xpos, xpos, spec, positions)
    if _values_need_jacobians(spec):
        _point_jacobians(handles, spec, work, positions, ten(work, spec, S.next_jacobians))
    inputs = RowInputs(
        vec(work, spec, S.next_q),
        vec(work, spec, S.next_qdot),
        positions,
        ten(work, spec, S.next_jacobians),
        ten(work, spec, S.jacobian_dots),
        mat(work, spec, S.jdot_qdot),
        ten(work, spec, S.next_centers),
    )
    block_values(spec, consts, inputs, vec(work, spec, S.next_y))


@kernel
def state_values(handles, scratch, qpos, qvel, spec, consts, work):
    """y = h(q, q̇, t) of every row at a MjData's (qpos, qvel) into ``work[state_y]``: the
    state a physics step ended in, which MuJoCo has not forwarded yet (the safety
    telemetry, ``wrappers.constraint_safety``). As :func:`next_outputs`, on the scratch
    MjData (``handles``, ``scratch``) whose other degrees of freedom the caller has set;
    the sphere centres at t must be in ``work[state_centers]``."""
    scratch_qpos, site_xpos, xpos = scratch
    q, qdot = vec(work, spec, S.state_q), vec(work, spec, S.state_qdot)
    qpos_index, dof_index = vec(spec, spec, S.qpos_index), vec(spec, spec, S.dof_index)
    for j in range(q.shape[0]):
        q[j], qdot[j] = qpos[qpos_index[j]], qvel[dof_index[j]]
        scratch_qpos[qpos_index[j]] = q[j]
    mj_kinematics(handles[0], handles[1])
    positions = mat(work, spec, S.state_positions)
    read_points(site_xpos, xpos, spec, positions)
    if _values_need_jacobians(spec):
        _point_jacobians(handles, spec, work, positions, ten(work, spec, S.state_jacobians))
    inputs = RowInputs(
        q,
        qdot,
        positions,
        ten(work, spec, S.state_jacobians),
        ten(work, spec, S.jacobian_dots),
        mat(work, spec, S.jdot_qdot),
        ten(work, spec, S.state_centers),
    )
    block_values(spec, consts, inputs, vec(work, spec, S.state_y))


@kernel
def _chain_inputs(spec, consts, work):
    """z_k of every row's exact chain for τ_c (``work[chain_z]``); True if some row fails
    z_k + ‖a‖₂ δ ≤ z_c(y_k, w_k) (beyond the check's tolerance)."""
    dt = vec(consts, spec, S.scalars)[SCALARS.dt]
    degree = vec(spec, spec, S.degree)
    y, y_next = vec(work, spec, S.y), vec(work, spec, S.next_y)
    w, z = vec(work, spec, S.chain_w), vec(work, spec, S.chain_z)
    bound, robust = vec(work, spec, S.chain_bound), vec(work, spec, S.chain_robust)
    tolerance = vec(work, spec, S.chain_tol)
    failing = False
    for r in range(y.shape[0]):
        rate = (y_next[r] - y[r]) / dt
        z[r] = (rate - w[r]) / dt if degree[r] == 2 else rate
        failing = failing or z[r] + robust[r] > bound[r] + tolerance[r]
    return failing


@kernel
def _secant_extra(shortfall, previous_shortfall, bound, previous_bound):
    """core.invariance.secant_extra for one row."""
    moved = bound - previous_bound
    if not (np.isfinite(previous_shortfall) and moved < 0.0):
        return 0.0
    slope = min(max((shortfall - previous_shortfall) / moved, EXACT_CHAIN_MIN_SLOPE), 1.0)
    return shortfall * (1.0 / slope - 1.0)


@kernel
def _lower_bounds(spec, consts, work, attempt):
    """Lower every failing row's bound by its model error, the check's and the QP's
    tolerance and the secant's extra (NumpyBackend.exact_chain_step), into ``z_max``."""
    feasibility = vec(consts, spec, S.scalars)[SCALARS.feasibility_tol]
    a, b = mat(work, spec, S.a), vec(work, spec, S.b)
    bound, robust = vec(work, spec, S.chain_bound), vec(work, spec, S.chain_robust)
    tolerance, z = vec(work, spec, S.chain_tol), vec(work, spec, S.chain_z)
    z_max, tau = vec(work, spec, S.z_max), vec(work, spec, S.tau)
    previous = vec(work, spec, S.chain_previous)
    m = b.shape[0]
    for r in range(m):
        current = bound[r] if attempt == 0 else z_max[r]
        shortfall = z[r] + robust[r] - bound[r]
        if shortfall <= tolerance[r]:
            z_max[r] = current
            previous[r], previous[m + r] = current, np.nan
            continue
        predicted = b[r] - robust[r]
        for i in range(tau.shape[0]):
            predicted += a[r, i] * tau[i]
        extra = _secant_extra(shortfall, previous[m + r], current, previous[r])
        target = bound[r] - (z[r] - predicted) - tolerance[r] - extra
        lowered = target - feasibility * (1.0 + abs(target - b[r]))
        previous[r], previous[m + r] = current, shortfall
        z_max[r] = min(current, lowered)


@kernel
def _chain_bounds(spec, consts, work):
    """z_c(y_k, w_k) of the exact chain (``euler_pseudo_input``, no drift), ‖a‖₂ δ and the
    check's tolerance per row; each row's previous bound set, its shortfall unknown."""
    scalars = vec(consts, spec, S.scalars)
    dt, delta = scalars[SCALARS.dt], scalars[SCALARS.disturbance_bound]
    degree, gamma = vec(spec, spec, S.degree), vec(consts, spec, S.gamma)
    a, y, w = mat(work, spec, S.a), vec(work, spec, S.y), vec(work, spec, S.chain_w)
    bound, robust = vec(work, spec, S.chain_bound), vec(work, spec, S.chain_robust)
    tolerance, previous = vec(work, spec, S.chain_tol), vec(work, spec, S.chain_previous)
    m = y.shape[0]
    for r in range(m):
        bound[r] = max(gamma[r], euler_bound(y[r], w[r], gamma[r], degree[r] == 2, dt))
        robust[r] = row_norm(a, r) * delta if delta != 0.0 else 0.0
        tolerance[r] = EXACT_CHAIN_TOLERANCE * (1.0 + abs(bound[r]))
        previous[r], previous[m + r] = bound[r], np.nan


@kernel
def _advance_history(spec, consts, work, t):
    """w_k = (y_k − y_{k−1})/Δt if the previous sample is from t − Δt, else ẏ (degree 1:
    ẏ), into ``work[chain_w]``; y_k and t become the history."""
    dt = vec(consts, spec, S.scalars)[SCALARS.dt]
    degree = vec(spec, spec, S.degree)
    y, ydot = vec(work, spec, S.y), vec(work, spec, S.ydot)
    history, w = vec(work, spec, S.chain_history), vec(work, spec, S.chain_w)
    consecutive = history[HISTORY.set] == 1.0 and abs(t - dt - history[HISTORY.time]) <= 1e-9 * max(
        1.0, abs(t)
    )
    for r in range(y.shape[0]):
        w[r] = (y[r] - history[2 + r]) / dt if consecutive and degree[r] == 2 else ydot[r]
        history[2 + r] = y[r]
    history[HISTORY.set], history[HISTORY.time] = 1.0, t


@kernel
def exact_chain(handles, scratch, spec, consts, work, iwork, t, result):
    """NumpyBackend.exact_chain_step after ``solve_rows`` returned ``result``: τ_c is
    accepted only if every row's exact chain input meets Lemma 2's condition, else (36) is
    solved again with the bounds lowered by the measured model error; the status.

    The re-solves start cold and leave the warm start as the first solve set it, as the
    reference's do. After the shield's ``exact_chain_iterations`` re-solves that still
    fail: STATUS_CHAIN_UNMET (τ_c of the last). ``handles``, ``scratch``: the scratch
    MjData of :func:`next_outputs`.
    """
    if result in (STATUS_NOT_POSITIVE_DEFINITE, STATUS_NOT_FINITE):
        return result  # the reference runs the step, and its check keeps the history
    _advance_history(spec, consts, work, t)
    if result != STATUS_NOMINAL and result != STATUS_SOLVED:
        return result
    _chain_bounds(spec, consts, work)
    warm, kept = vec(iwork, spec, S.warm), vec(iwork, spec, S.warm_kept)
    status = vec(iwork, spec, S.status)
    iterations = int(vec(consts, spec, S.scalars)[SCALARS.chain_iterations])
    for attempt in range(iterations + 1):
        next_outputs(handles, scratch, spec, consts, work)
        if not _chain_inputs(spec, consts, work):
            return result
        if attempt == iterations:  # the model error did not settle
            break
        _lower_bounds(spec, consts, work, attempt)
        kept[:] = warm
        warm[0] = -1
        rows, total_rows = assemble(spec, consts, work, iwork)
        status[STATUS.rows], status[STATUS.stacked] = rows, total_rows
        result = solve_and_record(spec, work, iwork, rows, total_rows)
        warm[:] = kept
        if result == STATUS_INFEASIBLE:
            return result
    status[STATUS.code] = STATUS_CHAIN_UNMET
    return STATUS_CHAIN_UNMET
