"""The contract of the shield's part of a compiled env step, declared once.

Who builds these arrays (``wrappers.compiled_loop.CompiledShieldLoop``), who reads them
(``wrappers.shield_loop_kernels``, an env's compiled env step) and who reads their
telemetry back (``wrappers.telemetry``) take the names from here: the array groups as
namedtuples (:class:`ShieldArrays`, :class:`LiveArrays`), the telemetry fields of the int
and real arrays (:data:`SI`, :data:`SR`) and the premise-break bits. No numba here: the
Python side imports it without the kernels.
"""

from __future__ import annotations

from collections import namedtuple
from typing import Any

import numpy as np

from safe_invariance_env.shield.compiled.layout import record_fields

#: The shield's and the premise monitor's integer telemetry of an env step (``ints``).
SI: Any = record_fields(
    "ShieldInts",
    "status feasible steps active infeasible first_infeasible broken first_break clock",
)
"""status: the shield kernel's at the latest physics step (layout.STATUS_*); feasible: 1 if
the latest torque problem was; steps: shielded physics steps; active: of them corrected
(‖τ_c − τ_no‖ > 1e-9 N·m); infeasible: of them infeasible; first_infeasible, first_break:
the first such physics step (−1: none); broken: the BREAK_* bits; clock: the clock id."""
#: The real telemetry of an env step (``reals``).
SR: Any = record_fields(
    "ShieldReals", "correction phi_max solve_time step_start disturbance last_time force_bound"
)
"""correction: largest ‖τ_c − τ_no‖ (N·m); phi_max: largest Φ; solve_time: shield time summed
over the shielded physics steps (s); step_start: clock at the latest shield step's start;
disturbance: δ (N·m); last_time: shield time of the latest physics step (s); force_bound:
δ + ‖b‖₂ (N·m), what the force residual may reach (``PremiseMonitor.force_bound``)."""

#: The shield-time histogram (``wrappers.latency``): bins per decade of seconds, the lower
#: edge of the first bin (s) and the bin count (0.1 µs … 10 s).
LATENCY_PER_DECADE = 50
LATENCY_FLOOR = 1e-7
LATENCY_BINS = 8 * LATENCY_PER_DECADE

#: The arrays of the shield's part of a compiled env step (``CompiledShieldLoop.begin``):
#: the shield's four workspace arrays; each sphere block's first sphere; the binding-row
#: mask; the controlled dofs; the monitors' bounds (K, 4 + S), previous time (K,) and
#: (c, ċ) (K, 2, S, 3); a timespec; two Jacobian scratches (3, nv); the int and real
#: telemetry; the compiled shield's scratch MjData (for the exact chain and the row values
#: of a state, ``shield.compiled.chain``): its pointers, qpos, site_xpos, xpos and the qpos
#: its other degrees of freedom are copied from before each use (the robot model's
#: ``live_data``; empty: none, as ``MujocoHandles.scratch``); ``exact`` (1,): 1 if the loop
#: checks the exact chain; the human at t + Δt (3, S, 3); the friction-loss bound b (n,),
#: the certified |τ_ext,j| T (n, or empty: not monitored; ``PremiseMonitor.external_budget``),
#: and the prediction of the latest physics step, M̃ (n, n), M̃ q̇/Δt + τ + τ_ext − n (n,) and
#: q (n,) at its start, with the joints' ``qpos`` addresses (``PremiseMonitor.friction``,
#: ``.mass``, ``.momentum``, ``.position``, ``.qpos_index``); the run's shield times per
#: physics step, counts (LATENCY_BINS,) and maximum (1,) (``LatencyHistogram``).
ShieldArrays = namedtuple(
    "ShieldArrays",
    "spec consts work iwork sphere_first binding dofs friction external_budget mass momentum "
    "position qpos_index bounds "
    "previous_time previous timespec "
    "jac jac_rotation ints reals scratch_handles scratch_qpos scratch_site_xpos "
    "scratch_xpos scratch_live_qpos exact human_next safety_room safety_keep_out "
    "safety_spheres safety_ints safety_reals latency latency_max",
)
"""(continued) for an env that reports no safety of its own (``ConstraintSafety``), the
rows' preference room, their keep-out and sphere masks (int 0/1) and the safety
telemetry (fields :data:`SAFETY_INTS`, :data:`SAFETY_REALS`); all empty otherwise."""
#: The safety telemetry of an env step from the shield's rows (``ConstraintSafety``).
SAFETY_INTS: Any = record_fields("SafetyInts", "violations limit_violations first_violation")
SAFETY_REALS: Any = record_fields("SafetyReals", "min_distance h_max")
#: The live MjData arrays a compiled env step reads and writes.
LiveArrays = namedtuple(
    "LiveArrays",
    "qpos qvel ctrl xfrc_applied xipos site_xpos xpos qfrc_bias qfrc_passive qfrc_constraint "
    "qfrc_applied",
)


