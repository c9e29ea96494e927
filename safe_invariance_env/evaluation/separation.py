"""Speed and separation monitoring as ISO/TS 15066 reads it: each robot point's separation
from the human against the protective separation distance S_p.

ISO/TS 15066:2016, 5.5.4 (speed and separation monitoring), Eq. (1): a robot may keep
moving while the separation S between it and a person is at least

    S_p = v_h (T_R + T_S) + v_r T_R + S_S + C + Z_d + Z_r,

v_h the person's speed toward the robot, v_r the robot's toward the person (m/s), T_R the
system's reaction time, T_S the robot's stopping time (s), S_S its stopping distance, C
the intrusion distance (ISO 13855) and Z_d, Z_r the position uncertainties of the person
and the robot (m). Here, per protected point p and human sphere (centre c, radius r):
S = ‖p − c‖ − r (the sphere stands for the body, so C defaults to 0); v_h = max(0, ċ·u)
and v_r = max(0, −ṗ·u) with u = (p − c)/‖p − c‖; T_R = one physics step (the shield acts at
the next one); T_S and S_S measured by braking the arm from its current state —
τ = n − s M̃ q̇/Δt with the largest s ≤ 1 the torque box allows (:func:`braking_torque`),
pushes and human ignored, until every joint is below ``STOPPED`` rad/s — with S_S the path
each point travels. A point "below S_p" is one
an SSM controller would have stopped for; invariance control does not stop, it keeps the
constraints, so the counts say how our runs look to a reader in those terms.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from safe_invariance_env.robots.mujoco_model import MujocoRobotModel
from safe_invariance_env.type_aliases import FloatArray

#: A joint counts as stopped below this speed (rad/s).
STOPPED = 1e-3
#: A braking probe gives up after this long (s): T_S = inf then.
LONGEST_STOP = 2.0


@dataclass(frozen=True)
class Stop:
    """One braking probe: the stopping time T_S (s; inf if not stopped within
    ``LONGEST_STOP``) and each point's stopping distance S_S (m, path length)."""

    time: float
    distances: FloatArray


def braking_stop(
    robot: MujocoRobotModel,
    data: mujoco.MjData,
    points: Sequence[str],
    torque_limits: FloatArray,
    scratch: mujoco.MjData | None = None,
) -> Stop:
    """Brake the arm from ``data``'s state as hard as the torque box allows, on a copy
    (``scratch``, reused if given): each physics step τ = n − s M̃ q̇/Δt with the largest
    s ∈ [0, 1] that keeps τ in the box (:func:`braking_torque`), so that q̇ shrinks along its
    own direction, applied as joint torque with the motors and any applied forces off."""
    model = robot.model
    scratch = mujoco.MjData(model) if scratch is None else scratch
    mujoco.mj_copyData(scratch, model, data)
    scratch.ctrl[:] = 0.0
    scratch.qfrc_applied[:] = 0.0
    scratch.xfrc_applied[:] = 0.0
    dt = float(model.opt.timestep)
    dofs = robot.dof_index
    names = tuple(points)
    mujoco.mj_forward(model, scratch)
    before = robot.evaluate_data(scratch, names).positions
    travelled = np.zeros(len(names))
    for step in range(round(LONGEST_STOP / dt)):
        if np.abs(scratch.qvel[dofs]).max() < STOPPED:
            return Stop(step * dt, travelled)
        mujoco.mj_step1(model, scratch)
        state = robot.evaluate_data(scratch, names)
        scratch.qfrc_applied[dofs] = braking_torque(
            state.bias, state.mass_matrix @ (state.qdot / dt), torque_limits
        )
        mujoco.mj_step2(model, scratch)
        mujoco.mj_kinematics(model, scratch)
        after = robot.evaluate_data(scratch, names).positions
        travelled += np.linalg.norm(after - before, axis=1)
        before = after
    return Stop(np.inf, travelled)


def braking_torque(bias: FloatArray, stop: FloatArray, limits: FloatArray) -> FloatArray:
    """τ = n − s · ``stop`` (N·m) with the largest s ∈ [0, 1] for which |τ_j| ≤ τ_max,j
    (``stop`` = M̃ q̇/Δt: s = 1 stops in one step; the Euler step then gives
    q̇⁺ = (1 − s) q̇); clipped to the box where the bias n alone exceeds it."""
    room = np.where(stop > 0.0, bias + limits, limits - bias)  # how far −s·stop may go
    size = np.abs(stop)
    moving = size > 0.0
    share = np.min(room[moving] / size[moving]) if moving.any() else 1.0
    scale = float(np.clip(share, 0.0, 1.0))
    return np.clip(bias - scale * stop, -limits, limits)


