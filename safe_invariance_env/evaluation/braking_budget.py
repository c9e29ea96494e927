"""How hard can each joint brake? The torque budget behind P4 for joint-limit rows.

With every joint braking at once, joint j needs |τ_j| = |Σ_l M̃_jl q̈_l + n_j − τ_push,j| with
|q̈_l| = g_l, n = gravity + Coriolis (MuJoCo's ``qfrc_bias``), M̃ = M + Δt D and a push of
at most F (N) on one of the ``push_bodies``, τ_push = J_bᵀ f with ‖f‖ ≤ F. In the worst
direction pattern that is

    need_j = Σ_l |M̃_jl| g_l + |g_j(q)| + |c_j(q, q̇)| + F max_b ‖J_b[:, j]‖,

(‖J_b[:, j]‖: the largest torque a unit force on body b puts on joint j). Joint-limit rows
with decelerations g (γ_l = −g_l) never ask more than the box there iff need_j ≤ τ_max,j
for every j. For a common g the deceleration joint j can still give is

    g_avail,j(q, q̇) = (τ_max,j − |g_j(q)| − |c_j(q, q̇)| − F max_b ‖J_b[:, j]‖) / Σ_l |M̃_jl(q)|.

:func:`braking_budget` samples both over configurations uniform in the joint box and
speeds at a fraction of the limits with random signs: a measurement over samples, not a
bound over the whole box (docs/guarantee.md §5).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env.errors import ConfigError
from safe_invariance_env.type_aliases import FloatArray


@dataclass(frozen=True)
class BrakingBudget:
    """Per joint, over the samples: the largest gravity |g_j|, Coriolis |c_j| and
    worst-direction push torques (N·m), the smallest and 1st-percentile g_avail,j
    (rad/s²) and the largest need_j / τ_max,j at ``deceleration``; ``failing`` is the
    fraction of samples where braking every joint at ``deceleration`` needs more than the
    box on some joint."""

    names: tuple[str, ...]
    gravity: FloatArray
    coriolis: FloatArray
    push: FloatArray
    available_min: FloatArray
    available_p1: FloatArray
    need_max: FloatArray
    deceleration: FloatArray
    failing: float


def _check_sampling(
    samples: int, speed_fraction: float, push_bound: float, push_bodies: Sequence[str]
) -> None:
    """The sampling and push arguments the budgets share."""
    if not isinstance(samples, int) or samples < 1:
        raise ConfigError(f"samples: expected an integer >= 1, got {samples!r}")
    if not 0.0 <= speed_fraction <= 1.0:
        raise ConfigError(f"speed_fraction: expected a number in [0, 1], got {speed_fraction!r}")
    if not (np.isfinite(push_bound) and push_bound >= 0.0):
        raise ConfigError(f"push_bound: expected a force >= 0 N, got {push_bound!r}")
    if push_bound > 0.0 and not push_bodies:
        raise ConfigError("push_bodies: expected the bodies a push may act on, got none")


def _body_ids(model: mujoco.MjModel, names: Sequence[str], field: str) -> list[int]:
    """MuJoCo body ids of ``names``; an unknown name is an error naming ``field``."""
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) for name in names]
    unknown = [name for name, i in zip(names, ids, strict=True) if i < 0]
    if unknown:
        raise ConfigError(f"{field}: unknown body {unknown}")
    return ids


def braking_budget(
    model: mujoco.MjModel,
    joint_names: tuple[str, ...],
    lower: FloatArray,
    upper: FloatArray,
    speed_limits: FloatArray,
    torque_limits: FloatArray,
    *,
    samples: int = 4000,
    speed_fraction: float = 1.0,
    deceleration: float | ArrayLike = 4.0,
    push_bound: float = 0.0,
    push_bodies: Sequence[str] = (),
    seed: int = 0,
) -> BrakingBudget:
    """:class:`BrakingBudget` of the joints ``joint_names`` (hinge or slide joints of
    ``model``) within [lower, upper] (rad), at speeds ±``speed_fraction`` · speed_limits,
    braking at ``deceleration`` (rad/s², one for all joints or one per joint) against a
    push of up to ``push_bound`` N on any of ``push_bodies``."""
    _check_sampling(samples, speed_fraction, push_bound, push_bodies)
    decelerations = np.asarray(deceleration, dtype=float)
    if decelerations.shape not in ((), (len(joint_names),)):
        raise ConfigError(
            f"deceleration: expected one value or {len(joint_names)} (one per joint), got "
            f"shape {decelerations.shape}"
        )
    decelerations = np.broadcast_to(decelerations, (len(joint_names),))
    if not (np.isfinite(decelerations).all() and (decelerations > 0.0).all()):
        raise ConfigError(f"deceleration: expected values > 0 (rad/s²), got {deceleration!r}")
    gravity, coriolis, lever, inertia = _joint_samples(
        model, joint_names, lower, upper, speed_limits, push_bodies, samples,
        speed_fraction, seed,
    )  # fmt: skip
    held = gravity + coriolis + push_bound * lever
    available = (torque_limits - held) / inertia.sum(axis=2)
    needs = (inertia @ decelerations + held) / torque_limits
    return BrakingBudget(
        names=tuple(joint_names),
        gravity=gravity.max(axis=0),
        coriolis=coriolis.max(axis=0),
        push=push_bound * lever.max(axis=0),
        available_min=available.min(axis=0),
        available_p1=np.percentile(available, 1, axis=0),
        need_max=needs.max(axis=0),
        deceleration=decelerations.copy(),
        failing=float((needs > 1.0).any(axis=1).mean()),
    )


def _joint_samples(
    model: mujoco.MjModel,
    joint_names: tuple[str, ...],
    lower: FloatArray,
    upper: FloatArray,
    speed_limits: FloatArray,
    push_bodies: Sequence[str],
    samples: int,
    speed_fraction: float,
    seed: int,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Per configuration uniform in [lower, upper] (rows): |g_j(q)|, |c_j(q, q̇)| at speeds
    ±``speed_fraction`` · speed_limits with random signs (N·m), max_b ‖J_b[:, j]‖ over
    ``push_bodies`` (m), and |M̃| (samples, n, n) with M̃ = M + Δt D."""
    bodies = _body_ids(model, push_bodies, "push_bodies")
    qpos = np.array([model.jnt_qposadr[model.joint(name).id] for name in joint_names])
    dofs = np.array([model.jnt_dofadr[model.joint(name).id] for name in joint_names])
    data = mujoco.MjData(model)
    full = np.zeros((model.nv, model.nv))
    jacobian = np.zeros((3, model.nv))
    rng = np.random.default_rng(seed)
    n = len(dofs)
    gravity, coriolis = np.empty((samples, n)), np.empty((samples, n))
    lever, inertia = np.zeros((samples, n)), np.empty((samples, n, n))
    for k in range(samples):
        data.qpos[qpos] = rng.uniform(lower, upper)
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        g = data.qfrc_bias[dofs].copy()  # at rest: gravity alone
        for body in bodies:
            mujoco.mj_jacBody(model, data, jacobian, None, body)
            lever[k] = np.maximum(lever[k], np.linalg.norm(jacobian[:, dofs], axis=0))
        data.qvel[dofs] = rng.choice([-1.0, 1.0], dofs.size) * speed_fraction * speed_limits
        mujoco.mj_forward(model, data)
        gravity[k], coriolis[k] = np.abs(g), np.abs(data.qfrc_bias[dofs] - g)
        mujoco.mj_fullM(model, data, full)
        inertia[k] = np.abs(
            full[np.ix_(dofs, dofs)] + model.opt.timestep * np.diag(model.dof_damping[dofs])
        )
    return gravity, coriolis, lever, inertia


