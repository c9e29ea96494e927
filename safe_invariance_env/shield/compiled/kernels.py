"""The shield's per-physics-step math as numba kernels, compiled once per machine and cached.

Every kernel mirrors a reference function of the numpy backend operation by operation, so
the answers agree to round-off (matrix products sum in a different order than BLAS):

===========================  ===============================================================
kernel                       reference
===========================  ===============================================================
:func:`read_mujoco`          ``MujocoRobotModel._read`` (M + Δt D, bias, p, J, J̇, J̇q̇)
:func:`constraint_rows`      ``MovingSpheres``, ``HalfSpaces``/``Box``, ``InsideCylinder``,
                             ``JointPositionLimits``, ``JointVelocityLimits``,
                             ``CartesianSpeedLimit`` ``.rows``, eqs. (44)–(46)
:func:`solve_rows`           ``ConstraintSet.rows`` (a = c M⁻¹, b, eq. (12)–(17)),
                             ``TorqueShield._euler_chain``, ``PseudoInputLaw`` (Φ (22)–(23),
                             z_c), ``assemble_unchecked``, ``stack_rows`` and
                             ``solve_torque_problem`` with ``solve_active_set`` (analytic
                             (42) on guessed sets, then Goldfarb–Idnani), with warm start
:func:`exact_chain`          ``TorqueShield._exact_chain_step`` and ``_chain_input`` (the
                             exact chain of docs/guarantee.md §4: y at the predicted q⁺,
                             Lemma 2's check, re-solves of (36))
===========================  ===============================================================

Data travel in four flat arrays whose sections a Python ``Workspace`` lays out once:
``spec`` (int64: sizes, section offsets, the constraint blocks), ``consts`` (float64:
constants), ``work`` (float64: inputs, model state, rows, results) and ``iwork`` (int64:
warm start, row ids, status). A kernel returns a status code (``STATUS_*``); anything it
does not handle (infeasible torque problem, M not positive definite, non-finite input)
is reported, and the Python side runs the reference for it.
"""

from __future__ import annotations

import numpy as np
from numba import carray, njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from safe_invariance_env.core.invariance import (
    EXACT_CHAIN_MIN_SLOPE,
    EXACT_CHAIN_TOLERANCE,
)
from safe_invariance_env.shield.compiled.mujoco_api import (
    mj_comPos,
    mj_fullM,
    mj_jac,
    mj_jacDot,
    mj_kinematics,
)

# ---- the layout shared with workspace.py -----------------------------------------------------

# spec[0:HEADER]: sizes and switches.
H_JOINTS = 0  # n, controlled joints
H_DOFS = 1  # nv of the MjModel
H_POINTS = 2  # k, robot points
H_ROWS = 3  # m, stacked constraint rows
H_EXTRA = 4  # capacity for extra rows G τ ≤ h (Theorem 3)
H_BLOCKS = 5  # constraint blocks
H_LAW = 6  # LAW_*
H_COMPILED_QP = 7  # 1: the kernel solves (36); 0: a Python solver does
H_BOUND_ROWS = 8  # finite torque bounds (rows of the stacked system)
H_EXTRA_ROWS = 9  # extra rows given for this call (≤ H_EXTRA)
H_SPHERES = 10  # spheres of all sphere blocks
HEADER = 11
# spec[HEADER + s] is the offset of section s in its array.
(
    S_BLOCKS,  # spec: (blocks, 4) kind, first row, first index, first value
    S_DEGREE,  # spec: (m,) relative degree
    S_QPOS_INDEX,  # spec: (n,) qpos address of each joint
    S_DOF_INDEX,  # spec: (n,) dof address of each joint
    S_POINT_BODY,  # spec: (k,) body of each point
    S_POINT_SITE,  # spec: (k,) 1 if the point is a site
    S_POINT_ID,  # spec: (k,) site or body id
    S_BOUND_JOINT,  # spec: (bounds,) joint of each finite torque bound row
    C_SCALARS,  # consts: dt, lookahead, δ, feasibility tolerance, Δt³, exact-chain re-solves
    C_GAMMA,  # consts: (m,) γ
    C_DRIFT_DT,  # consts: (m,) ρ Δt
    C_REACH,  # consts: (n,) max(|τ_min|, |τ_max|)
    C_DAMPING,  # consts: (nv,) Δt D of the implicit joint damping
    C_BOUND_SIGN,  # consts: (bounds,) +1 upper, −1 lower
    C_BOUND_VALUE,  # consts: (bounds,) τ_max or −τ_min
    W_TAU_NOMINAL,  # work: (n,)
    W_TAU_EXTERNAL,  # work: (n,)
    W_CENTERS,  # work: (3, spheres, 3) c, ċ, c̈ of every sphere
    W_EXTRA_G,  # work: (extra, n)
    W_EXTRA_H,  # work: (extra,)
    W_Q,  # work: (n,)
    W_QDOT,  # work: (n,)
    W_MASS,  # work: (n, n)
    W_BIAS,  # work: (n,)
    W_POSITIONS,  # work: (k, 3)
    W_JACOBIANS,  # work: (k, 3, n)
    W_JACOBIAN_DOTS,  # work: (k, 3, n)
    W_JDOT_QDOT,  # work: (k, 3)
    W_FULL_MASS,  # work: (nv, nv) scratch
    W_FULL_JAC,  # work: (3, nv) scratch
    W_FULL_JAC_DOT,  # work: (3, nv) scratch
    W_Y,  # work: (m,)
    W_YDOT,  # work: (m,)
    W_C,  # work: (m, n)
    W_C_DOT,  # work: (m, n)
    W_D,  # work: (m,)
    W_MASS_INVERSE,  # work: (n, n)
    W_A,  # work: (m, n)
    W_A_DOT,  # work: (m, n)
    W_B,  # work: (m,)
    W_B_DOT,  # work: (m,)
    W_Y_CHAIN,  # work: (m,) y handed to the law
    W_YDOT_CHAIN,  # work: (m,) ẏ handed to the law
    W_PHI,  # work: (m,)
    W_Z_MAX,  # work: (m,)
    W_Z_NOMINAL,  # work: (m,)
    W_QP_C,  # work: (rows of (36) + bounds, n) stacked C
    W_QP_D,  # work: (rows + bounds,) stacked d
    W_QP_TOL,  # work: (rows + bounds,) tolerance
    W_QP_RES_NOMINAL,  # work: (rows + bounds,) C τ_no − d
    W_QP_RESIDUAL,  # work: (rows + bounds,) C τ − d
    W_TAU,  # work: (n,) τ_c
    W_QP_SCRATCH,  # work: 3 (n + 1)² + 5 (n + 1)
    W_TELEMETRY,  # work: ‖τ_c − τ_no‖, max Φ
    W_NEXT_CENTERS,  # work: (3, spheres, 3) c, ċ, c̈ of every sphere at t + Δt (exact chain)
    W_NEXT_Q,  # work: (n,) q⁺ of the predicted Euler step
    W_NEXT_QDOT,  # work: (n,) v⁺ of the predicted Euler step
    W_NEXT_POSITIONS,  # work: (k, 3) p(q⁺)
    W_NEXT_JACOBIANS,  # work: (k, 3, n) J(q⁺) (speed rows)
    W_NEXT_Y,  # work: (m,) y_{k+1} = h(q⁺, t + Δt)
    W_CHAIN_HISTORY,  # work: (2 + m,) 1 if set, t_{k−1}, y_{k−1}
    W_CHAIN_W,  # work: (m,) w_k = (y_k − y_{k−1})/Δt (ẏ without a previous sample)
    W_CHAIN_BOUND,  # work: (m,) z_c(y_k, w_k) of the exact chain
    W_CHAIN_Z,  # work: (m,) z_k of the exact chain for τ_c
    W_CHAIN_ROBUST,  # work: (m,) ‖a‖₂ δ
    W_CHAIN_TOL,  # work: (m,) the check's tolerance 1e-9 (1 + |z_c|)
    W_CHAIN_PREVIOUS,  # work: (2m,) each row's bound and shortfall (nan: met) one attempt ago
    I_STATUS,  # iwork: status, iterations, G rows, stacked rows, binding rows
    I_WARM,  # iwork: stacked size (−1: none), count, binding rows
    I_ROW_IDS,  # iwork: row id of each G row (invariance row, or −1 − j for extra row j)
    I_ACTIVE_ROWS,  # iwork: row ids of the G rows holding with equality
    I_SET,  # iwork: (n + 2) the working active set
    I_VIOLATED,  # iwork: rows τ_no violates
    I_WARM_KEPT,  # iwork: (2 + stacked) the warm start, kept over the exact chain's re-solves
) = range(74)
SECTIONS = 74

