"""The constraint types with compiled rows: one entry each, in :data:`COMPILED_TYPES`.

A type's entry is its class: the class carries its kernels (``Constraint.compiled_rows``,
written beside its numpy ``rows`` in its own module), the layout of its block's data
(``Constraint.compiled_data``) and an instance for the parity tests
(``Constraint.example``). A block's kind is its type's index here; the kernels below
dispatch on it over this one tuple, so a new type is compiled — and parity-tested
(``tests/test_compiled_rows.py``) — once it is added to :data:`COMPILED_TYPES`.

Exact types are listed: a subclass may change ``rows``, and then runs in Python.
"""

from __future__ import annotations

import warnings

import numpy as np
from numba import literal_unroll
from numba.core.errors import NumbaExperimentalFeatureWarning

from safe_invariance_env._jit import kernel
from safe_invariance_env.constraints.base import CompiledRows, Constraint, RowInputs, RowOutputs
from safe_invariance_env.constraints.cartesian import (
    Box,
    CartesianSpeedLimit,
    HalfSpaces,
    InsideCylinder,
)
from safe_invariance_env.constraints.joint_limits import JointPositionLimits, JointVelocityLimits
from safe_invariance_env.constraints.sphere import MovingSpheres
from safe_invariance_env.shield.compiled.layout import S
from safe_invariance_env.shield.compiled.views import mat

#: The compiled constraint types; a block's kind is the index of its type.
COMPILED_TYPES: tuple[type[Constraint], ...] = (
    MovingSpheres,
    HalfSpaces,
    Box,
    JointPositionLimits,
    JointVelocityLimits,
    CartesianSpeedLimit,
    InsideCylinder,
)
#: The kind of blocks whose rows Python computes (FunctionConstraint, other classes).
PYTHON_BLOCK = -1


def _compiled(kind: type[Constraint]) -> CompiledRows:
    compiled = kind.compiled_rows
    assert compiled is not None, f"{kind.__name__} is listed but has no compiled_rows"
    return compiled


_ENTRIES = tuple(_compiled(kind) for kind in COMPILED_TYPES)
ROW_KERNELS = tuple(entry.rows for entry in _ENTRIES)
VALUE_KERNELS = tuple(entry.values for entry in _ENTRIES)
#: Per kind: every row's c is ±e_j of joint ints[1 + r], ċ = 0.
UNIT_ROWS = np.array([entry.unit_rows for entry in _ENTRIES], dtype=np.bool_)
#: Per kind: the values at the predicted state need J there.
NEXT_JACOBIANS = np.array([entry.next_jacobians for entry in _ENTRIES], dtype=np.bool_)

# The kernels are called through numba's first-class function type (a pointer call per
# block), which numba still labels experimental; every kind's kernels are parity-tested
# against its numpy rows.
warnings.filterwarnings(
    "ignore",
    message="First-class function type feature is experimental",
    category=NumbaExperimentalFeatureWarning,
)


def kind_of(constraint: Constraint) -> int:
    """The block kind of ``constraint``: its exact type's index, or :data:`PYTHON_BLOCK`."""
    kind = type(constraint)
    return COMPILED_TYPES.index(kind) if kind in COMPILED_TYPES else PYTHON_BLOCK


@kernel
def block_rows(spec, consts, inputs, out):
    """Every compiled block's rows into ``out`` (:class:`RowOutputs`) from ``inputs``
    (:class:`RowInputs`), each by its type's kernel."""
    blocks = mat(spec, spec, S.blocks)
    for b in range(blocks.shape[0]):
        kind, row = blocks[b, 0], blocks[b, 1]
        ints, values = spec[blocks[b, 2] :], consts[blocks[b, 3] :]
        index = 0
        for rows in literal_unroll(ROW_KERNELS):
            if index == kind:
                rows(row, ints, values, inputs, out)
            index += 1  # noqa: SIM113 (literal_unroll has no enumerate)


@kernel
def block_values(spec, consts, inputs, y):
    """Every compiled block's y into ``y`` from ``inputs`` (at a predicted state)."""
    blocks = mat(spec, spec, S.blocks)
    for b in range(blocks.shape[0]):
        kind, row = blocks[b, 0], blocks[b, 1]
        ints, values = spec[blocks[b, 2] :], consts[blocks[b, 3] :]
        index = 0
        for values_of in literal_unroll(VALUE_KERNELS):
            if index == kind:
                values_of(row, ints, values, inputs, y)
            index += 1  # noqa: SIM113 (literal_unroll has no enumerate)


__all__ = [
    "COMPILED_TYPES",
    "NEXT_JACOBIANS",
    "PYTHON_BLOCK",
    "UNIT_ROWS",
    "RowInputs",
    "RowOutputs",
    "block_rows",
    "block_values",
    "kind_of",
]