@dataclass(frozen=True)
class EvasionSpeeds:
    """Per point, over the sampled configurations: the speed (m/s) it can reach in its
    slowest direction (``worst``, the smallest over samples; ``worst_median``, the median),
    the fraction of (configuration, direction) pairs slower than ``human_speed``, and the
    median over them (``median``)."""

    points: tuple[str, ...]
    worst: FloatArray
    worst_median: FloatArray
    slower_than_human: FloatArray
    median: FloatArray
    human_speed: float


def evasion_speeds(
    model: mujoco.MjModel,
    joint_names: tuple[str, ...],
    lower: FloatArray,
    upper: FloatArray,
    speed_limits: FloatArray,
    points: Sequence[str],
    *,
    human_speed: float = 1.0,
    samples: int = 300,
    directions: int = 4000,
    seed: int = 0,
) -> EvasionSpeeds:
    """How fast each of ``points`` (sites or bodies) can move along a direction u, with
    every joint within its speed limit: max over |q̇_j| ≤ v_j of uᵀ J q̇ = Σ_j |uᵀ J_j| v_j,
    for directions uniform on the sphere and configurations uniform in [lower, upper]. A
    human centre approaching along u faster than that cannot be evaded (docs/guarantee.md
    §5)."""
    if not isinstance(samples, int) or samples < 1:
        raise ConfigError(f"samples: expected an integer >= 1, got {samples!r}")
    if not isinstance(directions, int) or directions < 1:
        raise ConfigError(f"directions: expected an integer >= 1, got {directions!r}")
    if not (np.isfinite(human_speed) and human_speed > 0.0):
        raise ConfigError(f"human_speed: expected a speed > 0 m/s, got {human_speed!r}")
    frames = []
    for name in points:
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if site < 0 and body < 0:
            raise ConfigError(f"points: unknown site or body {name!r}")
        frames.append((site, body))
    qpos = np.array([model.jnt_qposadr[model.joint(name).id] for name in joint_names])
    dofs = np.array([model.jnt_dofadr[model.joint(name).id] for name in joint_names])
    rng = np.random.default_rng(seed)
    units = rng.normal(size=(directions, 3))
    units /= np.linalg.norm(units, axis=1, keepdims=True)
    data = mujoco.MjData(model)
    jacobian = np.zeros((3, model.nv))
    speeds = np.empty((len(frames), samples, directions))
    for k in range(samples):
        data.qpos[qpos] = rng.uniform(lower, upper)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        for i, (site, body) in enumerate(frames):
            if site >= 0:
                mujoco.mj_jacSite(model, data, jacobian, None, site)
            else:
                mujoco.mj_jacBody(model, data, jacobian, None, body)
            speeds[i, k] = np.abs(units @ jacobian[:, dofs]) @ speed_limits
    slowest = speeds.min(axis=2)
    return EvasionSpeeds(
        points=tuple(points),
        worst=slowest.min(axis=1),
        worst_median=np.median(slowest, axis=1),
        slower_than_human=(speeds < human_speed).mean(axis=(1, 2)),
        median=np.median(speeds.reshape(len(frames), -1), axis=1),
        human_speed=float(human_speed),
    )


