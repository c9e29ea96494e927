"""Stacking the rows into y^(r) = a τ + b, the Euler chain and the pseudo-input law Φ, z_c.

References: ``ConstraintSet.rows`` (a = c M⁻¹, b; eqs. (12)–(17)),
``NumpyBackend.euler_chain`` and ``PseudoInputLaw`` (Φ (22)–(23), z_c).
"""

from __future__ import annotations

import numpy as np

from safe_invariance_env._jit import kernel
from safe_invariance_env.shield.compiled.layout import HEADER, LAW_EULER, LAW_SAMPLED, SCALARS, S
from safe_invariance_env.shield.compiled.linalg import cholesky_inverse, row_norm
from safe_invariance_env.shield.compiled.registry import UNIT_ROWS
from safe_invariance_env.shield.compiled.views import mat, vec


@kernel
def stack(spec, consts, work):
    """ConstraintSet.rows: a = (c + lookahead ċ) M⁻¹, b = a (τ_ext − bias) + d (+ ‖a‖δ), and
    with a look-ahead ȧ = ċ M⁻¹, ḃ = ȧ (τ_ext − bias). False if M is not positive definite."""
    scalars = vec(consts, spec, S.scalars)
    lookahead, delta = scalars[SCALARS.lookahead], scalars[SCALARS.disturbance_bound]
    mass = mat(work, spec, S.mass)
    n = mass.shape[0]
    inverse, factor = np.empty((n, n)), np.zeros((n, n))  # locals: ``work`` holds a and c too
    if not cholesky_inverse(mass, factor, inverse):
        return False
    mat(work, spec, S.mass_inverse)[:] = inverse
    bias, tau_ext = vec(work, spec, S.bias), vec(work, spec, S.tau_external)
    drive = np.empty(n)
    for i in range(n):
        drive[i] = -bias[i] + tau_ext[i]
    c, c_dot = mat(work, spec, S.c), mat(work, spec, S.c_dot)
    a, a_dot = mat(work, spec, S.a), mat(work, spec, S.a_dot)
    b, b_dot, d = vec(work, spec, S.b), vec(work, spec, S.b_dot), vec(work, spec, S.d)
    m = b.shape[0]
    blocks = mat(spec, spec, S.blocks)
    row, row_dot = np.empty(n), np.empty(n)
    for block in range(blocks.shape[0]):  # blocks lie in row order
        kind, first = blocks[block, 0], blocks[block, 1]
        last = blocks[block + 1, 1] if block + 1 < blocks.shape[0] else m
        unit = kind >= 0 and UNIT_ROWS[kind]
        joints = spec[blocks[block, 2] + 1 :]
        for r in range(first, last):
            total = total_dot = 0.0
            if unit:  # c = s e_j, ċ = 0: a = s M⁻¹[j], ȧ = 0
                column = joints[r - first]
                for j in range(n):
                    a[r, j] = inverse[j, column] * c[r, column]
                    a_dot[r, j] = 0.0
                    total += a[r, j] * drive[j]
            else:  # M⁻¹ is symmetric: each sum reads a row of it
                for i in range(n):
                    row[i], row_dot[i] = c[r, i], c_dot[r, i]
                for j in range(n):
                    sum_c = sum_c_dot = 0.0
                    for i in range(n):
                        sum_c += inverse[j, i] * row[i]
                        sum_c_dot += inverse[j, i] * row_dot[i]
                    a_dot[r, j] = sum_c_dot
                    a[r, j] = sum_c + lookahead * sum_c_dot
                    total += a[r, j] * drive[j]
                    total_dot += sum_c_dot * drive[j]
            b_dot[r] = total_dot
            b[r] = total + d[r]
            if delta != 0.0:  # ‖a‖₂ δ: P3's unmeasured torque, Cauchy–Schwarz
                b[r] = b[r] + delta * row_norm(a, r)
    return True


@kernel
def euler_bound(y, ydot, gamma, second, dt):
    """``euler_pseudo_input``'s (w − ẏ)/Δt of one row (−y/Δt at relative degree 1), before
    the max with γ: w = −2gy / (gΔt + √(g²Δt² − 2gy)) if y ≤ 0, else −y/Δt; g = −γ."""
    first_order = -y / dt
    if not second:
        return first_order
    w_next = first_order
    if y <= 0.0:
        g = -gamma
        w_next = -2.0 * g * y / (g * dt + np.sqrt(g * g * dt * dt - 2.0 * g * y))
    return (w_next - ydot) / dt