def protective_separation(
    v_h: FloatArray | float,
    v_r: FloatArray | float,
    reaction: float,
    stop: Stop,
    intrusion: float = 0.0,
    uncertainty: float = 0.0,
) -> FloatArray:
    """S_p (m) per point, ISO/TS 15066 Eq. (1): v_h (T_R + T_S) + v_r T_R + S_S + C + Z
    (``uncertainty`` Z = Z_d + Z_r); inf for an arm that did not stop (T_S = inf)."""
    v_h, v_r = np.asarray(v_h, dtype=float), np.asarray(v_r, dtype=float)
    if not np.isfinite(stop.time):
        return np.full(np.broadcast(v_h, v_r, stop.distances).shape, np.inf)
    return v_h * (reaction + stop.time) + v_r * reaction + stop.distances + intrusion + uncertainty


@dataclass
class SeparationTally:
    """Per point over the probes: the smallest S − S_p (m), how many probes had S < S_p,
    the longest T_S (s) and S_S (m)."""

    points: tuple[str, ...]
    probes: int = 0
    stop_time: float = 0.0
    margin: FloatArray = field(init=False)
    below: FloatArray = field(init=False)
    stop_distance: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        k = len(self.points)
        self.margin, self.below, self.stop_distance = np.full(k, np.inf), np.zeros(k), np.zeros(k)

    def add(self, separation: FloatArray, required: FloatArray, stop: Stop) -> None:
        """Count one probe: each point's separation S and S_p (m), and the stop."""
        self.probes += 1
        self.margin = np.minimum(self.margin, separation - required)
        self.below += separation < required
        self.stop_time = max(self.stop_time, stop.time)
        self.stop_distance = np.maximum(self.stop_distance, stop.distances)

    def merge(self, other: SeparationTally) -> None:
        """Add another tally of the same points (another episode)."""
        self.probes += other.probes
        self.margin = np.minimum(self.margin, other.margin)
        self.below += other.below
        self.stop_time = max(self.stop_time, other.stop_time)
        self.stop_distance = np.maximum(self.stop_distance, other.stop_distance)

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: per point ``min_margin`` (m), ``below_fraction``,
        ``stop_distance_max`` (m); ``probes`` and ``stop_time_max`` (s)."""
        probes = max(self.probes, 1)
        return {
            "probes": self.probes,
            "stop_time_max": self.stop_time,
            "points": {
                name: {
                    "min_margin": float(self.margin[k]),
                    "below_fraction": float(self.below[k] / probes),
                    "stop_distance_max": float(self.stop_distance[k]),
                }
                for k, name in enumerate(self.points)
            },
        }


def separation_probe(
    robot: MujocoRobotModel,
    data: mujoco.MjData,
    points: Sequence[str],
    centres: FloatArray,
    velocities: FloatArray,
    radii: FloatArray,
    torque_limits: FloatArray,
    scratch: mujoco.MjData | None = None,
) -> tuple[FloatArray, FloatArray, Stop]:
    """At ``data``'s state (after ``mj_forward`` or a step) with the human's sphere centres
    c, ċ (S, 3) and radii (S,): per point the separation S = min over spheres of
    ‖p − c‖ − r and, for that sphere, S_p of :func:`protective_separation` (T_R = Δt, C =
    Z = 0), and the braking probe's :class:`Stop`. ``data`` itself is not touched (the
    probe reads a forward-computed copy, ``scratch`` if given)."""
    model = robot.model
    copy = mujoco.MjData(model) if scratch is None else scratch
    mujoco.mj_copyData(copy, model, data)
    mujoco.mj_forward(model, copy)
    state = robot.evaluate_data(copy, tuple(points))
    offsets = state.positions[:, None, :] - centres[None, :, :]  # p − c, (k, S, 3)
    lengths = np.maximum(np.linalg.norm(offsets, axis=2), 1e-12)
    units = offsets / lengths[:, :, None]
    gaps = lengths - radii[None, :]
    nearest = np.argmin(gaps, axis=1)
    rows = np.arange(len(points))
    u = units[rows, nearest]
    point_velocity = state.jacobians @ state.qdot  # (k, 3)
    v_h = np.maximum(0.0, np.einsum("kd,kd->k", velocities[nearest], u))
    v_r = np.maximum(0.0, -np.einsum("kd,kd->k", point_velocity, u))
    stop = braking_stop(robot, copy, points, torque_limits)
    required = protective_separation(v_h, v_r, float(robot.model.opt.timestep), stop)
    return gaps[rows, nearest], required, stop


def separation_table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown: per result row with an ``"iso_15066"`` view, the point nearest to S_p (its
    smallest S − S_p), the largest share of probes any point spent below S_p, and the
    longest stopping time and distance."""
    lines = [
        "| policy | shield | nearest point | min S − S_p (m) | probes below S_p (worst point) "
        "| T_S max (s) | S_S max (m) | probes |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        view = row.get("iso_15066")
        if view is None:
            continue
        points = view["points"]
        nearest = min(points, key=lambda name: points[name]["min_margin"])
        below = max(point["below_fraction"] for point in points.values())
        distance = max(point["stop_distance_max"] for point in points.values())
        lines.append(
            f"| {row['policy']} | {'on' if row['shielded'] else 'off'} | {nearest} "
            f"| {points[nearest]['min_margin']:+.3f} | {below:.1%} | {view['stop_time_max']:.3f} "
            f"| {distance:.3f} | {view['probes']} |"
        )
    return "\n".join(lines)
