"""The shield's per-physics-step math as numba kernels, compiled once per machine and cached.

Every kernel mirrors a reference function of the numpy backend operation by operation, so
the answers agree to round-off (matrix products sum in a different order than BLAS). The
entry points are here; each concern has its module:

===========================  ===============================================================
module                       reference
===========================  ===============================================================
:mod:`.reads`                ``MujocoRobotModel._read`` (M + Δt D, bias, p, J, J̇, J̇q̇)
:mod:`.registry`             every compiled constraint type's ``rows``, eqs. (44)–(46)
:mod:`.law`                  ``ConstraintSet.rows`` (a = c M⁻¹, b, eqs. (12)–(17)),
                             ``NumpyBackend.euler_chain``, ``PseudoInputLaw`` (Φ, z_c)
:mod:`.qp`                   ``assemble_unchecked``, ``stack_rows``, ``solve_torque_problem``
                             with ``solve_active_set`` ((42), then Goldfarb–Idnani)
:mod:`.chain`                ``NumpyBackend.exact_chain_step`` (docs/guarantee.md §4), and
                             ``ConstraintSet.values`` at a state MuJoCo has not forwarded
===========================  ===============================================================

Data travel in the four flat arrays that :mod:`.layout` declares. A kernel returns a
status code (``layout.STATUS_*``); anything it does not handle (infeasible torque
problem, M not positive definite, non-finite input) is reported, and the Python side runs
the reference for it.
"""

from __future__ import annotations

import numpy as np

from safe_invariance_env._jit import kernel
from safe_invariance_env.shield.compiled.chain import exact_chain, state_values
from safe_invariance_env.shield.compiled.law import chain_and_law, stack
from safe_invariance_env.shield.compiled.layout import (
    HEADER,
    STATUS,
    STATUS_CHAIN_UNMET,
    STATUS_INFEASIBLE,
    STATUS_NOMINAL,
    STATUS_NOT_FINITE,
    STATUS_NOT_POSITIVE_DEFINITE,
    STATUS_PYTHON_SOLVER,
    STATUS_SOLVED,
    TELEMETRY,
    S,
)
from safe_invariance_env.shield.compiled.qp import assemble, solve_and_record, solve_stacked
from safe_invariance_env.shield.compiled.reads import read_mujoco
from safe_invariance_env.shield.compiled.registry import RowInputs, RowOutputs, block_rows
from safe_invariance_env.shield.compiled.views import mat, ten, vec

__all__ = [
    "STATUS_CHAIN_UNMET",
    "STATUS_INFEASIBLE",
    "STATUS_NOMINAL",
    "STATUS_NOT_FINITE",
    "STATUS_NOT_POSITIVE_DEFINITE",
    "STATUS_PYTHON_SOLVER",
    "STATUS_SOLVED",
    "constraint_rows",
    "exact_chain",
    "read_mujoco",
    "shield_data",
    "shield_data_exact",
    "solve_rows",
    "solve_stacked",
    "state_values",
]


@kernel
def constraint_rows(spec, consts, work):
    """y, ẏ, c, ċ, d of every compiled block from the model state in ``work``."""
    inputs = RowInputs(
        vec(work, spec, S.q),
        vec(work, spec, S.qdot),
        mat(work, spec, S.positions),
        ten(work, spec, S.jacobians),
        ten(work, spec, S.jacobian_dots),
        mat(work, spec, S.jdot_qdot),
        ten(work, spec, S.centers),
    )
    out = RowOutputs(
        vec(work, spec, S.y),
        vec(work, spec, S.ydot),
        mat(work, spec, S.c),
        mat(work, spec, S.c_dot),
        vec(work, spec, S.d),
    )
    block_rows(spec, consts, inputs, out)


@kernel
def _inputs_finite(spec, work):
    """Whether τ_no, τ_ext and the sphere centres are finite."""
    tau_no, tau_ext = vec(work, spec, S.tau_nominal), vec(work, spec, S.tau_external)
    centers = vec(work, spec, S.centers)
    total = 0.0
    for i in range(tau_no.shape[0]):
        total += tau_no[i] + tau_ext[i]
    for i in range(centers.shape[0]):
        total += centers[i]
    return np.isfinite(total)


@kernel
def solve_rows(spec, consts, work, iwork):
    """Rows → a, b → Euler chain → Φ, z_c → (36) → τ_c, and the telemetry; the status.

    The rows (y, ẏ, c, ċ, d) and the model state must be in ``work``.
    """
    status = vec(iwork, spec, S.status)
    status[STATUS.iterations] = 0
    if not _inputs_finite(spec, work):  # the reference raises the error for the culprit
        status[STATUS.code] = STATUS_NOT_FINITE
        return STATUS_NOT_FINITE
    if not stack(spec, consts, work):
        status[STATUS.code] = STATUS_NOT_POSITIVE_DEFINITE
        return STATUS_NOT_POSITIVE_DEFINITE
    if not chain_and_law(spec, consts, work):
        status[STATUS.code] = STATUS_NOT_FINITE
        return STATUS_NOT_FINITE
    phi = vec(work, spec, S.phi)
    telemetry = vec(work, spec, S.telemetry)
    telemetry[TELEMETRY.phi_max] = -np.inf
    for r in range(phi.shape[0]):
        telemetry[TELEMETRY.phi_max] = max(telemetry[TELEMETRY.phi_max], phi[r])
    rows, total_rows = assemble(spec, consts, work, iwork)
    status[STATUS.rows], status[STATUS.stacked] = rows, total_rows
    if spec[HEADER.compiled_qp] == 0:
        status[STATUS.code] = STATUS_PYTHON_SOLVER
        return STATUS_PYTHON_SOLVER
    return solve_and_record(spec, work, iwork, rows, total_rows)


@kernel
def shield_data(handles, mj, spec, consts, work, iwork):
    """One whole shield step on a live MjData after ``mj_step1``: reads, rows, solve.

    Only valid when every block is compiled (no Python rows, no extra rows).
    """
    read_mujoco(handles, mj, spec, consts, work)
    constraint_rows(spec, consts, work)
    return solve_rows(spec, consts, work, iwork)


@kernel
def shield_data_exact(handles, mj, scratch_handles, scratch, spec, consts, work, iwork, t):
    """:func:`shield_data`, then :func:`exact_chain` at time ``t`` (s) on the scratch MjData."""
    result = shield_data(handles, mj, spec, consts, work, iwork)
    return exact_chain(scratch_handles, scratch, spec, consts, work, iwork, t, result)