@dataclass(frozen=True)
class CylinderEdgeBudget:
    """Over configurations with every point inside the cylinder and the outermost within
    ``band`` of its edge: joint ``joint``'s need (gravity + Coriolis + push + braking) as a
    fraction of its torque limit — the share of samples above 1 (``failing``), the median,
    the 95th percentile and the largest — and the largest gravity and Coriolis torques
    (N·m) among them; ``samples`` is how many configurations were near the edge."""

    joint: str
    samples: int
    failing: float
    need_median: float
    need_p95: float
    need_max: float
    gravity_max: float
    coriolis_max: float


def _check_edge_arguments(
    radius: float, band: float, deceleration: float, joint: str, joint_names: Sequence[str]
) -> None:
    """The cylinder, band, deceleration and joint arguments of :func:`cylinder_edge_budget`."""
    for name, value in (("radius", radius), ("band", band), ("deceleration", deceleration)):
        if not (np.isfinite(value) and value > 0.0):
            raise ConfigError(f"{name}: expected a number > 0, got {value!r}")
    if joint not in joint_names:
        raise ConfigError(f"joint: expected one of {list(joint_names)}, got {joint!r}")


@dataclass(frozen=True)
class _EdgeTorques:
    """One joint's torques (N·m) at one sampled configuration near the cylinder's edge."""

    gravity: float  # g_j(q)
    coriolis: float  # c_j(q, q̇)
    push: float  # F max_b ‖J_b[:, j]‖, the worst-direction push
    brake: float  # M̃_jj a / |nᵀ J_j|, stopping the outermost point alone


