"""The four flat arrays the kernels work on, laid out once per shield, and their views.

``spec`` (int64) holds the sizes, the offset of every section (``kernels.S_*``, ``C_*``,
``W_*``, ``I_*``) and the constraint blocks; ``consts`` (float64) the constants; ``work``
(float64) the per-step inputs, the model state, the rows and the results; ``iwork``
(int64) the warm start, the row ids and the status. Python reads and writes the same
memory through the numpy views of :class:`Workspace` (``ws.view(W_A)`` is a, (m, n)).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from safe_invariance_env.constraints.base import Constraint
from safe_invariance_env.constraints.cartesian import (
    Box,
    CartesianSpeedLimit,
    HalfSpaces,
    InsideCylinder,
)
from safe_invariance_env.constraints.joint_limits import JointPositionLimits, JointVelocityLimits
from safe_invariance_env.constraints.sphere import MovingSpheres
from safe_invariance_env.shield.compiled import kernels as k
from safe_invariance_env.type_aliases import FloatArray, IntArray

#: Constraint classes with compiled rows (exact types: a subclass may change ``rows``).
COMPILED_TYPES: dict[type, int] = {
    MovingSpheres: k.BLOCK_SPHERES,
    HalfSpaces: k.BLOCK_HALF_SPACES,
    Box: k.BLOCK_HALF_SPACES,
    JointPositionLimits: k.BLOCK_JOINT_POSITION,
    JointVelocityLimits: k.BLOCK_JOINT_VELOCITY,
    CartesianSpeedLimit: k.BLOCK_SPEED,
    InsideCylinder: k.BLOCK_CYLINDER,
}


@dataclass(frozen=True)
class Block:
    """One constraint's rows in the stack: ``rows`` rows from ``first_row``; ``sphere``
    is the first of its spheres in the centre arrays (sphere blocks only)."""

    constraint: Constraint
    kind: int
    first_row: int
    rows: int
    sphere: int = 0

    @property
    def spheres(self) -> slice:
        """This block's spheres in the centre arrays (sphere blocks)."""
        count = self.constraint.radii.shape[0] if self.kind == k.BLOCK_SPHERES else 0
        return slice(self.sphere, self.sphere + count)

    @property
    def center_shape(self) -> tuple[int, int]:
        """Shape (S, 3) of each of this block's c, ċ, c̈ (sphere blocks)."""
        return (self.spheres.stop - self.spheres.start, 3)


@dataclass(frozen=True)
class ShieldConstants:
    """What the layout needs from a TorqueShield (all validated there)."""

    constraints: Sequence[Constraint]
    points: tuple[str, ...]
    joints: int
    dofs: int
    gamma: FloatArray
    degree: IntArray
    drift_dt: FloatArray
    tau_min: FloatArray
    tau_max: FloatArray
    tau_reach: FloatArray
    dt: float
    lookahead: float
    disturbance_bound: float
    law: int
    compiled_qp: bool
    extra_rows: int
    feasibility_tol: float
    chain_iterations: int
    damping: FloatArray
    qpos_index: IntArray
    dof_index: IntArray
    point_body: IntArray
    point_site: IntArray
    point_id: IntArray


