"""Robot model read from a live MuJoCo ``MjModel``, restricted to a chosen set of joints.

Works for any MuJoCo env, also when its model holds more than the robot (objects,
targets): only the listed hinge/slide joints form (q, q̇), and M, bias and J are the rows
and columns of those degrees of freedom. Points are bodies (origin) or sites, by name.

:meth:`MujocoRobotModel.evaluate` runs, on a private ``MjData``, only what is needed:
``mj_kinematics``, ``mj_comPos``, ``mj_crb`` (M, with armature), ``mj_comVel``,
``mj_passive`` and ``mj_rne``; the bias is C q̇ + g minus passive forces (springs,
damping), so that M q̈ = τ + τ_ext − bias. Degrees of freedom outside the chosen joints
are taken from ``data`` (default: at rest in the model's reference pose).
:meth:`MujocoRobotModel.evaluate_data` reads a live ``MjData`` after ``mj_step1``
without recomputing anything. MuJoCo's Euler integrator treats joint damping D
implicitly, (M + Δt D) q̈ = f, unless ``<flag eulerdamp="disable"/>``; for such models
the state's mass matrix is M + Δt D, so that the rows predict the simulator's velocity
update exactly.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from safe_invariance_env.errors import InvalidInputError
from safe_invariance_env.robots.model import (
    PointCurvature,
    RobotState,
    check_points,
    check_state,
    unknown_name,
)
from safe_invariance_env.type_aliases import FloatArray, IntArray

_ONE_DOF = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


def copy_model(model: mujoco.MjModel) -> mujoco.MjModel:
    """An independent copy of ``model`` (its arrays can be changed without touching it)."""
    return copy.deepcopy(model)


def compute_dynamics(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Only the MuJoCo stages that give M, C q̇ + g, passive forces and the kinematics of
    ``data``'s (qpos, qvel): what a real robot's loop must compute from a measured state."""
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_crb(model, data)
    mujoco.mj_comVel(model, data)
    mujoco.mj_passive(model, data)
    mujoco.mj_rne(model, data, 0, data.qfrc_bias)


def compute_gravity(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    qpos: ArrayLike,
    out: FloatArray | None = None,
) -> FloatArray:
    """g(q) of eq. (1) in N·m, (nv,), at the positions ``qpos`` (nq,).

    ``data`` is a scratch MjData: its qpos is set to ``qpos`` and its qvel to 0, then
    only the stages recursive Newton–Euler needs are run (kinematics, com positions and
    velocities). RNE without accelerations gives C(q, q̇)q̇ + g(q), which at q̇ = 0 is g(q).
    ``data`` is left holding the kinematics at ``qpos``. Writes into ``out`` if given.
    """
    data.qpos[:] = qpos
    data.qvel[:] = 0.0
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_comVel(model, data)
    gravity = np.empty(model.nv) if out is None else out
    mujoco.mj_rne(model, data, 0, gravity)
    return gravity


