"""The torque problem (36) in compiled code: assembly, the active-set solver, the record.

References: ``assemble_unchecked`` + ``stack_rows`` (core/torque_problem.py) and
``solve_torque_problem`` with ``solve_active_set`` (core/solvers.py: the analytic
solution (42) on guessed active sets, then Goldfarb–Idnani), with warm start.
"""

from __future__ import annotations

import numpy as np

from safe_invariance_env._jit import kernel
from safe_invariance_env.shield.compiled.layout import (
    HEADER,
    SCALARS,
    STATUS,
    STATUS_INFEASIBLE,
    STATUS_NOMINAL,
    STATUS_SOLVED,
    TELEMETRY,
    S,
)
from safe_invariance_env.shield.compiled.linalg import cholesky, cholesky_solve
from safe_invariance_env.shield.compiled.views import head, mat, shaped, vec

_CURVATURE_FLOOR = 1e-12  # as core/solvers.py _goldfarb_idnani
_BLOCKING = 1e-12
_DIVERGED = 1e9  # N·m, as core/solvers.py TORQUE_DIVERGED


@kernel
def assemble(spec, consts, work, iwork):
    """assemble_unchecked + stack_rows: C τ ≤ d from the rows with finite z_c, the extra rows
    and the finite torque bounds; tolerance and C τ_no − d. Returns (G rows, stacked rows)."""
    extra = spec[HEADER.extra_rows]
    tol = vec(consts, spec, S.scalars)[SCALARS.feasibility_tol]
    a, b, z_max = mat(work, spec, S.a), vec(work, spec, S.b), vec(work, spec, S.z_max)
    C, dvec = mat(work, spec, S.qp_c), vec(work, spec, S.qp_d)
    row_ids = vec(iwork, spec, S.row_ids)
    m, n = a.shape[0], a.shape[1]
    rows = 0
    for r in range(m):
        if np.isfinite(z_max[r]):
            for i in range(n):
                C[rows, i] = a[r, i]
            dvec[rows] = z_max[r] - b[r]
            row_ids[rows] = r
            rows += 1
    extra_g, extra_h = mat(work, spec, S.extra_g), vec(work, spec, S.extra_h)
    for e in range(extra):
        for i in range(n):
            C[rows, i] = extra_g[e, i]
        dvec[rows] = extra_h[e]
        row_ids[rows] = -1 - e
        rows += 1
    joints = vec(spec, spec, S.bound_joint)
    signs, values = vec(consts, spec, S.bound_sign), vec(consts, spec, S.bound_value)
    bounds = joints.shape[0]
    total_rows = rows + bounds
    for e in range(bounds):
        for i in range(n):
            C[rows + e, i] = 0.0
        C[rows + e, joints[e]] = signs[e]
        dvec[rows + e] = values[e]
    tolerance, nominal = vec(work, spec, S.qp_tol), vec(work, spec, S.qp_res_nominal)
    tau_no = vec(work, spec, S.tau_nominal)
    for r in range(total_rows):
        tolerance[r] = tol * (1.0 + abs(dvec[r]))
    # C τ_no − d: a τ_no + b − z_c of a row is z_nominal − z_c (z_nominal from the law),
    # s τ_no,j − bound of a torque bound; the extra rows in full.
    z_nominal = vec(work, spec, S.z_nominal)
    for r in range(rows - extra):
        nominal[r] = z_nominal[row_ids[r]] - z_max[row_ids[r]]
    for r in range(rows - extra, rows):
        total = 0.0
        for i in range(n):
            total += C[r, i] * tau_no[i]
        nominal[r] = total - dvec[r]
    for e in range(bounds):
        nominal[rows + e] = signs[e] * tau_no[joints[e]] - values[e]
    return rows, total_rows


@kernel
def _residual(C, dvec, tau, rows, out):
    """out = C τ − d on the first ``rows`` rows."""
    for r in range(rows):
        total = 0.0
        for i in range(tau.shape[0]):
            total += C[r, i] * tau[i]
        out[r] = total - dvec[r]


@kernel
def _most_violated(residual, tolerance, rows):
    """argmax(residual − tolerance), the first of equals as numpy's argmax."""
    best, value = 0, residual[0] - tolerance[0]
    for r in range(1, rows):
        excess = residual[r] - tolerance[r]
        if excess > value:
            best, value = r, excess
    return best