class _EdgeSampler:
    """Joint ``joint``'s torques at configurations whose outermost point of ``frames`` is
    near the edge of the cylinder (the samples of :func:`cylinder_edge_budget`)."""

    def __init__(
        self,
        model: mujoco.MjModel,
        joint_names: tuple[str, ...],
        joint: str,
        frames: list[int],
        pushed: list[int],
    ) -> None:
        self.model = model
        self.qpos = np.array([model.jnt_qposadr[model.joint(name).id] for name in joint_names])
        self.dofs = np.array([model.jnt_dofadr[model.joint(name).id] for name in joint_names])
        self.dof = self.dofs[joint_names.index(joint)]
        self.frames, self.pushed = frames, pushed
        self.data = mujoco.MjData(model)
        self._full = np.zeros((model.nv, model.nv))
        self._jacobian = np.zeros((3, model.nv))

    def outermost(self, q: FloatArray, radius: float, band: float) -> tuple[int, float] | None:
        """Put the arm at rest at ``q`` (rad); the outermost point's body id and distance
        from the base axis (m) if every point is inside the cylinder of ``radius`` and that
        one within ``band`` of its edge, else None."""
        data = self.data
        data.qpos[self.qpos] = q
        data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, data)
        radii = np.hypot(data.xpos[self.frames, 0], data.xpos[self.frames, 1])
        outer = int(np.argmax(radii))
        if radii[outer] > radius or radii[outer] <= radius - band:
            return None
        return self.frames[outer], radii[outer]

    def torques(
        self,
        body: int,
        distance: float,
        qdot: FloatArray,
        deceleration: float,
        push_bound: float,
    ) -> _EdgeTorques:
        """At the configuration :meth:`outermost` put the arm at, with ``body`` the outermost
        point at ``distance`` (m): the torques of braking it at ``deceleration`` (m/s²) at
        joint speeds ``qdot`` (rad/s) against a push of up to ``push_bound`` (N)."""
        model, data, jacobian, dof = self.model, self.data, self._jacobian, self.dof
        g = data.qfrc_bias[dof]
        mujoco.mj_jacBody(model, data, jacobian, None, body)
        outward = np.r_[data.xpos[body, :2] / distance, 0.0]
        lever = abs(outward @ jacobian[:, dof])
        mujoco.mj_fullM(model, data, self._full)
        inertia = self._full[dof, dof] + model.opt.timestep * model.dof_damping[dof]
        push = 0.0
        for pushed in self.pushed:
            mujoco.mj_jacBody(model, data, jacobian, None, pushed)
            push = max(push, push_bound * float(np.linalg.norm(jacobian[:, dof])))
        data.qvel[self.dofs] = qdot
        mujoco.mj_forward(model, data)
        c = data.qfrc_bias[dof] - g
        return _EdgeTorques(g, c, push, inertia * deceleration / max(lever, 1e-9))


