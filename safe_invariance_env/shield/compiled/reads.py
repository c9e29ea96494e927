"""What the kernels read from MuJoCo: ``MujocoRobotModel._read`` made from compiled code."""

from __future__ import annotations

from safe_invariance_env._jit import kernel
from safe_invariance_env.shield.compiled.layout import S
from safe_invariance_env.shield.compiled.mujoco_api import mj_fullM, mj_jac, mj_jacDot
from safe_invariance_env.shield.compiled.views import mat, ten, vec


@kernel
def read_points(site_xpos, xpos, spec, positions):
    """p of every robot point (sites from ``site_xpos``, bodies from ``xpos``) into
    ``positions`` (points, 3)."""
    is_site, ids = vec(spec, spec, S.point_site), vec(spec, spec, S.point_id)
    for r in range(ids.shape[0]):
        source = site_xpos if is_site[r] else xpos
        for j in range(3):
            positions[r, j] = source[ids[r], j]


@kernel
def read_mujoco(handles, mj, spec, consts, work):
    """``MujocoRobotModel._read`` on the live MjData: q, q̇, M + Δt D, bias, p, J, J̇, J̇q̇.

    ``handles`` = (mjModel*, mjData*); ``mj`` = (qpos, qvel, qfrc_bias, qfrc_passive,
    site_xpos, xpos), views of the same MjData.
    """
    qpos, qvel, qfrc_bias, qfrc_passive, site_xpos, xpos = mj
    model, data = handles[0], handles[1]
    qpos_index, dof = vec(spec, spec, S.qpos_index), vec(spec, spec, S.dof_index)
    q, qdot = vec(work, spec, S.q), vec(work, spec, S.qdot)
    n = q.shape[0]
    for i in range(n):
        q[i] = qpos[qpos_index[i]]
        qdot[i] = qvel[dof[i]]
    full = mat(work, spec, S.full_mass)
    mj_fullM(model, data, full.ctypes.data)
    damping = vec(consts, spec, S.damping)
    for i in range(damping.shape[0]):
        full[i, i] += damping[i]
    mass, bias = mat(work, spec, S.mass), vec(work, spec, S.bias)
    for i in range(n):
        bias[i] = qfrc_bias[dof[i]] - qfrc_passive[dof[i]]
        for j in range(n):
            mass[i, j] = full[dof[i], dof[j]]
    body = vec(spec, spec, S.point_body)
    positions = mat(work, spec, S.positions)
    jacobians, jacobian_dots = ten(work, spec, S.jacobians), ten(work, spec, S.jacobian_dots)
    jdot_qdot = mat(work, spec, S.jdot_qdot)
    jac, jac_dot = mat(work, spec, S.full_jac), mat(work, spec, S.full_jac_dot)
    read_points(site_xpos, xpos, spec, positions)
    for r in range(body.shape[0]):
        point = positions.ctypes.data + 24 * r
        mj_jac(model, data, jac.ctypes.data, 0, point, body[r])
        mj_jacDot(model, data, jac_dot.ctypes.data, 0, point, body[r])
        for j in range(3):
            total = 0.0
            for i in range(qvel.shape[0]):
                total += jac_dot[j, i] * qvel[i]
            jdot_qdot[r, j] = total
            for i in range(n):
                jacobians[r, j, i] = jac[j, dof[i]]
                jacobian_dots[r, j, i] = jac_dot[j, dof[i]]