# Block kinds (spec[S_BLOCKS] rows).
BLOCK_PYTHON = 0  # rows written by Python (FunctionConstraint, other classes)
BLOCK_SPHERES = 1  # indices: P, S, first sphere, P point rows; values: S radii
BLOCK_HALF_SPACES = 2  # indices: P, K, P point rows; values: K normals (3), K offsets
BLOCK_JOINT_POSITION = 3  # indices: k, k joints; values: k signs, k bounds
BLOCK_JOINT_VELOCITY = 4  # indices: k, k joints; values: k signs, k bounds
BLOCK_SPEED = 5  # indices: P, P point rows; values: v_max
BLOCK_CYLINDER = 6  # indices: P, P point rows; values: axis x, axis y, radius

# Pseudo-input laws (spec[H_LAW]).
LAW_SAMPLED = 0  # sampled mode, continuous plant: _sampled_bound
LAW_EULER = 1  # sampled mode, semi-implicit Euler plant: _euler_bound_of + the Euler chain
LAW_PAPER = 2  # paper mode (26)–(33)

# Kernel results (iwork[I_STATUS]).
STATUS_NOMINAL = 0  # τ_no meets every row: τ_c = τ_no
STATUS_SOLVED = 1  # τ_c from the active-set solver, checked
STATUS_INFEASIBLE = 2  # no τ meets every row: run the slack-QP fallback
STATUS_NOT_POSITIVE_DEFINITE = 3  # M has no Cholesky factor: the reference solves with LU
STATUS_NOT_FINITE = 4  # an input or row is not finite: the reference raises the error
STATUS_PYTHON_SOLVER = 5  # rows and z_c done; a Python solver solves (36)
STATUS_CHAIN_UNMET = 6  # the exact chain still fails after its re-solves: infeasible (P4)

_COINCIDENT = 1e-9  # m, as constraints/sphere.py
_AT_REST = 1e-9  # m/s, as constraints/cartesian.py
_CURVATURE_FLOOR = 1e-12  # as core/solvers.py _goldfarb_idnani
_BLOCKING = 1e-12
_DIVERGED = 1e9  # N·m, as core/solvers.py TORQUE_DIVERGED


@intrinsic
def _pointer_at(typingctx, array, offset):
    """The address of ``array[offset]`` as a typed pointer (for :func:`numba.carray`)."""
    signature = types.CPointer(array.dtype)(array, offset)

    def codegen(context, builder, sig, args):
        data = context.make_array(sig.args[0])(context, builder, args[0]).data
        return builder.gep(data, [args[1]])

    return signature, codegen


@intrinsic
def borrowed(typingctx, value):
    """``value`` (an array, or a tuple whose arrays are replaced) without its reference
    count: numba then skips the atomic increments and decrements it makes each time an
    array is bound, passed or dropped (measured: ≈ 14 % of a shielded physics step in
    NRT_incref/NRT_decref). Only for arrays that outlive the kernel call: the caller's."""

    def strip(context, builder, array_type, array):
        view = context.make_array(array_type)(context, builder, array)
        view.meminfo = cgutils.get_null_value(view.meminfo.type)
        view.parent = cgutils.get_null_value(view.parent.type)
        return view._getvalue()

    def codegen(context, builder, sig, args):
        kind, value = sig.args[0], args[0]
        if isinstance(kind, types.Array):
            return strip(context, builder, kind, value)
        for i, item in enumerate(kind):
            if isinstance(item, types.Array):
                item_value = builder.extract_value(value, i)
                value = builder.insert_value(value, strip(context, builder, item, item_value), i)
        return value

    if isinstance(value, types.Array | types.BaseTuple):
        return value(value), codegen
    return None


# The views below are carrays over a workspace array: like ``borrowed`` arrays, they
# carry no reference count (the workspace outlives every kernel call).


@njit(cache=True)
def _vector(array, spec, section, size):
    return carray(_pointer_at(array, spec[HEADER + section]), size)


@njit(cache=True)
def _shaped(flat, rows, cols):
    """The first rows × cols entries of the contiguous ``flat`` as a C-ordered matrix view."""
    return carray(_pointer_at(flat, 0), (rows, cols))


@njit(cache=True)
def _matrix(array, spec, section, rows, cols):
    return carray(_pointer_at(array, spec[HEADER + section]), (rows, cols))


@njit(cache=True)
def _tensor(array, spec, section, first, rows, cols):
    return carray(_pointer_at(array, spec[HEADER + section]), (first, rows, cols))


# ---- MuJoCo reads ----------------------------------------------------------------------------