class MujocoRobotModel:
    """M(q), C q̇ + g and point kinematics from MuJoCo for the joints ``joints``.

    Args:
        model: the MjModel.
        joints: names of the controlled 1-DOF joints (default: every hinge and slide joint).
        data: MjData whose other degrees of freedom are used when evaluating (optional).
    """

    _ALL = slice(None)

    def __init__(
        self,
        model: mujoco.MjModel,
        joints: Sequence[str] | None = None,
        data: mujoco.MjData | None = None,
    ) -> None:
        self.model = model
        self.live_data = data
        self._data = mujoco.MjData(model)
        all_joints = [model.joint(i).name for i in range(model.njnt)]
        one_dof = [model.joint(i).name for i in range(model.njnt) if model.jnt_type[i] in _ONE_DOF]
        names = list(one_dof if joints is None else joints)
        ids = []
        for name in names:
            if name not in all_joints:
                raise unknown_name("joint", name, one_dof)
            jid = model.joint(name).id
            if model.jnt_type[jid] not in _ONE_DOF:
                raise InvalidInputError(
                    f"joint {name!r} is not a hinge or slide joint; use one of {one_dof}"
                )
            ids.append(jid)
        self._joint_names = tuple(names)
        self.qpos_index = np.array([model.jnt_qposadr[j] for j in ids], dtype=np.int64)
        self.dof_index = np.array([model.jnt_dofadr[j] for j in ids], dtype=np.int64)
        _refuse_coupled_dofs(model, self.dof_index)
        self._moved_elsewhere = _bodies_moved_elsewhere(model, self.dof_index)
        self._bodies = {model.body(i).name: i for i in range(model.nbody) if model.body(i).name}
        self._sites = {model.site(i).name: i for i in range(model.nsite) if model.site(i).name}
        self._site_body = [int(b) for b in model.site_bodyid]
        self._point_names = (*self._sites, *(b for b in self._bodies if b not in self._sites))
        self._point_set = frozenset(self._point_names)
        contiguous = np.array_equal(self.dof_index, np.arange(model.nv))
        self._dof_columns = self._ALL if contiguous else self.dof_index
        self._dof_block = (
            (slice(None), slice(None)) if contiguous else np.ix_(self.dof_index, self.dof_index)
        )
        self._diagonal = np.diag_indices(model.nv)
        self._layouts: dict[tuple[str, ...], _PointLayout] = {}
        # MuJoCo's Euler integrator treats joint damping D implicitly unless eulerdamp is
        # disabled: the velocity update solves (M + Δt D) q̈ = f. Using M + Δt D makes
        # a = c M⁻¹ the simulator's own.
        euler = model.opt.integrator == int(mujoco.mjtIntegrator.mjINT_EULER)
        off = int(mujoco.mjtDisableBit.mjDSBL_DAMPER) | int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
        damping_on = not model.opt.disableflags & off
        self._implicit_damping = (
            model.opt.timestep * model.dof_damping if euler and damping_on else np.zeros(model.nv)
        )

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._joint_names

    @property
    def point_names(self) -> tuple[str, ...]:
        return self._point_names

    @property
    def implicit_damping(self) -> FloatArray:
        """Δt D (nv,) that the state's mass matrix adds to M (0 unless Euler with damping)."""
        return self._implicit_damping.copy()

    def point_addresses(self, points: Sequence[str]) -> tuple[IntArray, IntArray, IntArray]:
        """For each point: its body id, 1 if it is a site (else 0), and its site or body id."""
        layout = self._layout(tuple(points))
        is_site = np.zeros(len(layout.bodies), dtype=np.int64)
        ids = np.zeros(len(layout.bodies), dtype=np.int64)
        is_site[layout.site_rows] = 1
        ids[layout.site_rows] = layout.site_ids
        ids[layout.body_rows] = layout.body_ids
        return np.array(layout.bodies, dtype=np.int64), is_site, ids

    def point_curvature(self, points: Sequence[str]) -> dict[str, PointCurvature]:
        """:class:`PointCurvature` of each point, from the anchors of the hinges that move
        it (read at ``qpos0``: the chain lengths do not depend on q). Raises for a point
        moved by a slide joint, whose reach has no such bound."""
        layout = self._layout(tuple(points))
        m, data = self.model, mujoco.MjData(self.model)
        mujoco.mj_kinematics(m, data)
        column = {int(dof): k for k, dof in enumerate(self.dof_index)}
        n = len(self.dof_index)
        bounds = {}
        for name, body in zip(points, layout.bodies, strict=True):
            site = self._sites.get(name)
            point = data.site_xpos[site] if site is not None else data.xpos[body]
            line = _ancestors(m, body)
            chain = [d for d in range(m.nv) if int(m.dof_bodyid[d]) in line]  # root first
            for dof in chain:
                joint = int(m.dof_jntid[dof])
                if m.jnt_type[joint] != mujoco.mjtJoint.mjJNT_HINGE or dof not in column:
                    raise InvalidInputError(
                        f"point {name!r}: joint {m.joint(joint).name!r} is not a controlled "
                        "hinge; the curvature bound of P3 (disturbance_bound > 0) covers "
                        "points moved by hinges only"
                    )
            anchors = [data.xanchor[int(m.dof_jntid[dof])] for dof in chain]
            columns = [column[dof] for dof in chain]
            bounds[name] = PointCurvature.of_chain(anchors, point, columns, n)
        return bounds

    def joint_limits(self) -> tuple[FloatArray, FloatArray]:
        """Position limits (lower, upper) of the joints; ±inf where a joint is unlimited."""
        ids = [self.model.joint(n).id for n in self._joint_names]
        limited = self.model.jnt_limited[ids].astype(bool)
        lower = np.where(limited, self.model.jnt_range[ids, 0], -np.inf)
        upper = np.where(limited, self.model.jnt_range[ids, 1], np.inf)
        return lower, upper

    def evaluate(self, q: ArrayLike, qdot: ArrayLike, points: Sequence[str] = ()) -> RobotState:
        q_arr, qdot_arr = check_state(q, qdot, len(self._joint_names))
        check_points(points, self._point_set, self._point_names)
        m, data = self.model, self._data
        if self.live_data is not None:
            data.qpos[:] = self.live_data.qpos
            data.qvel[:] = self.live_data.qvel
        data.qpos[self.qpos_index] = q_arr
        data.qvel[self.dof_index] = qdot_arr
        compute_dynamics(m, data)
        return self._read(data, q_arr, qdot_arr, points)

    @property
    def body_parts(self) -> tuple[str, ...]:
        """Names of the body parts :meth:`body_terms` splits M and the bias into:
        ``"<body>.mass"`` (its mass at its centre of mass) and ``"<body>.inertia"`` (its
        rotational inertia about it) for every body the controlled joints move."""
        return tuple(name for name, _ in self._part_models)

    def body_terms(self, q: ArrayLike, qdot: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(n_b (parts, n) in N·m, M_b (parts, n, n)): each body part's share of C q̇ + g
        and of M at (q, q̇), in the order of :attr:`body_parts`. They sum to the bias
        without passive forces and to M without armature (and Δt D).

        Each share is MuJoCo's on a copy of the model in which only that part has mass or
        inertia (M and the bias are linear in each body's mass and rotational inertia about
        a fixed centre of mass). The model error bound uses them (``core.robust``,
        docs/guarantee.md P1′).
        """
        q_arr, qdot_arr = check_state(q, qdot, len(self._joint_names))
        parts, n = self._part_models, len(self._joint_names)
        bias, mass = np.empty((len(parts), n)), np.empty((len(parts), n, n))
        full = np.empty((self.model.nv, self.model.nv))
        for row, (_, (model, data)) in enumerate(parts):
            if self.live_data is not None:
                data.qpos[:] = self.live_data.qpos
                data.qvel[:] = self.live_data.qvel
            data.qpos[self.qpos_index] = q_arr
            data.qvel[self.dof_index] = qdot_arr
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            mujoco.mj_crb(model, data)
            mujoco.mj_comVel(model, data)
            mujoco.mj_rne(model, data, 0, data.qfrc_bias)
            mujoco.mj_fullM(model, data, full)
            bias[row] = data.qfrc_bias[self.dof_index]
            mass[row] = full[self._dof_block]
        return bias, mass

    @functools.cached_property
    def _part_models(self) -> list[tuple[str, tuple[mujoco.MjModel, mujoco.MjData]]]:
        """Per moved body with mass or inertia: (name, a model copy with only that part)."""
        m = self.model
        parts = []
        for body in bodies_moved_by(m, self.dof_index):
            name = m.body(body).name or f"body{body}"
            for part, field in (("mass", "body_mass"), ("inertia", "body_inertia")):
                if not np.any(getattr(m, field)[body]):
                    continue
                copy = copy_model(m)
                copy.body_mass[:] = 0.0
                copy.body_inertia[:] = 0.0
                copy.dof_armature[:] = 0.0  # the motors' inertia is no body's
                getattr(copy, field)[body] = getattr(m, field)[body]
                parts.append((f"{name}.{part}", (copy, mujoco.MjData(copy))))
        return parts

    def evaluate_data(self, data: mujoco.MjData, points: Sequence[str] = ()) -> RobotState:
        """Read the state of a live ``data`` on which ``mj_step1`` or ``mj_forward`` has run.

        Nothing is recomputed: M, C q̇ + g and the kinematics are those MuJoCo already
        computed for the current (qpos, qvel). This is the 1 kHz path of a shield.
        """
        q = data.qpos[self.qpos_index]
        qdot = data.qvel[self.dof_index]
        return self._read(data, q, qdot, points)

    def _layout(self, points: Sequence[str]) -> _PointLayout:
        """Checked site/body ids of ``points``, cached per tuple of names (a shield's is fixed)."""
        key = points if isinstance(points, tuple) else None
        layout = self._layouts.get(key) if key is not None else None
        if layout is not None:
            return layout
        check_points(points, self._point_set, self._point_names)
        sites = [self._sites.get(name) for name in points]
        bodies = [
            self._site_body[site] if site is not None else self._bodies[name]
            for name, site in zip(points, sites, strict=True)
        ]
        for name, body in zip(points, bodies, strict=True):
            if self._moved_elsewhere[body]:
                raise InvalidInputError(
                    f"point {name!r} moves with a joint outside {list(self._joint_names)} or "
                    "with a mocap body: the shield cannot predict it from the joints it "
                    "controls; pass its position to the constraint as a function of time "
                    "instead (as MovingSpheres' centres are)"
                )
        site_rows = [row for row, site in enumerate(sites) if site is not None]
        body_rows = [row for row, site in enumerate(sites) if site is None]
        layout = _PointLayout(
            bodies=bodies,
            site_rows=np.array(site_rows, dtype=np.int64),
            site_ids=np.array([sites[row] for row in site_rows], dtype=np.int64),
            body_rows=np.array(body_rows, dtype=np.int64),
            body_ids=np.array([bodies[row] for row in body_rows], dtype=np.int64),
            index={name: row for row, name in enumerate(points)},
        )
        if key is not None:
            self._layouts[key] = layout
        return layout

    def _read(
        self, data: mujoco.MjData, q: FloatArray, qdot: FloatArray, points: Sequence[str]
    ) -> RobotState:
        """M, bias (C q̇ + g − passive forces) and point kinematics from computed ``data``.

        Every array of the returned state is its own (a later read does not change it).
        """
        m = self.model
        layout = self._layout(points)
        nv = m.nv
        mass = np.empty((nv, nv))
        mujoco.mj_fullM(m, data, mass)
        mass[self._diagonal] += self._implicit_damping
        bias = data.qfrc_bias - data.qfrc_passive
        k = len(layout.bodies)
        positions = np.empty((k, 3))
        positions[layout.site_rows] = data.site_xpos[layout.site_ids]
        positions[layout.body_rows] = data.xpos[layout.body_ids]
        jacobians = np.empty((k, 3, nv))
        jacobian_dots = np.empty((k, 3, nv))
        for row, body in enumerate(layout.bodies):  # MuJoCo has no batched point Jacobian
            mujoco.mj_jac(m, data, jacobians[row], None, positions[row], body)
            mujoco.mj_jacDot(m, data, jacobian_dots[row], None, positions[row], body)
        jdot_qdot = jacobian_dots @ data.qvel
        if self._dof_columns is not self._ALL:
            mass = mass[self._dof_block]
            jacobians = jacobians[:, :, self._dof_columns]
            jacobian_dots = jacobian_dots[:, :, self._dof_columns]
        return RobotState(
            q=q,
            qdot=qdot,
            mass_matrix=mass,
            bias=bias[self._dof_columns],
            point_index=layout.index,
            positions=positions,
            jacobians=jacobians,
            jdot_qdot=jdot_qdot,
            jacobian_dots=jacobian_dots,
        )


def _ancestors(model: mujoco.MjModel, body: int) -> set[int]:
    """``body`` and every body above it up to the world (id 0)."""
    line = {body}
    while body > 0:
        body = int(model.body_parentid[body])
        line.add(body)
    return line


@dataclass(frozen=True, slots=True)
class _PointLayout:
    """Where each requested point's position lives in MjData, and its body."""

    bodies: list[int]
    site_rows: IntArray
    site_ids: IntArray
    body_rows: IntArray
    body_ids: IntArray
    index: dict[str, int]


def _refuse_coupled_dofs(model: mujoco.MjModel, dofs: NDArray[np.int64]) -> None:
    """Raise if a degree of freedom outside ``dofs`` shares a kinematic chain with one in it.

    M_ij ≠ 0 only for dofs on one chain (one an ancestor of the other); such a dof moves
    the chosen joints through M (a passive pole on a driven cart), so M and the bias of
    the chosen joints alone are not their dynamics: q̈ would need the full M⁻¹.
    """
    chosen = [int(d) for d in dofs]
    ancestors: list[set[int]] = []
    for dof in range(model.nv):
        parent, line = int(model.dof_parentid[dof]), set()
        while parent >= 0:
            line.add(parent)
            parent = int(model.dof_parentid[parent])
        ancestors.append(line)
    for other in range(model.nv):
        if other in chosen:
            continue
        for dof in chosen:
            if other in ancestors[dof] or dof in ancestors[other]:
                raise InvalidInputError(
                    f"joint {model.joint(model.dof_jntid[other]).name!r} is not among the "
                    f"chosen joints but shares a kinematic chain with "
                    f"{model.joint(model.dof_jntid[dof]).name!r}: the mass matrix couples them, "
                    "so the chosen joints' M and bias alone are not their dynamics; choose it "
                    "too, or remove or weld it in the model"
                )


def bodies_moved_by(model: mujoco.MjModel, dofs: ArrayLike) -> IntArray:
    """Ids of the bodies that one of the degrees of freedom ``dofs`` moves (the bodies
    below them in the kinematic tree)."""
    chosen = {int(d) for d in np.asarray(dofs)}
    moved = np.zeros(model.nbody, dtype=bool)
    for body in range(1, model.nbody):  # MuJoCo orders parents before their children
        start, count = int(model.body_dofadr[body]), int(model.body_dofnum[body])
        own = any(d in chosen for d in range(start, start + count))
        moved[body] = moved[model.body_parentid[body]] or own
    return np.flatnonzero(moved)


def _bodies_moved_elsewhere(model: mujoco.MjModel, dofs: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Per body: whether it, or a body it hangs from, has a degree of freedom outside
    ``dofs`` or is a mocap body — a point there moves in ways the chosen joints' state
    does not say (``evaluate`` would put it where ``qpos0`` or the model's mocap put it)."""
    chosen = {int(d) for d in dofs}
    moved = np.zeros(model.nbody, dtype=bool)
    for body in range(1, model.nbody):  # MuJoCo orders parents before their children
        start, count = int(model.body_dofadr[body]), int(model.body_dofnum[body])
        own = any(d not in chosen for d in range(start, start + count)) if count else False
        moved[body] = moved[model.body_parentid[body]] or own or model.body_mocapid[body] >= 0
    return moved