class Workspace:
    """spec, consts, work and iwork of one shield, with named views into them."""

    def __init__(self, constants: ShieldConstants) -> None:
        self.constants = constants
        n, nv, points = constants.joints, constants.dofs, constants.points
        point_row = {name: row for row, name in enumerate(points)}
        self.blocks: list[Block] = []
        block_ints: list[list[int]] = []
        block_values: list[list[float]] = []
        row = spheres = 0
        for constraint in constants.constraints:
            kind = COMPILED_TYPES.get(type(constraint), k.BLOCK_PYTHON)
            count = len(constraint.labels)
            ints, values = _block_data(constraint, kind, spheres, point_row)
            block = Block(constraint, kind, row, count, spheres)
            if kind == k.BLOCK_SPHERES:
                spheres += constraint.radii.shape[0]
            self.blocks.append(block)
            block_ints.append(ints)
            block_values.append(values)
            row += count
        m = row
        self.rows, self.spheres = m, spheres
        upper = np.flatnonzero(np.isfinite(constants.tau_max))
        lower = np.flatnonzero(np.isfinite(constants.tau_min))
        bound_joint = np.concatenate([upper, lower]).astype(np.int64)
        bound_sign = np.concatenate([np.ones(upper.size), -np.ones(lower.size)])
        bound_value = np.concatenate([constants.tau_max[upper], -constants.tau_min[lower]])
        bounds = bound_joint.size
        extra = constants.extra_rows
        stacked = m + extra + bounds
        kp = len(points)
        sizes = {  # section → (array, size)
            k.S_BLOCKS: ("spec", 4 * len(self.blocks)),
            k.S_DEGREE: ("spec", m),
            k.S_QPOS_INDEX: ("spec", n),
            k.S_DOF_INDEX: ("spec", n),
            k.S_POINT_BODY: ("spec", kp),
            k.S_POINT_SITE: ("spec", kp),
            k.S_POINT_ID: ("spec", kp),
            k.S_BOUND_JOINT: ("spec", bounds),
            k.C_SCALARS: ("consts", 6),
            k.C_GAMMA: ("consts", m),
            k.C_DRIFT_DT: ("consts", m),
            k.C_REACH: ("consts", n),
            k.C_DAMPING: ("consts", nv),
            k.C_BOUND_SIGN: ("consts", bounds),
            k.C_BOUND_VALUE: ("consts", bounds),
            k.W_TAU_NOMINAL: ("work", n),
            k.W_TAU_EXTERNAL: ("work", n),
            k.W_CENTERS: ("work", 9 * spheres),
            k.W_EXTRA_G: ("work", extra * n),
            k.W_EXTRA_H: ("work", extra),
            k.W_Q: ("work", n),
            k.W_QDOT: ("work", n),
            k.W_MASS: ("work", n * n),
            k.W_BIAS: ("work", n),
            k.W_POSITIONS: ("work", 3 * kp),
            k.W_JACOBIANS: ("work", 3 * kp * n),
            k.W_JACOBIAN_DOTS: ("work", 3 * kp * n),
            k.W_JDOT_QDOT: ("work", 3 * kp),
            k.W_FULL_MASS: ("work", nv * nv),
            k.W_FULL_JAC: ("work", 3 * nv),
            k.W_FULL_JAC_DOT: ("work", 3 * nv),
            k.W_Y: ("work", m),
            k.W_YDOT: ("work", m),
            k.W_C: ("work", m * n),
            k.W_C_DOT: ("work", m * n),
            k.W_D: ("work", m),
            k.W_MASS_INVERSE: ("work", n * n),
            k.W_A: ("work", m * n),
            k.W_A_DOT: ("work", m * n),
            k.W_B: ("work", m),
            k.W_B_DOT: ("work", m),
            k.W_Y_CHAIN: ("work", m),
            k.W_YDOT_CHAIN: ("work", m),
            k.W_PHI: ("work", m),
            k.W_Z_MAX: ("work", m),
            k.W_Z_NOMINAL: ("work", m),
            k.W_QP_C: ("work", stacked * n),
            k.W_QP_D: ("work", stacked),
            k.W_QP_TOL: ("work", stacked),
            k.W_QP_RES_NOMINAL: ("work", stacked),
            k.W_QP_RESIDUAL: ("work", stacked),
            k.W_TAU: ("work", n),
            k.W_QP_SCRATCH: ("work", 3 * (n + 1) ** 2 + 5 * (n + 1)),
            k.W_TELEMETRY: ("work", 2),
            k.W_NEXT_CENTERS: ("work", 9 * spheres),
            k.W_NEXT_Q: ("work", n),
            k.W_NEXT_QDOT: ("work", n),
            k.W_NEXT_POSITIONS: ("work", 3 * kp),
            k.W_NEXT_JACOBIANS: ("work", 3 * kp * n),
            k.W_NEXT_Y: ("work", m),
            k.W_CHAIN_HISTORY: ("work", 2 + m),
            k.W_CHAIN_W: ("work", m),
            k.W_CHAIN_BOUND: ("work", m),
            k.W_CHAIN_Z: ("work", m),
            k.W_CHAIN_ROBUST: ("work", m),
            k.W_CHAIN_TOL: ("work", m),
            k.W_CHAIN_PREVIOUS: ("work", 2 * m),
            k.I_STATUS: ("iwork", 6),
            k.I_WARM: ("iwork", 2 + stacked),
            k.I_ROW_IDS: ("iwork", stacked),
            k.I_ACTIVE_ROWS: ("iwork", stacked),
            k.I_SET: ("iwork", n + 2),
            k.I_VIOLATED: ("iwork", stacked),
            k.I_WARM_KEPT: ("iwork", 2 + stacked),
        }
        assert len(sizes) == k.SECTIONS
        block_ints_size = sum(len(ints) for ints in block_ints)
        block_values_size = sum(len(values) for values in block_values)
        ends = {"spec": k.HEADER + k.SECTIONS, "consts": 0, "work": 0, "iwork": 0}
        offsets = np.zeros(k.SECTIONS, dtype=np.int64)
        for section, (array, size) in sorted(sizes.items()):
            offsets[section] = ends[array]
            ends[array] += size
        self.sizes = sizes
        self.shapes = {
            k.W_CENTERS: (3, spheres, 3),
            k.W_NEXT_CENTERS: (3, spheres, 3),
            k.W_EXTRA_G: (extra, n),
            k.W_MASS: (n, n),
            k.W_POSITIONS: (kp, 3),
            k.W_JACOBIANS: (kp, 3, n),
            k.W_JACOBIAN_DOTS: (kp, 3, n),
            k.W_JDOT_QDOT: (kp, 3),
            k.W_C: (m, n),
            k.W_C_DOT: (m, n),
            k.W_A: (m, n),
            k.W_A_DOT: (m, n),
            k.W_QP_C: (stacked, n),
        }
        self.offsets = offsets
        int_start, value_start = ends["spec"], ends["consts"]
        self.spec = np.zeros(int_start + block_ints_size, dtype=np.int64)
        self.consts = np.zeros(value_start + block_values_size)
        self.work = np.zeros(ends["work"])
        self.iwork = np.zeros(ends["iwork"], dtype=np.int64)
        header = self.spec[: k.HEADER]
        header[k.H_JOINTS], header[k.H_DOFS], header[k.H_POINTS] = n, nv, kp
        header[k.H_ROWS], header[k.H_EXTRA], header[k.H_BLOCKS] = m, extra, len(self.blocks)
        header[k.H_LAW], header[k.H_COMPILED_QP] = constants.law, int(constants.compiled_qp)
        header[k.H_BOUND_ROWS], header[k.H_SPHERES] = bounds, spheres
        self.spec[k.HEADER : k.HEADER + k.SECTIONS] = offsets
        table = self.view(k.S_BLOCKS).reshape(-1, 4)
        for b, (block, ints, values) in enumerate(
            zip(self.blocks, block_ints, block_values, strict=True)
        ):
            table[b] = (block.kind, block.first_row, int_start, value_start)
            self.spec[int_start : int_start + len(ints)] = ints
            self.consts[value_start : value_start + len(values)] = values
            int_start += len(ints)
            value_start += len(values)
        self.view(k.S_DEGREE)[:] = constants.degree
        self.view(k.S_QPOS_INDEX)[:] = constants.qpos_index
        self.view(k.S_DOF_INDEX)[:] = constants.dof_index
        self.view(k.S_POINT_BODY)[:] = constants.point_body
        self.view(k.S_POINT_SITE)[:] = constants.point_site
        self.view(k.S_POINT_ID)[:] = constants.point_id
        self.view(k.S_BOUND_JOINT)[:] = bound_joint
        self.view(k.C_SCALARS)[:] = (
            constants.dt,
            constants.lookahead,
            constants.disturbance_bound,
            constants.feasibility_tol,
            constants.dt**3,
            constants.chain_iterations,
        )
        self.view(k.C_GAMMA)[:] = constants.gamma
        self.view(k.C_DRIFT_DT)[:] = constants.drift_dt
        self.view(k.C_REACH)[:] = constants.tau_reach
        self.view(k.C_DAMPING)[:] = constants.damping
        self.view(k.C_BOUND_SIGN)[:] = bound_sign
        self.view(k.C_BOUND_VALUE)[:] = bound_value
        self.iwork[self.offsets[k.I_WARM]] = -1  # no warm start yet

    def view(self, section: int) -> np.ndarray:
        """The numpy view of one section, shaped as the kernels use it."""
        array, size = self.sizes[section]
        start = self.offsets[section]
        flat = getattr(self, array)[start : start + size]
        shape = self.shapes.get(section)
        return flat if shape is None else flat.reshape(shape)