@njit(cache=True)
def read_mujoco(handles, mj, spec, consts, work):
    """``MujocoRobotModel._read`` on the live MjData: q, q̇, M + Δt D, bias, p, J, J̇, J̇q̇.

    ``handles`` = (mjModel*, mjData*); ``mj`` = (qpos, qvel, qfrc_bias, qfrc_passive,
    site_xpos, xpos), views of the same MjData.
    """
    qpos, qvel, qfrc_bias, qfrc_passive, site_xpos, xpos = mj
    n, nv, k = spec[H_JOINTS], spec[H_DOFS], spec[H_POINTS]
    model, data = handles[0], handles[1]
    qpos_index = _vector(spec, spec, S_QPOS_INDEX, n)
    dof = _vector(spec, spec, S_DOF_INDEX, n)
    q, qdot = _vector(work, spec, W_Q, n), _vector(work, spec, W_QDOT, n)
    for i in range(n):
        q[i] = qpos[qpos_index[i]]
        qdot[i] = qvel[dof[i]]
    full = _matrix(work, spec, W_FULL_MASS, nv, nv)
    mj_fullM(model, data, full.ctypes.data)
    damping = _vector(consts, spec, C_DAMPING, nv)
    for i in range(nv):
        full[i, i] += damping[i]
    mass, bias = _matrix(work, spec, W_MASS, n, n), _vector(work, spec, W_BIAS, n)
    for i in range(n):
        bias[i] = qfrc_bias[dof[i]] - qfrc_passive[dof[i]]
        for j in range(n):
            mass[i, j] = full[dof[i], dof[j]]
    body = _vector(spec, spec, S_POINT_BODY, k)
    is_site = _vector(spec, spec, S_POINT_SITE, k)
    ids = _vector(spec, spec, S_POINT_ID, k)
    positions = _matrix(work, spec, W_POSITIONS, k, 3)
    jacobians = _tensor(work, spec, W_JACOBIANS, k, 3, n)
    jacobian_dots = _tensor(work, spec, W_JACOBIAN_DOTS, k, 3, n)
    jdot_qdot = _matrix(work, spec, W_JDOT_QDOT, k, 3)
    jac = _matrix(work, spec, W_FULL_JAC, 3, nv)
    jac_dot = _matrix(work, spec, W_FULL_JAC_DOT, 3, nv)
    for r in range(k):
        source = site_xpos if is_site[r] else xpos
        for j in range(3):
            positions[r, j] = source[ids[r], j]
        point = positions.ctypes.data + 24 * r
        mj_jac(model, data, jac.ctypes.data, 0, point, body[r])
        mj_jacDot(model, data, jac_dot.ctypes.data, 0, point, body[r])
        for j in range(3):
            total = 0.0
            for i in range(nv):
                total += jac_dot[j, i] * qvel[i]
            jdot_qdot[r, j] = total
            for i in range(n):
                jacobians[r, j, i] = jac[j, dof[i]]
                jacobian_dots[r, j, i] = jac_dot[j, dof[i]]


# ---- constraint rows -------------------------------------------------------------------------


@njit(cache=True)
def _point_velocity(jacobians, point, qdot, out):
    """ṗ = J q̇ of one point (m/s)."""
    for j in range(3):
        total = 0.0
        for i in range(qdot.shape[0]):
            total += jacobians[point, j, i] * qdot[i]
        out[j] = total


@njit(cache=True)
def _sphere_rows(row, indices, values, centers, q_dot, jacobians, jacobian_dots, positions,
                 jdot_qdot, y, ydot, c, c_dot, d):  # fmt: skip
    """MovingSpheres.rows: y = c_r − ‖p − c_m‖, ẏ = −uᵀw, c = −uᵀJ, eq. (44)–(46).

    The 3-vectors are scalars: every array here is a view of one workspace, so values kept
    in arrays would be reloaded after each store to c.
    """
    n = q_dot.shape[0]
    count_points, count_spheres, first_sphere = indices[0], indices[1], indices[2]
    p_dot = np.empty(3)
    for pp in range(count_points):
        point = indices[3 + pp]
        _point_velocity(jacobians, point, q_dot, p_dot)
        v0, v1, v2 = p_dot[0], p_dot[1], p_dot[2]
        for s in range(count_spheres):
            sphere = first_sphere + s
            delta0 = positions[point, 0] - centers[0, sphere, 0]
            delta1 = positions[point, 1] - centers[0, sphere, 1]
            delta2 = positions[point, 2] - centers[0, sphere, 2]
            distance = np.sqrt(delta0 * delta0 + delta1 * delta1 + delta2 * delta2)
            coincident = distance < _COINCIDENT
            if coincident:  # direction undefined: +z, no curvature term
                safe, u0, u1, u2 = 1.0, 0.0, 0.0, 1.0
            else:
                safe = distance
                u0, u1, u2 = delta0 / distance, delta1 / distance, delta2 / distance
            w0 = v0 - centers[1, sphere, 0]
            w1 = v1 - centers[1, sphere, 1]
            w2 = v2 - centers[1, sphere, 2]
            u_w = u0 * w0 + u1 * w1 + u2 * w2
            curvature = 0.0
            if not coincident:
                curvature = ((w0 * w0 + w1 * w1 + w2 * w2) - u_w * u_w) / safe
            ud0, ud1, ud2 = (w0 - u_w * u0) / safe, (w1 - u_w * u1) / safe, (w2 - u_w * u2) / safe
            for i in range(n):
                j0, j1, j2 = jacobians[point, 0, i], jacobians[point, 1, i], jacobians[point, 2, i]
                jd0, jd1, jd2 = (
                    jacobian_dots[point, 0, i],
                    jacobian_dots[point, 1, i],
                    jacobian_dots[point, 2, i],
                )
                c[row, i] = -(u0 * j0 + u1 * j1 + u2 * j2)
                c_dot[row, i] = -(
                    (ud0 * j0 + ud1 * j1 + ud2 * j2) + (u0 * jd0 + u1 * jd1 + u2 * jd2)
                )
            toward = (
                u0 * (jdot_qdot[point, 0] - centers[2, sphere, 0])
                + u1 * (jdot_qdot[point, 1] - centers[2, sphere, 1])
                + u2 * (jdot_qdot[point, 2] - centers[2, sphere, 2])
            )
            d[row] = -toward - curvature
            y[row] = values[s] - distance
            ydot[row] = -u_w
            row += 1


@njit(cache=True)
def _half_space_rows(row, indices, values, q_dot, jacobians, jacobian_dots, positions,
                     jdot_qdot, y, ydot, c, c_dot, d):  # fmt: skip
    """HalfSpaces.rows: y = nᵀp − o, c = nᵀJ, d = nᵀJ̇q̇ (relative degree 2)."""
    n = q_dot.shape[0]
    count_points, count_planes = indices[0], indices[1]
    for pp in range(count_points):
        point = indices[2 + pp]
        for plane in range(count_planes):
            n0, n1, n2 = values[3 * plane], values[3 * plane + 1], values[3 * plane + 2]
            rate = 0.0
            for i in range(n):
                ci = (
                    n0 * jacobians[point, 0, i]
                    + n1 * jacobians[point, 1, i]
                    + n2 * jacobians[point, 2, i]
                )
                c[row, i] = ci
                c_dot[row, i] = (
                    n0 * jacobian_dots[point, 0, i]
                    + n1 * jacobian_dots[point, 1, i]
                    + n2 * jacobian_dots[point, 2, i]
                )
                rate += ci * q_dot[i]
            height = positions[point, 0] * n0 + positions[point, 1] * n1 + positions[point, 2] * n2
            y[row] = height - values[3 * count_planes + plane]
            ydot[row] = rate
            d[row] = jdot_qdot[point, 0] * n0 + jdot_qdot[point, 1] * n1 + jdot_qdot[point, 2] * n2
            row += 1


@njit(cache=True)
def _cylinder_rows(row, indices, values, q_dot, jacobians, jacobian_dots, positions, jdot_qdot,
                   y, ydot, c, c_dot, d):  # fmt: skip
    """InsideCylinder.rows: y = (‖Δ‖² − R²)/(2R), c = ΔᵀJ/R, d = (ΔᵀJ̇q̇ + ‖Sṗ‖²)/R,
    Δ = S(p − a)."""
    n = q_dot.shape[0]
    axis0, axis1, radius = values[0], values[1], values[2]
    scale = 1.0 / radius
    p_dot = np.empty(3)
    for pp in range(indices[0]):
        point = indices[1 + pp]
        _point_velocity(jacobians, point, q_dot, p_dot)
        v0, v1 = p_dot[0], p_dot[1]
        delta0 = positions[point, 0] - axis0
        delta1 = positions[point, 1] - axis1
        for i in range(n):
            j0, j1 = jacobians[point, 0, i], jacobians[point, 1, i]
            c[row, i] = (delta0 * j0 + delta1 * j1) * scale
            c_dot[row, i] = (
                (v0 * j0 + v1 * j1)
                + (delta0 * jacobian_dots[point, 0, i] + delta1 * jacobian_dots[point, 1, i])
            ) * scale
        toward = delta0 * jdot_qdot[point, 0] + delta1 * jdot_qdot[point, 1]
        d[row] = (toward + (v0 * v0 + v1 * v1)) * scale
        y[row] = ((delta0 * delta0 + delta1 * delta1) - radius * radius) * 0.5 * scale
        ydot[row] = (delta0 * v0 + delta1 * v1) * scale
        row += 1