def cylinder_edge_budget(
    model: mujoco.MjModel,
    joint_names: tuple[str, ...],
    lower: FloatArray,
    upper: FloatArray,
    speed_limits: FloatArray,
    torque_limits: FloatArray,
    points: Sequence[str],
    radius: float,
    *,
    joint: str,
    deceleration: float,
    band: float = 0.03,
    samples: int = 2000,
    speed_fraction: float = 1.0,
    push_bound: float = 0.0,
    push_bodies: Sequence[str] = (),
    seed: int = 0,
) -> CylinderEdgeBudget:
    """What braking a body at the edge of the vertical cylinder of ``radius`` (m) around
    the base axis costs ``joint`` (docs/guarantee.md §5, the retreat cylinder's budget).

    Configurations are uniform in [lower, upper], kept while every one of ``points``
    (bodies) is inside the cylinder and the outermost is within ``band`` (m) of its edge.
    There, with the other joints held (as the speed rows at their limits hold them in the
    recorded corners), stopping the outermost point's outward speed at ``deceleration``
    (m/s²) takes joint j alone M̃_jj a / |nᵀ J_j| (n the outward radial direction), on top
    of |g_j(q)|, |c_j(q, q̇)| at speeds ± ``speed_fraction`` · speed_limits with random
    signs, and a push of up to ``push_bound`` N on one of ``push_bodies`` in its worst
    direction. A measurement over samples, not a bound over the box.
    """
    _check_sampling(samples, speed_fraction, push_bound, push_bodies)
    _check_edge_arguments(radius, band, deceleration, joint, joint_names)
    torques = _edge_samples(
        model, joint_names, lower, upper, speed_limits, points, push_bodies, radius, joint,
        deceleration, band, samples, speed_fraction, push_bound, seed,
    )  # fmt: skip
    limit = torque_limits[joint_names.index(joint)]
    gravity, coriolis = np.abs(torques[:, 0]), np.abs(torques[:, 1])
    needs = (_edge_load(torques) + torques[:, 2]) / limit
    return CylinderEdgeBudget(
        joint=joint,
        samples=needs.size,
        failing=float((needs > 1.0).mean()),
        need_median=float(np.median(needs)),
        need_p95=float(np.percentile(needs, 95)),
        need_max=float(needs.max()),
        gravity_max=float(gravity.max()),
        coriolis_max=float(coriolis.max()),
    )


def _edge_samples(
    model: mujoco.MjModel,
    joint_names: tuple[str, ...],
    lower: FloatArray,
    upper: FloatArray,
    speed_limits: FloatArray,
    points: Sequence[str],
    push_bodies: Sequence[str],
    radius: float,
    joint: str,
    deceleration: float,
    band: float,
    samples: int,
    speed_fraction: float,
    push_bound: float,
    seed: int,
) -> FloatArray:
    """(edge samples, 4): g_j, c_j, push, brake (N·m, signed g and c) of joint ``joint`` at
    the sampled configurations of :func:`cylinder_edge_budget` near the cylinder's edge."""
    frames = _body_ids(model, points, "points")
    pushed = _body_ids(model, push_bodies, "push_bodies")
    if not frames:
        raise ConfigError("points: expected at least one body, got none")
    sampler = _EdgeSampler(model, joint_names, joint, frames, pushed)
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(samples):
        outermost = sampler.outermost(rng.uniform(lower, upper), radius, band)
        if outermost is None:
            continue
        signs = rng.choice([-1.0, 1.0], sampler.dofs.size)
        torques = sampler.torques(
            *outermost, signs * speed_fraction * speed_limits, deceleration, push_bound
        )
        rows.append((torques.gravity, torques.coriolis, torques.push, torques.brake))
    if not rows:
        raise ConfigError(
            f"band: no sampled configuration had its outermost point within {band} m of the "
            f"edge of radius {radius} m; expected a wider band or more samples"
        )
    return np.array(rows)


