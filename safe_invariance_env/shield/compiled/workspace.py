"""One shield's kernel arrays (:class:`~.layout.Layout`) filled from the shield's constants.

:class:`Workspace` computes the sizes, lays out the arrays, writes the constants and the
constraint blocks (each with its type's data, ``Constraint.compiled_data``) and gives
Python the same memory through named numpy views (``ws.view("a")`` is a, (rows, joints)).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from safe_invariance_env.constraints.base import Constraint
from safe_invariance_env.shield.compiled.layout import HEADER, SCALARS, Layout
from safe_invariance_env.shield.compiled.registry import PYTHON_BLOCK, kind_of
from safe_invariance_env.type_aliases import FloatArray, IntArray


@dataclass(frozen=True)
class Block:
    """One constraint's rows in the stack: ``rows`` rows from ``first_row``; ``sphere`` is
    the first of its spheres in the centre arrays (blocks that read sphere centres)."""

    constraint: Constraint
    kind: int
    first_row: int
    rows: int
    sphere: int = 0
    spheres: int = 0

    @property
    def compiled(self) -> bool:
        return self.kind != PYTHON_BLOCK

    @property
    def sphere_span(self) -> slice:
        """This block's spheres in the centre arrays."""
        return slice(self.sphere, self.sphere + self.spheres)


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


def _blocks(
    constraints: Sequence[Constraint], points: Sequence[str]
) -> tuple[list[Block], list[list[int]], list[list[float]]]:
    """The blocks of ``constraints`` in row order, with each compiled block's data."""
    point_row = {name: row for row, name in enumerate(points)}
    blocks, ints, values = [], [], []
    row = spheres = 0
    for constraint in constraints:
        kind = kind_of(constraint)
        count = len(constraint.labels)
        compiled = constraint.compiled_rows
        reads_centers = kind != PYTHON_BLOCK and compiled is not None and compiled.sphere_centers
        own = constraint.radii.shape[0] if reads_centers else 0  # type: ignore[attr-defined]
        data = constraint.compiled_data(point_row, spheres) if kind != PYTHON_BLOCK else ([], [])
        blocks.append(Block(constraint, kind, row, count, spheres, own))
        ints.append(data[0])
        values.append(data[1])
        row += count
        spheres += own
    return blocks, ints, values


class Workspace:
    """spec, consts, work and iwork of one shield, with named views into them."""

    def __init__(self, constants: ShieldConstants) -> None:
        self.constants = constants
        self.blocks, block_ints, block_values = _blocks(constants.constraints, constants.points)
        upper = np.flatnonzero(np.isfinite(constants.tau_max))
        lower = np.flatnonzero(np.isfinite(constants.tau_min))
        self.rows = sum(block.rows for block in self.blocks)
        self.spheres = sum(block.spheres for block in self.blocks)
        sizes = {
            "joints": constants.joints,
            "dofs": constants.dofs,
            "points": len(constants.points),
            "rows": self.rows,
            "extra": constants.extra_rows,
            "blocks": len(self.blocks),
            "bounds": upper.size + lower.size,
            "spheres": self.spheres,
        }
        self.layout = layout = Layout(sizes, sum(map(len, block_ints)), sum(map(len, block_values)))
        self.spec, self.consts, self.work, self.iwork = (
            layout.spec, layout.consts, layout.work, layout.iwork
        )  # fmt: skip
        self.spec[HEADER.law] = constants.law
        self.spec[HEADER.compiled_qp] = int(constants.compiled_qp)
        self._write_blocks(block_ints, block_values)
        self._write_constants(upper, lower)
        self.view("warm")[0] = -1  # no warm start yet

    def _write_blocks(self, block_ints: list[list[int]], block_values: list[list[float]]) -> None:
        table = self.view("blocks")
        int_start, value_start = self.layout.free_spec, self.layout.free_consts
        for b, (block, ints, values) in enumerate(
            zip(self.blocks, block_ints, block_values, strict=True)
        ):
            table[b] = (block.kind, block.first_row, int_start, value_start)
            self.spec[int_start : int_start + len(ints)] = ints
            self.consts[value_start : value_start + len(values)] = values
            int_start += len(ints)
            value_start += len(values)

    def _write_constants(self, upper: IntArray, lower: IntArray) -> None:
        constants = self.constants
        self.view("degree")[:] = constants.degree
        self.view("qpos_index")[:] = constants.qpos_index
        self.view("dof_index")[:] = constants.dof_index
        self.view("point_body")[:] = constants.point_body
        self.view("point_site")[:] = constants.point_site
        self.view("point_id")[:] = constants.point_id
        self.view("bound_joint")[:] = np.concatenate([upper, lower])
        self.view("bound_sign")[:] = np.concatenate([np.ones(upper.size), -np.ones(lower.size)])
        self.view("bound_value")[:] = np.concatenate(
            [constants.tau_max[upper], -constants.tau_min[lower]]
        )
        scalars = self.view("scalars")
        scalars[SCALARS.dt] = constants.dt
        scalars[SCALARS.lookahead] = constants.lookahead
        scalars[SCALARS.disturbance_bound] = constants.disturbance_bound
        scalars[SCALARS.feasibility_tol] = constants.feasibility_tol
        scalars[SCALARS.dt_cubed] = constants.dt**3
        scalars[SCALARS.chain_iterations] = constants.chain_iterations
        self.view("gamma")[:] = constants.gamma
        self.view("drift_dt")[:] = constants.drift_dt
        self.view("reach")[:] = constants.tau_reach
        self.view("damping")[:] = constants.damping

    def view(self, name: str) -> np.ndarray:
        """The numpy view of section ``name``, shaped as the kernels use it."""
        return self.layout.view(name)