@njit(cache=True)
def _joint_rows(row, indices, values, position, q, q_dot, y, ydot, c, c_dot, d):
    """JointPositionLimits (y = s q_j − bound, r = 2) or JointVelocityLimits (y = s q̇_j −
    bound, r = 1) rows: c = s e_j, d = 0."""
    count = indices[0]
    for r in range(count):
        joint, sign, bound = indices[1 + r], values[r], values[count + r]
        for i in range(c.shape[1]):
            c[row, i] = 0.0
            c_dot[row, i] = 0.0
        c[row, joint] = sign
        if position:
            y[row] = sign * q[joint] - bound
            ydot[row] = sign * q_dot[joint]
        else:
            y[row] = sign * q_dot[joint] - bound
            ydot[row] = 0.0
        d[row] = 0.0
        row += 1


@njit(cache=True)
def _speed_rows(row, indices, values, q_dot, jacobians, jdot_qdot, y, ydot, c, c_dot, d):
    """CartesianSpeedLimit.rows: y = ‖ṗ‖ − v_max, c = ûᵀJ, d = ûᵀJ̇q̇ (relative degree 1)."""
    n = q_dot.shape[0]
    p_dot = np.empty(3)
    for pp in range(indices[0]):
        point = indices[1 + pp]
        _point_velocity(jacobians, point, q_dot, p_dot)
        speed = np.sqrt(p_dot[0] * p_dot[0] + p_dot[1] * p_dot[1] + p_dot[2] * p_dot[2])
        scale = speed if speed >= _AT_REST else 1.0
        moving = speed >= _AT_REST
        u0 = p_dot[0] / scale if moving else 0.0
        u1 = p_dot[1] / scale if moving else 0.0
        u2 = p_dot[2] / scale if moving else 0.0
        for i in range(n):
            c[row, i] = (
                u0 * jacobians[point, 0, i]
                + u1 * jacobians[point, 1, i]
                + u2 * jacobians[point, 2, i]
            )
            c_dot[row, i] = 0.0
        d[row] = u0 * jdot_qdot[point, 0] + u1 * jdot_qdot[point, 1] + u2 * jdot_qdot[point, 2]
        y[row] = speed - values[0]
        ydot[row] = 0.0
        row += 1


@njit(cache=True)
def constraint_rows(spec, consts, work):
    """y, ẏ, c, ċ, d of every compiled block from the model state in ``work``."""
    n, k, m = spec[H_JOINTS], spec[H_POINTS], spec[H_ROWS]
    q, q_dot = _vector(work, spec, W_Q, n), _vector(work, spec, W_QDOT, n)
    positions = _matrix(work, spec, W_POSITIONS, k, 3)
    jacobians = _tensor(work, spec, W_JACOBIANS, k, 3, n)
    jacobian_dots = _tensor(work, spec, W_JACOBIAN_DOTS, k, 3, n)
    jdot_qdot = _matrix(work, spec, W_JDOT_QDOT, k, 3)
    y, ydot, d = (
        _vector(work, spec, W_Y, m),
        _vector(work, spec, W_YDOT, m),
        _vector(work, spec, W_D, m),
    )
    c, c_dot = _matrix(work, spec, W_C, m, n), _matrix(work, spec, W_C_DOT, m, n)
    centers = _tensor(work, spec, W_CENTERS, 3, spec[H_SPHERES], 3)
    blocks = _matrix(spec, spec, S_BLOCKS, spec[H_BLOCKS], 4)
    for b in range(blocks.shape[0]):
        kind, row = blocks[b, 0], blocks[b, 1]
        indices, values = spec[blocks[b, 2] :], consts[blocks[b, 3] :]
        if kind == BLOCK_SPHERES:
            _sphere_rows(row, indices, values, centers, q_dot, jacobians, jacobian_dots,
                         positions, jdot_qdot, y, ydot, c, c_dot, d)  # fmt: skip
        elif kind == BLOCK_HALF_SPACES:
            _half_space_rows(row, indices, values, q_dot, jacobians, jacobian_dots, positions,
                             jdot_qdot, y, ydot, c, c_dot, d)  # fmt: skip
        elif kind in (BLOCK_JOINT_POSITION, BLOCK_JOINT_VELOCITY):
            _joint_rows(row, indices, values, kind == BLOCK_JOINT_POSITION, q, q_dot, y, ydot,
                        c, c_dot, d)  # fmt: skip
        elif kind == BLOCK_SPEED:
            _speed_rows(row, indices, values, q_dot, jacobians, jdot_qdot, y, ydot, c, c_dot, d)
        elif kind == BLOCK_CYLINDER:
            _cylinder_rows(row, indices, values, q_dot, jacobians, jacobian_dots, positions,
                           jdot_qdot, y, ydot, c, c_dot, d)  # fmt: skip


# ---- small dense linear algebra --------------------------------------------------------------


@njit(cache=True)
def _cholesky_inverse(matrix, factor, out):
    """out = matrix⁻¹ = L⁻ᵀ L⁻¹ of a symmetric positive definite matrix (L Lᵀ); False if
    not PD. ``factor`` receives L, then L⁻¹ in place (lower triangles)."""
    n = matrix.shape[0]
    if not _cholesky(matrix, n, factor):
        return False
    for j in range(n):  # L⁻¹ by columns in place of L (later columns read only columns > j)
        reciprocal = 1.0 / factor[j, j]
        for i in range(j + 1, n):
            total = -factor[i, j] * reciprocal
            for p in range(j + 1, i):
                total -= factor[i, p] * factor[p, j]
            factor[i, j] = total / factor[i, i]
        factor[j, j] = reciprocal
    for i in range(n):
        for j in range(i + 1):
            total = 0.0
            for p in range(i, n):
                total += factor[p, i] * factor[p, j]
            out[i, j] = total
            out[j, i] = total
    return True


@njit(cache=True)
def _cholesky(matrix, size, factor):
    """Lower factor L of the leading size × size block, L Lᵀ = matrix; False if not PD."""
    for j in range(size):
        pivot = matrix[j, j]
        for p in range(j):
            pivot -= factor[j, p] * factor[j, p]
        if not pivot > 0.0:
            return False
        factor[j, j] = np.sqrt(pivot)
        for i in range(j + 1, size):
            total = matrix[i, j]
            for p in range(j):
                total -= factor[i, p] * factor[j, p]
            factor[i, j] = total / factor[j, j]
    return True


