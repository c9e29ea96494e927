"""PandaHuman-v0's per-physics-step Python as numba kernels (compiled once, cached).

Each kernel repeats the operations of the env's numpy code in the same order, so its
results are bitwise those of the numpy code (``tests/test_panda_human_env.py`` checks):

* :func:`safety` — ``PandaHumanEnv._safety_numpy`` (clearance to the human spheres and the
  largest joint/table constraint value);
* :func:`gravity_torque` — ``robots.mujoco_model.compute_gravity`` (MuJoCo's own
  kinematics, com and RNE calls, made from compiled code);
* :func:`minimum_jerk` — ``MinimumJerkHuman._segment_numpy`` (c, ċ, c̈ on one segment);
* :func:`humans_within_bounds` — ``envs.premises.humans_within_bounds`` (the human premise).

Imported only when numba is available (see :mod:`safe_invariance_env.envs.acceleration`);
the env falls back to its numpy code otherwise.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from safe_invariance_env.shield.compiled.mujoco_api import (
    mj_comPos,
    mj_comVel,
    mj_kinematics,
    mj_rne,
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
    model, data = handles[0], handles[1]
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