def _edge_load(torques: FloatArray) -> FloatArray:
    """|g| + |c| + brake (N·m) per row of :func:`_edge_samples`: the edge joint's need
    without the push."""
    return np.abs(torques[:, 0]) + np.abs(torques[:, 1]) + torques[:, 3]


@dataclass(frozen=True)
class PushCertificate:
    """What measured external joint torque the torque box carries beside the rows, per
    joint (``joint_torque``, T in N·m): holding the arm still against gravity,
    T_j ≤ τ_max,j − |g_j(q)| at every sampled configuration (``hold``), and for
    ``edge_joint`` also stopping the outermost retreat point at the cylinder's edge at the
    retreat rows' deceleration with the joints at ± ``speed_fraction`` of their limits,
    T ≤ τ_max − |g| − |c| − brake (:func:`cylinder_edge_budget`'s terms; ``edge``).
    ``force`` (N) is the largest push on any of the push bodies whose torque stays within T
    at every sampled configuration, min_j T_j / max_q max_b ‖J_b[:, j]‖; ``force_joint``
    sets it. A measurement over ``samples`` (``edge_samples`` near the edge)
    configurations, not a bound over the whole box (docs/guarantee.md, P4)."""

    joint_torque: FloatArray
    force: float
    force_joint: str
    hold: FloatArray
    edge: float
    edge_joint: str
    speed_fraction: float
    samples: int
    edge_samples: int


def certified_push(
    model: mujoco.MjModel,
    joint_names: tuple[str, ...],
    lower: FloatArray,
    upper: FloatArray,
    speed_limits: FloatArray,
    torque_limits: FloatArray,
    points: Sequence[str],
    radius: float,
    *,
    push_bodies: Sequence[str],
    edge_joint: str,
    deceleration: float,
    speed_fraction: float,
    samples: int = 4000,
    edge_samples: int = 20000,
    band: float = 0.03,
    seed: int = 0,
) -> PushCertificate:
    """:class:`PushCertificate` for the joints ``joint_names`` within [lower, upper] (rad)
    and pushes on ``push_bodies`` (``points``, ``radius`` in m, ``band``, ``deceleration`` in
    m/s²: the retreat cylinder of :func:`cylinder_edge_budget`). Raises ConfigError when
    the box cannot even hold the arm still somewhere (T would be < 0)."""
    _check_sampling(samples, speed_fraction, 1.0, push_bodies)
    _check_sampling(edge_samples, speed_fraction, 1.0, push_bodies)
    _check_edge_arguments(radius, band, deceleration, edge_joint, joint_names)
    gravity, _, lever, _ = _joint_samples(
        model, joint_names, lower, upper, speed_limits, push_bodies, samples, 0.0, seed
    )
    hold = (torque_limits - gravity).min(axis=0)
    edge_samples_taken = _edge_samples(
        model, joint_names, lower, upper, speed_limits, points, push_bodies, radius,
        edge_joint, deceleration, band, edge_samples, speed_fraction, 0.0, seed,
    )  # fmt: skip
    j = joint_names.index(edge_joint)
    edge = float((torque_limits[j] - _edge_load(edge_samples_taken)).min())
    budget = hold.copy()
    budget[j] = min(budget[j], edge)
    if (budget < 0.0).any():
        raise ConfigError(
            f"torque_limits: the box cannot carry the arm itself at some sampled "
            f"configuration (spare torque {budget.tolist()} N·m); no push is certified"
        )
    reach = lever.max(axis=0)
    forces = np.where(reach > 0.0, budget / np.where(reach > 0.0, reach, 1.0), np.inf)
    weakest = int(np.argmin(forces))
    return PushCertificate(
        joint_torque=budget,
        force=float(forces[weakest]),
        force_joint=joint_names[weakest],
        hold=hold,
        edge=edge,
        edge_joint=edge_joint,
        speed_fraction=float(speed_fraction),
        samples=samples,
        edge_samples=int(edge_samples_taken.shape[0]),
    )