@njit(cache=True)
def _cholesky_solve(factor, size, rhs):
    """rhs ← (L Lᵀ)⁻¹ rhs on the leading size entries."""
    for i in range(size):
        total = rhs[i]
        for p in range(i):
            total -= factor[i, p] * rhs[p]
        rhs[i] = total / factor[i, i]
    for i in range(size - 1, -1, -1):
        total = rhs[i]
        for p in range(i + 1, size):
            total -= factor[p, i] * rhs[p]
        rhs[i] = total / factor[i, i]


# ---- stacking, the Euler chain and the pseudo-input law ---------------------------------------


@njit(cache=True)
def _stack(spec, consts, work):
    """ConstraintSet.rows: a = (c + lookahead ċ) M⁻¹, b = a (τ_ext − bias) + d (+ ‖a‖δ), and
    with a look-ahead ȧ = ċ M⁻¹, ḃ = ȧ (τ_ext − bias). False if M is not positive definite."""
    n, m = spec[H_JOINTS], spec[H_ROWS]
    lookahead, delta = consts[spec[HEADER + C_SCALARS] + 1], consts[spec[HEADER + C_SCALARS] + 2]
    inverse, factor = np.empty((n, n)), np.zeros((n, n))  # locals: ``work`` holds a and c too
    if not _cholesky_inverse(_matrix(work, spec, W_MASS, n, n), factor, inverse):
        return False
    _matrix(work, spec, W_MASS_INVERSE, n, n)[:] = inverse
    bias, tau_ext = _vector(work, spec, W_BIAS, n), _vector(work, spec, W_TAU_EXTERNAL, n)
    drive = np.empty(n)
    for i in range(n):
        drive[i] = -bias[i] + tau_ext[i]
    c, c_dot = _matrix(work, spec, W_C, m, n), _matrix(work, spec, W_C_DOT, m, n)
    a, a_dot = _matrix(work, spec, W_A, m, n), _matrix(work, spec, W_A_DOT, m, n)
    b, b_dot, d = (
        _vector(work, spec, W_B, m),
        _vector(work, spec, W_B_DOT, m),
        _vector(work, spec, W_D, m),
    )
    blocks = _matrix(spec, spec, S_BLOCKS, spec[H_BLOCKS], 4)
    row, row_dot = np.empty(n), np.empty(n)
    for block in range(blocks.shape[0]):  # blocks lie in row order
        kind, first = blocks[block, 0], blocks[block, 1]
        last = blocks[block + 1, 1] if block + 1 < blocks.shape[0] else m
        joint_rows = kind in (BLOCK_JOINT_POSITION, BLOCK_JOINT_VELOCITY)
        joints = spec[blocks[block, 2] + 1 :]
        for r in range(first, last):
            total = total_dot = 0.0
            if joint_rows:  # c = s e_j, ċ = 0: a = s M⁻¹[j], ȧ = 0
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
                b[r] = b[r] + delta * _row_norm(a, r)
    return True


@njit(cache=True)
def _row_norm(a, r):
    """‖a[r]‖₂."""
    norm = 0.0
    for i in range(a.shape[1]):
        norm += a[r, i] * a[r, i]
    return np.sqrt(norm)


@njit(cache=True)
def _euler_bound(y, ydot, gamma, second, dt):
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


@njit(cache=True)
def _chain_and_law(spec, consts, work):
    """TorqueShield._euler_chain (Euler law only), then Φ (22)–(23) and z_c per row."""
    n, m, law = spec[H_JOINTS], spec[H_ROWS], spec[H_LAW]
    scalars = _vector(consts, spec, C_SCALARS, 5)
    dt, dt3 = scalars[0], scalars[4]
    gamma, drift_dt = _vector(consts, spec, C_GAMMA, m), _vector(consts, spec, C_DRIFT_DT, m)
    reach = _vector(consts, spec, C_REACH, n)
    degree = _vector(spec, spec, S_DEGREE, m)
    y, ydot, d = (
        _vector(work, spec, W_Y, m),
        _vector(work, spec, W_YDOT, m),
        _vector(work, spec, W_D, m),
    )
    a, a_dot = _matrix(work, spec, W_A, m, n), _matrix(work, spec, W_A_DOT, m, n)
    b, b_dot = _vector(work, spec, W_B, m), _vector(work, spec, W_B_DOT, m)
    y_law, ydot_law = _vector(work, spec, W_Y_CHAIN, m), _vector(work, spec, W_YDOT_CHAIN, m)
    phi, z_max = _vector(work, spec, W_PHI, m), _vector(work, spec, W_Z_MAX, m)
    z_nominal = _vector(work, spec, W_Z_NOMINAL, m)
    tau_no = _vector(work, spec, W_TAU_NOMINAL, n)
    for r in range(m):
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
    for r in range(m):  # the controller refuses non-finite rows (InvalidInputError)
        if not np.isfinite(y_law[r] + ydot_law[r] + b[r]):
            return False
        for i in range(n):
            if not np.isfinite(a[r, i]):
                return False
    for r in range(m):
        second = degree[r] == 2
        yr, vr, g_r = y_law[r], ydot_law[r], gamma[r]
        phi[r] = yr - vr * vr / (2.0 * g_r) if second and vr > 0.0 else yr
        if law == LAW_EULER:
            z_max[r] = max(g_r, _euler_bound(yr, vr, g_r, second, dt)) - drift_dt[r]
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


# ---- the torque problem (36) -------------------------------------------------------------------


@njit(cache=True)
def _assemble(spec, consts, work, iwork):
    """assemble_unchecked + stack_rows: C τ ≤ d from the rows with finite z_c, the extra rows
    and the finite torque bounds; tolerance and C τ_no − d. Returns (G rows, stacked rows)."""
    n, m = spec[H_JOINTS], spec[H_ROWS]
    extra, bounds = spec[H_EXTRA_ROWS], spec[H_BOUND_ROWS]
    capacity = m + spec[H_EXTRA] + bounds
    tol = consts[spec[HEADER + C_SCALARS] + 3]
    a, b = _matrix(work, spec, W_A, m, n), _vector(work, spec, W_B, m)
    z_max = _vector(work, spec, W_Z_MAX, m)
    C, dvec = _matrix(work, spec, W_QP_C, capacity, n), _vector(work, spec, W_QP_D, capacity)
    row_ids = _vector(iwork, spec, I_ROW_IDS, capacity)
    rows = 0
    for r in range(m):
        if np.isfinite(z_max[r]):
            for i in range(n):
                C[rows, i] = a[r, i]
            dvec[rows] = z_max[r] - b[r]
            row_ids[rows] = r
            rows += 1
    extra_g, extra_h = (
        _matrix(work, spec, W_EXTRA_G, spec[H_EXTRA], n),
        _vector(work, spec, W_EXTRA_H, spec[H_EXTRA]),
    )
    for e in range(extra):
        for i in range(n):
            C[rows, i] = extra_g[e, i]
        dvec[rows] = extra_h[e]
        row_ids[rows] = -1 - e
        rows += 1
    joints = _vector(spec, spec, S_BOUND_JOINT, bounds)
    signs, values = (
        _vector(consts, spec, C_BOUND_SIGN, bounds),
        _vector(consts, spec, C_BOUND_VALUE, bounds),
    )
    total_rows = rows + bounds
    for e in range(bounds):
        for i in range(n):
            C[rows + e, i] = 0.0
        C[rows + e, joints[e]] = signs[e]
        dvec[rows + e] = values[e]
    tolerance = _vector(work, spec, W_QP_TOL, capacity)
    nominal = _vector(work, spec, W_QP_RES_NOMINAL, capacity)
    tau_no = _vector(work, spec, W_TAU_NOMINAL, n)
    for r in range(total_rows):
        tolerance[r] = tol * (1.0 + abs(dvec[r]))
    # C τ_no − d: a τ_no + b − z_c of a row is z_nominal − z_c (z_nominal from the law),
    # s τ_no,j − bound of a torque bound; the extra rows in full.
    z_nominal = _vector(work, spec, W_Z_NOMINAL, m)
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