def _block_data(
    constraint: Constraint, kind: int, first_sphere: int, point_row: dict[str, int]
) -> tuple[list[int], list[float]]:
    """The ints (spec) and values (consts) of one block, as ``kernels.BLOCK_*`` documents."""
    if kind == k.BLOCK_SPHERES:
        assert isinstance(constraint, MovingSpheres)
        rows = [point_row[p] for p in constraint.points]
        count = constraint.radii.shape[0]
        return [len(rows), count, first_sphere, *rows], constraint.radii.tolist()
    if kind == k.BLOCK_HALF_SPACES:
        assert isinstance(constraint, HalfSpaces)
        rows = [point_row[p] for p in constraint.points]
        planes = constraint.normals.shape[0]
        return [len(rows), planes, *rows], [
            *constraint.normals.ravel().tolist(),
            *constraint.offsets.tolist(),
        ]
    if kind in (k.BLOCK_JOINT_POSITION, k.BLOCK_JOINT_VELOCITY):
        assert isinstance(constraint, JointPositionLimits | JointVelocityLimits)
        joints = constraint.joints.tolist()
        return [len(joints), *joints], [*constraint.signs.tolist(), *constraint.bounds.tolist()]
    if kind == k.BLOCK_SPEED:
        assert isinstance(constraint, CartesianSpeedLimit)
        rows = [point_row[p] for p in constraint.points]
        return [len(rows), *rows], [constraint.max_speed]
    if kind == k.BLOCK_CYLINDER:
        assert isinstance(constraint, InsideCylinder)
        rows = [point_row[p] for p in constraint.points]
        return [len(rows), *rows], [*constraint.axis.tolist(), constraint.radius]
    return [], []