@kernel
def _guessed_active_set(C, dvec, tolerance, nominal, rows, tau_no, active, size, scratch,
                        tau, residual):  # fmt: skip
    """core/solvers.py ``_guessed_active_set``: (42) on the guessed ``active[:size]``,
    corrected for a few rounds. Returns the rounds (> 0), or 0 if it does not settle."""
    n = tau_no.shape[0]
    gram = shaped(scratch, n + 1, n + 1)
    factor = shaped(scratch[(n + 1) * (n + 1) :], n + 1, n + 1)
    lam = scratch[2 * (n + 1) * (n + 1) : 2 * (n + 1) * (n + 1) + n + 1]
    for rounds in range(1, 2 * n + 2):
        if size == 0 or size > n:
            return 0
        for i in range(size):
            lam[i] = nominal[active[i]]
        if size == 1:
            norm = 0.0
            for j in range(n):
                norm += C[active[0], j] * C[active[0], j]
            if norm == 0.0:  # a row no torque moves: the exact method decides
                return 0
            lam[0] = lam[0] / norm
        else:
            for i in range(size):
                for e in range(size):
                    total = 0.0
                    for j in range(n):
                        total += C[active[i], j] * C[active[e], j]
                    gram[i, e] = total
            if not cholesky(gram, size, factor):
                return 0
            cholesky_solve(factor, size, lam)
        k = 0
        for i in range(1, size):
            if lam[i] < lam[k]:
                k = i
        if lam[k] < 0.0:
            for i in range(k, size - 1):
                active[i] = active[i + 1]
            size -= 1
            continue
        for j in range(n):
            total = 0.0
            for i in range(size):
                total += lam[i] * C[active[i], j]
            tau[j] = tau_no[j] - total
        _residual(C, dvec, tau, rows, residual)
        p = _most_violated(residual, tolerance, rows)
        if residual[p] <= tolerance[p]:
            return rounds
        active[size] = p
        size += 1
    return 0


@kernel
def _step_direction(C, p, active, size, gram_inv, projected, r, direction):
    """Goldfarb–Idnani's step for adding row p: r = S⁻¹ N_Aᵀ C_p (the change of the active
    multipliers) and the primal direction C_p − N_A r; returns its squared norm."""
    n = C.shape[1]  # the scratch vectors are n + 1 long
    for i in range(size):
        total = 0.0
        for j in range(n):
            total += C[active[i], j] * C[p, j]
        projected[i] = total
    for i in range(size):
        total = 0.0
        for e in range(size):
            total += gram_inv[i, e] * projected[e]
        r[i] = total
    for j in range(n):
        total = 0.0
        for i in range(size):
            total += r[i] * C[active[i], j]
        direction[j] = C[p, j] - total
    curvature = 0.0
    for j in range(n):
        curvature += direction[j] * direction[j]
    return curvature


@kernel
def _add_row(gram_inv, r, curvature, size):
    """The bordered inverse of [[S, v], [vᵀ, s]] after row ``size`` joined the active set."""
    for i in range(size):
        for e in range(size):
            gram_inv[i, e] = gram_inv[i, e] + r[i] * r[e] / curvature
    for i in range(size):
        gram_inv[i, size] = -r[i] / curvature
        gram_inv[size, i] = -r[i] / curvature
    gram_inv[size, size] = 1.0 / curvature


@kernel
def _drop_row(gram_inv, multipliers, active, k, size):
    """The active set without its row k: the inverse by a Schur downdate, the multipliers
    and row ids moved up."""
    pivot = gram_inv[k, k]
    for i in range(size):
        for e in range(size):
            if i != k and e != k:
                gram_inv[i, e] = gram_inv[i, e] - gram_inv[i, k] * gram_inv[e, k] / pivot
    for i in range(k, size - 1):
        for e in range(size):
            gram_inv[i, e] = gram_inv[i + 1, e]
    for e in range(k, size - 1):
        for i in range(size - 1):
            gram_inv[i, e] = gram_inv[i, e + 1]
    for i in range(k, size - 1):
        multipliers[i] = multipliers[i + 1]
        active[i] = active[i + 1]


@kernel
def _goldfarb_idnani(C, dvec, tolerance, rows, tau_no, active, scratch, tau, residual):
    """core/solvers.py ``_goldfarb_idnani`` (identity Hessian). Returns the iterations, or
    −1 when a violated row cannot be met with the active ones (infeasible)."""
    n = tau_no.shape[0]
    size1 = n + 1
    base = 2 * size1 * size1
    gram_inv = shaped(scratch, size1, size1)
    multipliers = scratch[base + size1 : base + 2 * size1]
    r = scratch[base + 2 * size1 : base + 3 * size1]
    projected = scratch[base + 3 * size1 : base + 4 * size1]
    direction = scratch[base + 4 * size1 : base + 5 * size1]
    for j in range(n):
        tau[j] = tau_no[j]
    size = iterations = 0
    limit = 4 * (rows + n) + 10
    while True:
        for j in range(n):
            if not abs(tau[j]) <= _DIVERGED:  # see core/solvers.py TORQUE_DIVERGED
                return -1
        _residual(C, dvec, tau, rows, residual)
        p = _most_violated(residual, tolerance, rows)
        if residual[p] <= tolerance[p]:
            return iterations
        row_norm2 = 0.0
        for j in range(n):
            row_norm2 += C[p, j] * C[p, j]
        lam_p = 0.0
        while True:
            iterations += 1
            if iterations > limit or size > n:
                return -1
            curvature = _step_direction(C, p, active, size, gram_inv, projected, r, direction)
            full_step = np.inf
            if curvature > _CURVATURE_FLOOR * row_norm2:
                along = 0.0
                for j in range(n):
                    along += C[p, j] * tau[j]
                full_step = (along - dvec[p]) / curvature
            k, partial_step = -1, np.inf
            for i in range(size):
                if r[i] > _BLOCKING:
                    ratio = multipliers[i] / r[i]
                    if k < 0 or ratio < partial_step:
                        k, partial_step = i, ratio
            if full_step == np.inf and partial_step == np.inf:
                return -1
            step = full_step if full_step <= partial_step else partial_step
            for j in range(n):
                tau[j] -= step * direction[j]
            for i in range(size):
                multipliers[i] = multipliers[i] - step * r[i]
            if full_step <= partial_step:
                multipliers[size] = lam_p + full_step
                _add_row(gram_inv, r, curvature, size)
                active[size] = p
                size += 1
                break
            _drop_row(gram_inv, multipliers, active, k, size)
            size -= 1
            lam_p += partial_step