@njit(cache=True)
def _residual(C, dvec, tau, rows, out):
    """out = C τ − d on the first ``rows`` rows."""
    for r in range(rows):
        total = 0.0
        for i in range(tau.shape[0]):
            total += C[r, i] * tau[i]
        out[r] = total - dvec[r]


@njit(cache=True)
def _most_violated(residual, tolerance, rows):
    """argmax(residual − tolerance), the first of equals as numpy's argmax."""
    best, value = 0, residual[0] - tolerance[0]
    for r in range(1, rows):
        excess = residual[r] - tolerance[r]
        if excess > value:
            best, value = r, excess
    return best


@njit(cache=True)
def _guessed_active_set(C, dvec, tolerance, nominal, rows, tau_no, active, size, scratch,
                        tau, residual):  # fmt: skip
    """core/solvers.py ``_guessed_active_set``: (42) on the guessed ``active[:size]``,
    corrected for a few rounds. Returns the rounds (> 0), or 0 if it does not settle."""
    n = tau_no.shape[0]
    gram = _shaped(scratch, n + 1, n + 1)
    factor = _shaped(scratch[(n + 1) * (n + 1) :], n + 1, n + 1)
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
            if not _cholesky(gram, size, factor):
                return 0
            _cholesky_solve(factor, size, lam)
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


@njit(cache=True)
def _goldfarb_idnani(C, dvec, tolerance, rows, tau_no, active, scratch, tau, residual):
    """core/solvers.py ``_goldfarb_idnani`` (identity Hessian). Returns the iterations, or
    −1 when a violated row cannot be met with the active ones (infeasible)."""
    n = tau_no.shape[0]
    size1 = n + 1
    gram_inv = _shaped(scratch, size1, size1)
    multipliers = scratch[2 * size1 * size1 + size1 : 2 * size1 * size1 + 2 * size1]
    r = scratch[2 * size1 * size1 + 2 * size1 : 2 * size1 * size1 + 3 * size1]
    projected = scratch[2 * size1 * size1 + 3 * size1 : 2 * size1 * size1 + 4 * size1]
    direction = scratch[2 * size1 * size1 + 4 * size1 : 2 * size1 * size1 + 5 * size1]
    for j in range(n):
        tau[j] = tau_no[j]
    size = 0
    iterations = 0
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
            if full_step <= partial_step:
                for j in range(n):
                    tau[j] -= full_step * direction[j]
                for i in range(size):
                    multipliers[i] = multipliers[i] - full_step * r[i]
                multipliers[size] = lam_p + full_step
                for i in range(size):  # bordered inverse of [[S, v], [vᵀ, s]]
                    for e in range(size):
                        gram_inv[i, e] = gram_inv[i, e] + r[i] * r[e] / curvature
                for i in range(size):
                    gram_inv[i, size] = -r[i] / curvature
                    gram_inv[size, i] = -r[i] / curvature
                gram_inv[size, size] = 1.0 / curvature
                active[size] = p
                size += 1
                break
            for j in range(n):
                tau[j] -= partial_step * direction[j]
            for i in range(size):
                multipliers[i] = multipliers[i] - partial_step * r[i]
            pivot = gram_inv[k, k]
            for i in range(size):  # inverse without row and column k (Schur downdate)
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
            size -= 1
            lam_p += partial_step


@njit(cache=True)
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


@njit(cache=True)
def _solve(spec, work, iwork, total_rows):
    """:func:`solve_stacked` on the workspace's stacked system; the status."""
    n = spec[H_JOINTS]
    capacity = spec[H_ROWS] + spec[H_EXTRA] + spec[H_BOUND_ROWS]
    result, iterations = solve_stacked(
        _matrix(work, spec, W_QP_C, capacity, n),
        _vector(work, spec, W_QP_D, capacity),
        _vector(work, spec, W_QP_TOL, capacity),
        _vector(work, spec, W_QP_RES_NOMINAL, capacity),
        total_rows,
        _vector(work, spec, W_TAU_NOMINAL, n),
        _vector(iwork, spec, I_WARM, 2 + capacity),
        _vector(iwork, spec, I_SET, n + 2),
        _vector(iwork, spec, I_VIOLATED, capacity),
        _vector(work, spec, W_QP_SCRATCH, 3 * (n + 1) * (n + 1) + 5 * (n + 1)),
        _vector(work, spec, W_TAU, n),
        _vector(work, spec, W_QP_RESIDUAL, capacity),
    )
    iwork[spec[HEADER + I_STATUS] + 1] = iterations
    return result


@njit(cache=True)
def solve_rows(spec, consts, work, iwork):
    """Rows → a, b → Euler chain → Φ, z_c → (36) → τ_c, and the telemetry; the status.

    The rows (y, ẏ, c, ċ, d) and the model state must be in ``work``.
    """
    n, m = spec[H_JOINTS], spec[H_ROWS]
    status = _vector(iwork, spec, I_STATUS, 6)
    status[1] = 0
    tau_no, tau_ext = _vector(work, spec, W_TAU_NOMINAL, n), _vector(work, spec, W_TAU_EXTERNAL, n)
    centers = _vector(work, spec, W_CENTERS, 9 * spec[H_SPHERES])
    inputs = 0.0
    for i in range(n):
        inputs += tau_no[i] + tau_ext[i]
    for i in range(centers.shape[0]):
        inputs += centers[i]
    if not np.isfinite(inputs):  # the reference raises the error for the culprit
        status[0] = STATUS_NOT_FINITE
        return STATUS_NOT_FINITE
    if not _stack(spec, consts, work):
        status[0] = STATUS_NOT_POSITIVE_DEFINITE
        return STATUS_NOT_POSITIVE_DEFINITE
    if not _chain_and_law(spec, consts, work):
        status[0] = STATUS_NOT_FINITE
        return STATUS_NOT_FINITE
    phi = _vector(work, spec, W_PHI, m)
    telemetry = _vector(work, spec, W_TELEMETRY, 2)
    telemetry[1] = -np.inf
    for r in range(m):
        telemetry[1] = max(telemetry[1], phi[r])
    rows, total_rows = _assemble(spec, consts, work, iwork)
    status[2], status[3] = rows, total_rows
    if spec[H_COMPILED_QP] == 0:
        status[0] = STATUS_PYTHON_SOLVER
        return STATUS_PYTHON_SOLVER
    return _solve_and_record(spec, work, iwork, rows, total_rows)


