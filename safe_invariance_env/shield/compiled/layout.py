"""The compiled shield's contract: every array a kernel reads or writes, declared once.

A shield's kernels work on four flat arrays (numba passes four arrays in ≈ 0.5 µs; a
namedtuple of 74 arrays would cost ≈ 12 µs per call): ``spec`` (int64: the header, the
section table, the constraint blocks), ``consts`` (float64 constants), ``work`` (float64
inputs, model state, rows and results) and ``iwork`` (int64 warm start, row ids, status).
:data:`SECTIONS` declares each part of them once — name, array, shape in terms of the
named sizes (:data:`SIZES`) — and everything else comes from that table:

* :data:`S`, the section ids by name (``S.tau``), which kernels use as compile-time constants;
* :class:`Layout`, the offsets and shapes for one shield's sizes, the four arrays and their
  numpy views (``layout.view("a")`` is a, (rows, joints)); it writes each section's offset
  and shape into ``spec``'s section table, so that a kernel's view
  (``kernels.vec(work, spec, S.a)`` and its 2-D and 3-D twins) needs no size of its own.

Small fixed records inside a section have named fields too (:data:`HEADER`,
:data:`SCALARS`, :data:`STATUS`, :data:`TELEMETRY`, :data:`HISTORY`).
"""

from __future__ import annotations

import math
from collections import namedtuple
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

#: The sizes a shield's layout depends on (``spec``'s header holds them).
SIZES = ("joints", "dofs", "points", "rows", "extra", "blocks", "bounds", "spheres")


def derived_sizes(sizes: Mapping[str, int]) -> dict[str, int]:
    """The named sizes with the ones derived from them: ``stacked`` (rows of the stacked
    system: constraint rows, extra rows, finite torque bounds), ``active_set`` (the working
    set's capacity), ``qp_scratch`` (the active-set solver's scratch) and ``warm``, ``history``,
    ``previous`` (the warm start; the exact chain's previous sample and attempt)."""
    n, m = sizes["joints"], sizes["rows"]
    stacked = m + sizes["extra"] + sizes["bounds"]
    return {
        **sizes,
        "stacked": stacked,
        "active_set": n + 2,
        "qp_scratch": 3 * (n + 1) ** 2 + 5 * (n + 1),
        "warm": 2 + stacked,
        "history": 2 + m,
        "previous": 2 * m,
    }


@dataclass(frozen=True)
class Section:
    """One part of a kernel array: ``shape`` entries are size names or literal counts."""

    name: str
    array: str
    shape: tuple[str | int, ...]
    doc: str


def _sections(array: str, rows: str) -> tuple[Section, ...]:
    """Sections of ``array`` from ``name | shape | doc`` lines (shape: space-separated)."""
    out = []
    for line in rows.strip().splitlines():
        name, shape, doc = (part.strip() for part in line.split("|", 2))
        dims = tuple(int(d) if d.isdigit() else d for d in shape.split())
        out.append(Section(name, array, dims, doc))
    return tuple(out)