@kernel
def _chain_and_nominal(spec, consts, work, law):
    """NumpyBackend.euler_chain (Euler law only) into y_chain, ẏ_chain, and z_no = a τ_no + b."""
    scalars = vec(consts, spec, S.scalars)
    dt, dt3 = scalars[SCALARS.dt], scalars[SCALARS.dt_cubed]
    reach, degree = vec(consts, spec, S.reach), vec(spec, spec, S.degree)
    y, ydot, d = vec(work, spec, S.y), vec(work, spec, S.ydot), vec(work, spec, S.d)
    a, a_dot = mat(work, spec, S.a), mat(work, spec, S.a_dot)
    b, b_dot = vec(work, spec, S.b), vec(work, spec, S.b_dot)
    y_law, ydot_law = vec(work, spec, S.y_chain), vec(work, spec, S.ydot_chain)
    z_nominal, tau_no = vec(work, spec, S.z_nominal), vec(work, spec, S.tau_nominal)
    n = tau_no.shape[0]
    for r in range(y.shape[0]):
        second = degree[r] == 2
        if law == LAW_EULER:
            shift = 0.5 * dt if second else 0.0
            ydot_law[r] = ydot[r] + shift * abs(d[r])
            total = 0.0
            for i in range(n):
                total += abs(a_dot[r, i]) * reach[i]
            y_law[r] = y[r] + (dt3 * (total + abs(b_dot[r])) if second else 0.0)
        else:
            y_law[r], ydot_law[r] = y[r], ydot[r]
        total = 0.0
        for i in range(n):
            total += a[r, i] * tau_no[i]
        z_nominal[r] = total + b[r]


@kernel
def _rows_finite(work, spec):
    """Whether the law's inputs (y, ẏ of the chain, a, b) are finite: the controller refuses
    non-finite rows (InvalidInputError), so the reference must run such a step."""
    y_law, ydot_law = vec(work, spec, S.y_chain), vec(work, spec, S.ydot_chain)
    a, b = mat(work, spec, S.a), vec(work, spec, S.b)
    for r in range(b.shape[0]):
        if not np.isfinite(y_law[r] + ydot_law[r] + b[r]):
            return False
        for i in range(a.shape[1]):
            if not np.isfinite(a[r, i]):
                return False
    return True


@kernel
def chain_and_law(spec, consts, work):
    """NumpyBackend.euler_chain (Euler law only), then Φ (22)–(23) and z_c per row; False
    if a row is not finite."""
    law = spec[HEADER.law]
    _chain_and_nominal(spec, consts, work, law)
    if not _rows_finite(work, spec):
        return False
    dt = vec(consts, spec, S.scalars)[SCALARS.dt]
    gamma, drift_dt = vec(consts, spec, S.gamma), vec(consts, spec, S.drift_dt)
    degree = vec(spec, spec, S.degree)
    y_law, ydot_law = vec(work, spec, S.y_chain), vec(work, spec, S.ydot_chain)
    phi, z_max = vec(work, spec, S.phi), vec(work, spec, S.z_max)
    z_nominal = vec(work, spec, S.z_nominal)
    for r in range(phi.shape[0]):
        second = degree[r] == 2
        yr, vr, g_r = y_law[r], ydot_law[r], gamma[r]
        phi[r] = yr - vr * vr / (2.0 * g_r) if second and vr > 0.0 else yr
        if law == LAW_EULER:
            z_max[r] = max(g_r, euler_bound(yr, vr, g_r, second, dt)) - drift_dt[r]
        elif law == LAW_SAMPLED:
            g = -g_r
            reach2 = 2.0 * yr + vr * dt
            root = np.sqrt(max(g * g * dt * dt - 4.0 * g * reach2, 0.0))
            w_next = -2.0 * g * reach2 / (g * dt + root) if reach2 <= 0.0 else -reach2 / dt
            z_end = (w_next - vr) / dt
            z_peak = np.inf
            if yr < 0.0 and vr > 0.0 and z_end < -vr / dt:
                z_peak = vr * vr / (2.0 * yr)
            bound = -yr / dt if not second else min(z_end, z_peak)
            z_max[r] = max(g_r, bound) - drift_dt[r]
        else:
            positive, zero = phi[r] > 0.0, phi[r] == 0.0
            if not second:
                use_gamma, use_zero = positive, zero
            else:
                use_gamma = (positive and vr >= 0.0) or (zero and vr > 0.0)
                use_zero = (zero and vr == 0.0) or (positive and vr < 0.0)
            law_value = g_r if use_gamma else (0.0 if use_zero else z_nominal[r])
            z_max[r] = law_value if phi[r] >= 0.0 else np.inf
    return True
