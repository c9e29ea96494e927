"""PandaHuman-v0's per-physics-step Python as numba kernels (compiled once, cached).

Each kernel repeats the operations of the env's numpy code in the same order, so its
results are bitwise those of the numpy code (``tests/test_panda_human_env.py`` checks):

* :func:`safety` — ``PandaHumanEnv._safety_numpy`` (clearance to the human spheres and the
  largest joint/table constraint value);
* :func:`gravity_torque` — ``robots.mujoco_model.compute_gravity`` (MuJoCo's own
  kinematics, com and RNE calls, made from compiled code);
* :func:`minimum_jerk` — ``MinimumJerkHuman._segment_numpy`` (c, ċ, c̈ on one segment).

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