@kernel
def solve_stacked(C, dvec, tolerance, nominal, total_rows, tau_no, warm, active, violated,
                  scratch, tau, residual):  # fmt: skip
    """solve_torque_problem(…, "active_set", warm_start) on C τ ≤ d up to the fallback.

    ``nominal`` = C τ_no − d; ``warm`` = [stacked size (−1: none), count, rows…] is read and,
    on success, updated as the reference's WarmStart. ``active`` (n + 2), ``violated``
    (rows) and ``scratch`` (3 (n + 1)² + 5 (n + 1)) are work space. Returns (status,
    iterations): STATUS_NOMINAL, STATUS_SOLVED or STATUS_INFEASIBLE (τ, warm untouched).
    """
    n = tau_no.shape[0]
    count = 0
    for r in range(total_rows):
        if nominal[r] > tolerance[r]:
            violated[count] = r
            count += 1
    if count == 0:  # τ_no is the minimiser
        for j in range(n):
            tau[j] = tau_no[j]
        for r in range(total_rows):
            residual[r] = nominal[r]
        warm[0], warm[1] = total_rows, 0
        return STATUS_NOMINAL, 0
    found = 0
    if warm[0] == total_rows and 0 < warm[1] <= n:
        for i in range(warm[1]):
            active[i] = warm[2 + i]
        found = _guessed_active_set(C, dvec, tolerance, nominal, total_rows, tau_no, active,
                                    warm[1], scratch, tau, residual)  # fmt: skip
    if found == 0 and count <= n:
        for i in range(count):
            active[i] = violated[i]
        found = _guessed_active_set(C, dvec, tolerance, nominal, total_rows, tau_no, active,
                                    count, scratch, tau, residual)  # fmt: skip
    if found == 0:
        found = _goldfarb_idnani(C, dvec, tolerance, total_rows, tau_no, active, scratch, tau,
                                 residual)  # fmt: skip
        if found < 0:
            return STATUS_INFEASIBLE, 0
    for r in range(total_rows):
        if not residual[r] <= tolerance[r]:
            return STATUS_INFEASIBLE, 0
    binding = 0
    for r in range(total_rows):
        if residual[r] >= -tolerance[r]:
            warm[2 + binding] = r
            binding += 1
    warm[0], warm[1] = total_rows, binding
    return STATUS_SOLVED, found


@kernel
def _solve(spec, work, iwork, total_rows):
    """:func:`solve_stacked` on the workspace's stacked system; the status."""
    result, iterations = solve_stacked(
        mat(work, spec, S.qp_c),
        vec(work, spec, S.qp_d),
        vec(work, spec, S.qp_tol),
        vec(work, spec, S.qp_res_nominal),
        total_rows,
        vec(work, spec, S.tau_nominal),
        vec(iwork, spec, S.warm),
        vec(iwork, spec, S.active),
        vec(iwork, spec, S.violated),
        vec(work, spec, S.qp_scratch),
        vec(work, spec, S.tau),
        vec(work, spec, S.qp_residual),
    )
    vec(iwork, spec, S.status)[STATUS.iterations] = iterations
    return result


@kernel
def solve_and_record(spec, work, iwork, rows, total_rows):
    """:func:`_solve` on the assembled system, then ‖τ_c − τ_no‖ and the binding row ids;
    the status (also in ``iwork[status]``)."""
    status = vec(iwork, spec, S.status)
    result = _solve(spec, work, iwork, total_rows)
    status[STATUS.code] = result
    if result == STATUS_INFEASIBLE:
        return result
    tau, tau_no = vec(work, spec, S.tau), vec(work, spec, S.tau_nominal)
    correction = 0.0
    for i in range(tau.shape[0]):
        correction += (tau[i] - tau_no[i]) * (tau[i] - tau_no[i])
    vec(work, spec, S.telemetry)[TELEMETRY.correction_norm] = np.sqrt(correction)
    residual, tolerance = (
        head(work, spec, S.qp_residual, total_rows),
        head(work, spec, S.qp_tol, total_rows),
    )
    row_ids = head(iwork, spec, S.row_ids, total_rows)
    binding_ids = head(iwork, spec, S.active_rows, total_rows)
    binding = 0
    for r in range(rows):
        if residual[r] >= -tolerance[r]:
            binding_ids[binding] = row_ids[r]
            binding += 1
    status[STATUS.binding] = binding
    return result