@njit(cache=True)
def _solve_and_record(spec, work, iwork, rows, total_rows):
    """:func:`_solve` on the assembled system, then ‖τ_c − τ_no‖ and the binding row ids;
    the status (also in iwork[I_STATUS])."""
    n = spec[H_JOINTS]
    status = _vector(iwork, spec, I_STATUS, 6)
    result = _solve(spec, work, iwork, total_rows)
    status[0] = result
    if result == STATUS_INFEASIBLE:
        return result
    tau, tau_no = _vector(work, spec, W_TAU, n), _vector(work, spec, W_TAU_NOMINAL, n)
    correction = 0.0
    for i in range(n):
        correction += (tau[i] - tau_no[i]) * (tau[i] - tau_no[i])
    _vector(work, spec, W_TELEMETRY, 2)[0] = np.sqrt(correction)
    residual = _vector(work, spec, W_QP_RESIDUAL, total_rows)
    tolerance = _vector(work, spec, W_QP_TOL, total_rows)
    row_ids = _vector(iwork, spec, I_ROW_IDS, total_rows)
    binding_ids = _vector(iwork, spec, I_ACTIVE_ROWS, total_rows)
    binding = 0
    for r in range(rows):
        if residual[r] >= -tolerance[r]:
            binding_ids[binding] = row_ids[r]
            binding += 1
    status[4] = binding
    return result


@njit(cache=True)
def shield_data(handles, mj, spec, consts, work, iwork):
    """One whole shield step on a live MjData after ``mj_step1``: reads, rows, solve.

    Only valid when every block is compiled (no Python rows, no extra rows).
    """
    read_mujoco(handles, mj, spec, consts, work)
    constraint_rows(spec, consts, work)
    return solve_rows(spec, consts, work, iwork)


# ---- the exact chain (docs/guarantee.md §4) ---------------------------------------------------


@njit(cache=True)
def _next_outputs(handles, scratch, spec, consts, work):
    """TorqueShield._chain_input's prediction: y_{k+1} = h(q⁺, t + Δt) of every row for τ_c.

    q̈ = M̃⁻¹(τ_c + τ_ext − n), v⁺ = v + Δt q̈, q⁺ = q + Δt v⁺ (the Euler step of P1); the
    points at q⁺ from ``mj_kinematics`` (and J(q⁺) from ``mj_comPos`` + ``mj_jac`` when a
    speed row needs it) on the scratch MjData ``handles`` = (mjModel*, mjData*), whose
    other degrees of freedom the caller has set; ``scratch`` = (qpos, site_xpos, xpos) of
    it. The sphere centres at t + Δt must be in W_NEXT_CENTERS.
    """
    qpos, site_xpos, xpos = scratch
    n, nv, k, m = spec[H_JOINTS], spec[H_DOFS], spec[H_POINTS], spec[H_ROWS]
    model, data = handles[0], handles[1]
    dt = consts[spec[HEADER + C_SCALARS]]
    q, qdot = _vector(work, spec, W_Q, n), _vector(work, spec, W_QDOT, n)
    inverse = _matrix(work, spec, W_MASS_INVERSE, n, n)
    bias, tau_ext = _vector(work, spec, W_BIAS, n), _vector(work, spec, W_TAU_EXTERNAL, n)
    tau = _vector(work, spec, W_TAU, n)
    q_next, qdot_next = _vector(work, spec, W_NEXT_Q, n), _vector(work, spec, W_NEXT_QDOT, n)
    qpos_index = _vector(spec, spec, S_QPOS_INDEX, n)
    for j in range(n):
        acceleration = 0.0
        for i in range(n):
            acceleration += inverse[j, i] * (tau[i] + tau_ext[i] - bias[i])
        qdot_next[j] = qdot[j] + dt * acceleration
        q_next[j] = q[j] + dt * qdot_next[j]
        qpos[qpos_index[j]] = q_next[j]
    mj_kinematics(model, data)
    body = _vector(spec, spec, S_POINT_BODY, k)
    is_site = _vector(spec, spec, S_POINT_SITE, k)
    ids = _vector(spec, spec, S_POINT_ID, k)
    positions = _matrix(work, spec, W_NEXT_POSITIONS, k, 3)
    for r in range(k):
        source = site_xpos if is_site[r] else xpos
        for j in range(3):
            positions[r, j] = source[ids[r], j]
    blocks = _matrix(spec, spec, S_BLOCKS, spec[H_BLOCKS], 4)
    jacobians = _tensor(work, spec, W_NEXT_JACOBIANS, k, 3, n)
    speed_rows = False
    for b in range(blocks.shape[0]):
        speed_rows = speed_rows or blocks[b, 0] == BLOCK_SPEED
    if speed_rows:
        mj_comPos(model, data)
        jac = _matrix(work, spec, W_FULL_JAC, 3, nv)
        dof = _vector(spec, spec, S_DOF_INDEX, n)
        for r in range(k):
            mj_jac(model, data, jac.ctypes.data, 0, positions.ctypes.data + 24 * r, body[r])
            for j in range(3):
                for i in range(n):
                    jacobians[r, j, i] = jac[j, dof[i]]
    centers = _tensor(work, spec, W_NEXT_CENTERS, 3, spec[H_SPHERES], 3)
    y = _vector(work, spec, W_NEXT_Y, m)
    p_dot = np.empty(3)
    for b in range(blocks.shape[0]):
        kind, row = blocks[b, 0], blocks[b, 1]
        indices, values = spec[blocks[b, 2] :], consts[blocks[b, 3] :]
        if kind == BLOCK_SPHERES:  # y = c_r − ‖p − c_m‖
            for pp in range(indices[0]):
                point = indices[3 + pp]
                for s in range(indices[1]):
                    sphere = indices[2] + s
                    delta0 = positions[point, 0] - centers[0, sphere, 0]
                    delta1 = positions[point, 1] - centers[0, sphere, 1]
                    delta2 = positions[point, 2] - centers[0, sphere, 2]
                    y[row] = values[s] - np.sqrt(
                        delta0 * delta0 + delta1 * delta1 + delta2 * delta2
                    )
                    row += 1
        elif kind == BLOCK_HALF_SPACES:  # y = nᵀp − o
            planes = indices[1]
            for pp in range(indices[0]):
                point = indices[2 + pp]
                for plane in range(planes):
                    height = (
                        positions[point, 0] * values[3 * plane]
                        + positions[point, 1] * values[3 * plane + 1]
                        + positions[point, 2] * values[3 * plane + 2]
                    )
                    y[row] = height - values[3 * planes + plane]
                    row += 1
        elif kind in (BLOCK_JOINT_POSITION, BLOCK_JOINT_VELOCITY):  # y = s q_j − bound, s q̇_j − …
            source = q_next if kind == BLOCK_JOINT_POSITION else qdot_next
            count = indices[0]
            for r in range(count):
                y[row] = values[r] * source[indices[1 + r]] - values[count + r]
                row += 1
        elif kind == BLOCK_CYLINDER:  # y = (‖S(p − a)‖² − R²)/(2R)
            for pp in range(indices[0]):
                point = indices[1 + pp]
                delta0 = positions[point, 0] - values[0]
                delta1 = positions[point, 1] - values[1]
                square, radius = delta0 * delta0 + delta1 * delta1, values[2]
                y[row] = (square - radius * radius) * 0.5 * (1.0 / radius)
                row += 1
        elif kind == BLOCK_SPEED:  # y = ‖J(q⁺) v⁺‖ − v_max
            for pp in range(indices[0]):
                _point_velocity(jacobians, indices[1 + pp], qdot_next, p_dot)
                speed = np.sqrt(p_dot[0] * p_dot[0] + p_dot[1] * p_dot[1] + p_dot[2] * p_dot[2])
                y[row] = speed - values[0]
                row += 1