def live_arrays(data: Any) -> LiveArrays:
    """The :class:`LiveArrays` of a MjData (views of its own memory)."""
    return LiveArrays(*(getattr(data, name) for name in LiveArrays._fields))


#: Premise-break bits, one per reason of wrappers/premises.py that the loop checks, and
#: the reasons by bit.
BREAK_CONTACT = 1
BREAK_EXTERNAL_TORQUE = 2
BREAK_HUMAN_ACCELERATION = 4
BREAK_INFEASIBLE = 8
BREAK_HUMAN_IN_CYLINDER = 16
BREAK_UNMODELLED_FORCE = 32
BREAK_INTEGRATOR = 64
BREAK_EXTERNAL_TORQUE_BUDGET = 128
BREAK_REASONS = (
    (BREAK_CONTACT, "contact"),
    (BREAK_EXTERNAL_TORQUE, "external_torque"),
    (BREAK_HUMAN_ACCELERATION, "human_acceleration"),
    (BREAK_INFEASIBLE, "infeasible"),
    (BREAK_HUMAN_IN_CYLINDER, "human_in_cylinder"),
    (BREAK_UNMODELLED_FORCE, "unmodelled_force"),
    (BREAK_INTEGRATOR, "integrator"),
    (BREAK_EXTERNAL_TORQUE_BUDGET, "external_torque_budget"),
)


def no_scratch_arrays(spheres: int) -> dict[str, np.ndarray]:
    """The scratch fields of :class:`ShieldArrays` for an unshielded env step (never read)."""
    return {
        "scratch_handles": np.zeros(2, dtype=np.uint64),
        "scratch_qpos": np.zeros(0),
        "scratch_site_xpos": np.zeros((0, 3)),
        "scratch_xpos": np.zeros((0, 3)),
        "scratch_live_qpos": np.zeros(0),
        "exact": np.zeros(1, dtype=np.int64),
        "human_next": np.zeros((3, spheres, 3)),
    }


def no_shield_arrays(dofs: int, spheres: int) -> ShieldArrays:
    """:class:`ShieldArrays` for an unshielded env step (never read; the same types as a
    shield's, so that one compiled specialisation serves both)."""
    return ShieldArrays(
        spec=np.zeros(0, dtype=np.int64),
        consts=np.zeros(0),
        work=np.zeros(0),
        iwork=np.zeros(0, dtype=np.int64),
        sphere_first=np.zeros(0, dtype=np.int64),
        binding=np.zeros(0, dtype=np.int64),
        dofs=np.zeros(0, dtype=np.int64),
        friction=np.zeros(0),
        external_budget=np.zeros(0),
        mass=np.zeros((0, 0)),
        momentum=np.zeros(0),
        position=np.zeros(0),
        qpos_index=np.zeros(0, dtype=np.int64),
        bounds=np.zeros((0, 2)),
        previous_time=np.zeros(0),
        previous=np.zeros((0, 2, spheres, 3)),
        timespec=np.zeros(2, dtype=np.int64),
        jac=np.zeros((3, dofs)),
        jac_rotation=np.zeros((3, dofs)),
        ints=np.zeros(len(SI), dtype=np.int64),
        reals=np.zeros(len(SR)),
        **no_scratch_arrays(spheres),
        **no_safety_arrays(),
        latency=np.zeros(LATENCY_BINS, dtype=np.int64),
        latency_max=np.zeros(1),
    )


def no_safety_arrays() -> dict[str, np.ndarray]:
    """The safety fields of :class:`ShieldArrays` for an env that reports its own."""
    return {
        "safety_room": np.zeros(0),
        "safety_keep_out": np.zeros(0, dtype=np.int64),
        "safety_spheres": np.zeros(0, dtype=np.int64),
        "safety_ints": np.zeros(len(SAFETY_INTS), dtype=np.int64),
        "safety_reals": np.zeros(len(SAFETY_REALS)),
    }