#: Every section, in storage order within each array. ``work`` from ``y`` to ``z_nominal``
#: is the results region a ShieldStep copies: keep those sections together.
SECTIONS: tuple[Section, ...] = (
    *_sections(
        "spec",
        """
        blocks | blocks 4 | per constraint block: kind, first row, first index, first value
        degree | rows | relative degree of each row
        qpos_index | joints | qpos address of each joint
        dof_index | joints | dof address of each joint
        point_body | points | body of each robot point
        point_site | points | 1 if the point is a site
        point_id | points | site or body id of each point
        bound_joint | bounds | joint of each finite torque-bound row
        """,
    ),
    *_sections(
        "consts",
        """
        scalars | 6 | SCALARS
        gamma | rows | γ of each row
        drift_dt | rows | ρ Δt of each row
        reach | joints | max(|τ_min|, |τ_max|)
        damping | dofs | Δt D of the implicit joint damping
        bound_sign | bounds | +1 upper, −1 lower torque bound
        bound_value | bounds | τ_max or −τ_min
        """,
    ),
    *_sections(
        "work",
        """
        tau_nominal | joints | τ_no (N·m)
        tau_external | joints | measured τ_ext (N·m)
        centers | 3 spheres 3 | c, ċ, c̈ of every sphere
        extra_g | extra joints | extra rows G τ ≤ h (Theorem 3)
        extra_h | extra | h of the extra rows
        q | joints | joint positions
        qdot | joints | joint velocities
        mass | joints joints | M + Δt D of the controlled joints
        bias | joints | C q̇ + g − passive forces
        positions | points 3 | p of each point
        jacobians | points 3 joints | J of each point
        jacobian_dots | points 3 joints | J̇ of each point
        jdot_qdot | points 3 | J̇ q̇ of each point (all dofs)
        full_mass | dofs dofs | scratch: MuJoCo's full M
        full_jac | 3 dofs | scratch: a full Jacobian
        full_jac_dot | 3 dofs | scratch: a full J̇
        y | rows | y of each row
        ydot | rows | ẏ of each row
        c | rows joints | c of y^(r) = c q̈ + d
        c_dot | rows joints | ċ
        d | rows | d of y^(r) = c q̈ + d
        mass_inverse | joints joints | M⁻¹
        a | rows joints | a = c M⁻¹ (with the look-ahead)
        a_dot | rows joints | ċ M⁻¹
        b | rows | b of y^(r) = a τ + b
        b_dot | rows | ȧ-part of b
        y_chain | rows | y handed to the law
        ydot_chain | rows | ẏ handed to the law
        phi | rows | Φ of each row
        z_max | rows | z_c, the bound of each row
        z_nominal | rows | the law's nominal z
        qp_c | stacked joints | stacked C of (36) with the torque bounds
        qp_d | stacked | stacked d
        qp_tol | stacked | per-row tolerance
        qp_res_nominal | stacked | C τ_no − d
        qp_residual | stacked | C τ − d
        tau | joints | τ_c (N·m)
        qp_scratch | qp_scratch | the active-set solver's scratch
        telemetry | 2 | TELEMETRY
        next_centers | 3 spheres 3 | c, ċ, c̈ of every sphere at t + Δt
        next_q | joints | q⁺ of the predicted Euler step
        next_qdot | joints | v⁺ of the predicted Euler step
        next_positions | points 3 | p(q⁺)
        next_jacobians | points 3 joints | J(q⁺) (speed rows)
        next_y | rows | y_{k+1} = h(q⁺, t + Δt)
        chain_history | history | HISTORY, then y_{k−1}
        chain_w | rows | w_k = (y_k − y_{k−1})/Δt
        chain_bound | rows | z_c(y_k, w_k) of the exact chain
        chain_z | rows | z_k of the exact chain for τ_c
        chain_robust | rows | ‖a‖₂ δ
        chain_tol | rows | the check's tolerance
        chain_previous | previous | each row's bound and shortfall one attempt ago
        state_centers | 3 spheres 3 | c, ċ, c̈ of every sphere at an evaluated state's time
        state_q | joints | q of an evaluated state (``state_values``)
        state_qdot | joints | q̇ of an evaluated state
        state_positions | points 3 | p of each point at an evaluated state
        state_jacobians | points 3 joints | J of each point there (speed rows)
        state_y | rows | y of every row at an evaluated state
        """,
    ),
    *_sections(
        "iwork",
        """
        status | 6 | STATUS
        warm | warm | stacked size (−1: none), count, then the binding rows
        row_ids | stacked | row id of each G row (−1 − j: extra row j)
        active_rows | stacked | row ids of the G rows holding with equality
        active | active_set | the working active set
        violated | stacked | rows τ_no violates
        warm_kept | warm | the warm start, kept over the exact chain's re-solves
        """,
    ),
)

ARRAYS = ("spec", "consts", "work", "iwork")
_DTYPES = {"spec": np.int64, "consts": np.float64, "work": np.float64, "iwork": np.int64}

SectionIds = namedtuple("SectionIds", [section.name for section in SECTIONS])  # type: ignore[misc]
#: Each section's id by name: ``S.tau`` (compile-time constants in the kernels).
S: Any = SectionIds(*range(len(SECTIONS)))


def record_fields(name: str, fields: str) -> Any:
    """The positions of the named ``fields`` (space-separated) of a small fixed record,
    as a namedtuple of ints that kernels use as constants (``STATUS.binding``)."""
    kind = namedtuple(name, fields.split())  # type: ignore[misc]
    return kind(*range(len(kind._fields)))