@njit(cache=True)
def _chain_inputs(spec, consts, work):
    """z_k of every row's exact chain for τ_c (W_CHAIN_Z); True if some row fails
    z_k + ‖a‖₂ δ ≤ z_c(y_k, w_k) (beyond the check's tolerance)."""
    m = spec[H_ROWS]
    dt = consts[spec[HEADER + C_SCALARS]]
    degree = _vector(spec, spec, S_DEGREE, m)
    y, y_next = _vector(work, spec, W_Y, m), _vector(work, spec, W_NEXT_Y, m)
    w, z = _vector(work, spec, W_CHAIN_W, m), _vector(work, spec, W_CHAIN_Z, m)
    bound, robust = _vector(work, spec, W_CHAIN_BOUND, m), _vector(work, spec, W_CHAIN_ROBUST, m)
    tolerance = _vector(work, spec, W_CHAIN_TOL, m)
    failing = False
    for r in range(m):
        rate = (y_next[r] - y[r]) / dt
        z[r] = (rate - w[r]) / dt if degree[r] == 2 else rate
        failing = failing or z[r] + robust[r] > bound[r] + tolerance[r]
    return failing


@njit(cache=True)
def _secant_extra(shortfall, previous_shortfall, bound, previous_bound):
    """core.invariance.secant_extra for one row."""
    moved = bound - previous_bound
    if not (np.isfinite(previous_shortfall) and moved < 0.0):
        return 0.0
    slope = min(max((shortfall - previous_shortfall) / moved, EXACT_CHAIN_MIN_SLOPE), 1.0)
    return shortfall * (1.0 / slope - 1.0)


@njit(cache=True)
def exact_chain(handles, scratch, spec, consts, work, iwork, t, result):
    """TorqueShield._exact_chain_step after :func:`solve_rows` returned ``result``: τ_c is
    accepted only if every row's exact chain input meets Lemma 2's condition, else (36) is
    solved again with the bounds lowered by the measured model error; the status.

    w_k = (y_k − y_{k−1})/Δt if the previous sample is from t − Δt, else ẏ (degree 1: ẏ);
    z_c(y_k, w_k) is ``euler_pseudo_input`` (no drift). The re-solves start cold and leave
    the warm start as the first solve set it, as the reference's do. After
    the shield's ``exact_chain_iterations`` re-solves that still fail: STATUS_CHAIN_UNMET
    (τ_c of the last).
    ``handles``, ``scratch``: the scratch MjData of :func:`_next_outputs`.
    """
    n, m = spec[H_JOINTS], spec[H_ROWS]
    dt = consts[spec[HEADER + C_SCALARS]]
    delta = consts[spec[HEADER + C_SCALARS] + 2]
    degree = _vector(spec, spec, S_DEGREE, m)
    gamma = _vector(consts, spec, C_GAMMA, m)
    y, ydot = _vector(work, spec, W_Y, m), _vector(work, spec, W_YDOT, m)
    history, w = _vector(work, spec, W_CHAIN_HISTORY, 2 + m), _vector(work, spec, W_CHAIN_W, m)
    if result in (STATUS_NOT_POSITIVE_DEFINITE, STATUS_NOT_FINITE):
        return result  # the reference runs the step, and its check keeps the history
    consecutive = history[0] == 1.0 and abs(t - dt - history[1]) <= 1e-9 * max(1.0, abs(t))
    for r in range(m):
        w[r] = (y[r] - history[2 + r]) / dt if consecutive and degree[r] == 2 else ydot[r]
        history[2 + r] = y[r]
    history[0], history[1] = 1.0, t
    if result != STATUS_NOMINAL and result != STATUS_SOLVED:
        return result
    a, b = _matrix(work, spec, W_A, m, n), _vector(work, spec, W_B, m)
    bound, robust = _vector(work, spec, W_CHAIN_BOUND, m), _vector(work, spec, W_CHAIN_ROBUST, m)
    tolerance = _vector(work, spec, W_CHAIN_TOL, m)
    for r in range(m):  # euler_pseudo_input(y, w, γ, r, Δt)
        bound[r] = max(gamma[r], _euler_bound(y[r], w[r], gamma[r], degree[r] == 2, dt))
        robust[r] = _row_norm(a, r) * delta if delta != 0.0 else 0.0
        tolerance[r] = EXACT_CHAIN_TOLERANCE * (1.0 + abs(bound[r]))
    z_max, z = _vector(work, spec, W_Z_MAX, m), _vector(work, spec, W_CHAIN_Z, m)
    tau = _vector(work, spec, W_TAU, n)
    previous = _vector(work, spec, W_CHAIN_PREVIOUS, 2 * m)
    for r in range(m):
        previous[r], previous[m + r] = bound[r], np.nan
    capacity = m + spec[H_EXTRA] + spec[H_BOUND_ROWS]
    warm, kept = (
        _vector(iwork, spec, I_WARM, 2 + capacity),
        _vector(iwork, spec, I_WARM_KEPT, 2 + capacity),
    )
    iterations = int(consts[spec[HEADER + C_SCALARS] + 5])
    for attempt in range(iterations + 1):
        _next_outputs(handles, scratch, spec, consts, work)
        if not _chain_inputs(spec, consts, work):
            return result
        if attempt == iterations:  # the model error did not settle
            break
        feasibility = consts[spec[HEADER + C_SCALARS] + 3]
        for r in range(m):  # a failing row: lowered by the model error, the check's and
            current = bound[r] if attempt == 0 else z_max[r]  # the QP's tolerance, the secant's
            shortfall = z[r] + robust[r] - bound[r]
            if shortfall <= tolerance[r]:
                z_max[r] = current
                previous[r], previous[m + r] = current, np.nan
                continue
            predicted = b[r] - robust[r]
            for i in range(n):
                predicted += a[r, i] * tau[i]
            extra = _secant_extra(shortfall, previous[m + r], current, previous[r])
            target = bound[r] - (z[r] - predicted) - tolerance[r] - extra
            lowered = target - feasibility * (1.0 + abs(target - b[r]))
            previous[r], previous[m + r] = current, shortfall
            z_max[r] = min(current, lowered)
        for i in range(2 + capacity):
            kept[i] = warm[i]
        warm[0] = -1
        rows, total_rows = _assemble(spec, consts, work, iwork)
        status = _vector(iwork, spec, I_STATUS, 6)
        status[2], status[3] = rows, total_rows
        result = _solve_and_record(spec, work, iwork, rows, total_rows)
        for i in range(2 + capacity):
            warm[i] = kept[i]
        if result == STATUS_INFEASIBLE:
            return result
    _vector(iwork, spec, I_STATUS, 6)[0] = STATUS_CHAIN_UNMET
    return STATUS_CHAIN_UNMET


@njit(cache=True)
def shield_data_exact(handles, mj, scratch_handles, scratch, spec, consts, work, iwork, t):
    """:func:`shield_data`, then :func:`exact_chain` at time ``t`` (s) on the scratch MjData."""
    result = shield_data(handles, mj, spec, consts, work, iwork)
    return exact_chain(scratch_handles, scratch, spec, consts, work, iwork, t, result)