#: ``spec[0 : len(HEADER)]``: the sizes and switches of one shield.
HEADER: Any = record_fields(
    "Header",
    "joints dofs points rows extra blocks law compiled_qp bounds extra_rows spheres",
)
#: The section table follows the header: per section, offset and three dimensions.
TABLE_START = len(HEADER)
TABLE_COLUMNS = 4
#: Fields of ``consts[scalars]``.
SCALARS: Any = record_fields(
    "Scalars", "dt lookahead disturbance_bound feasibility_tol dt_cubed chain_iterations"
)
#: Fields of ``iwork[status]``: the kernel's status code, solver iterations, G rows,
#: stacked rows, binding rows, one spare.
STATUS: Any = record_fields("Status", "code iterations rows stacked binding spare")
#: Fields of ``work[telemetry]``.
TELEMETRY: Any = record_fields("Telemetry", "correction_norm phi_max")
#: Fields at the start of ``work[chain_history]`` (then y_{k−1} of every row).
HISTORY: Any = record_fields("History", "set time")


class Layout:
    """The four arrays of one shield for ``sizes`` (:data:`SIZES`), with the header and the
    section table written, and ``extra_ints`` / ``extra_values`` free entries at the end of
    ``spec`` / ``consts`` for the constraint blocks' data (from :attr:`free_spec` and
    :attr:`free_consts` on)."""

    def __init__(self, sizes: Mapping[str, int], extra_ints: int = 0, extra_values: int = 0):
        missing = sorted(set(SIZES) - set(sizes))
        assert not missing, f"sizes missing {missing}"
        self.sizes = derived_sizes(sizes)
        self.shapes: dict[str, tuple[int, ...]] = {}
        self.offsets: dict[str, int] = {}
        ends = dict.fromkeys(ARRAYS, 0)
        ends["spec"] = TABLE_START + TABLE_COLUMNS * len(SECTIONS)
        for section in SECTIONS:
            shape = tuple(d if isinstance(d, int) else self.sizes[d] for d in section.shape)
            self.shapes[section.name] = shape
            self.offsets[section.name] = ends[section.array]
            ends[section.array] += math.prod(shape)
        self.free_spec, self.free_consts = ends["spec"], ends["consts"]
        ends["spec"] += extra_ints
        ends["consts"] += extra_values
        self.arrays = {name: np.zeros(ends[name], dtype=_DTYPES[name]) for name in ARRAYS}
        self.spec, self.consts = self.arrays["spec"], self.arrays["consts"]
        self.work, self.iwork = self.arrays["work"], self.arrays["iwork"]
        for field in SIZES:
            self.spec[getattr(HEADER, field)] = sizes[field]
        for section in SECTIONS:
            shape = self.shapes[section.name]
            row = TABLE_START + TABLE_COLUMNS * getattr(S, section.name)
            dims = (*shape, 1, 1, 1)[:3]
            self.spec[row : row + TABLE_COLUMNS] = (self.offsets[section.name], *dims)

    def view(self, name: str) -> np.ndarray:
        """The numpy view of section ``name``, in its declared shape."""
        section = SECTIONS[getattr(S, name)]
        start = self.offsets[name]
        flat = self.arrays[section.array][start : start + math.prod(self.shapes[name])]
        return flat.reshape(self.shapes[name])

    def span(self, first: str, last: str) -> slice:
        """The slice of their array from section ``first`` through section ``last``."""
        start = self.offsets[first]
        return slice(start, self.offsets[last] + math.prod(self.shapes[last]))


# Pseudo-input laws (``spec[HEADER.law]``).
LAW_SAMPLED = 0  # sampled mode, continuous plant
LAW_EULER = 1  # sampled mode, semi-implicit Euler plant: the Euler chain
LAW_PAPER = 2  # paper mode (26)–(33)

# Kernel results (``iwork[status][STATUS.code]``).
STATUS_NOMINAL = 0  # τ_no meets every row: τ_c = τ_no
STATUS_SOLVED = 1  # τ_c from the active-set solver, checked
STATUS_INFEASIBLE = 2  # no τ meets every row: run the slack-QP fallback
STATUS_NOT_POSITIVE_DEFINITE = 3  # M has no Cholesky factor: the reference solves with LU
STATUS_NOT_FINITE = 4  # an input or row is not finite: the reference raises the error
STATUS_PYTHON_SOLVER = 5  # rows and z_c done; a Python solver solves (36)
STATUS_CHAIN_UNMET = 6  # the exact chain still fails after its re-solves: infeasible (P4)
