"""Math core of invariance control: no simulator, no gym.

* :mod:`~safe_invariance_env.core.invariance` — Φ (22)–(23), z_c (26)–(33), sampled bound, K (34)
* :mod:`~safe_invariance_env.core.torque_problem` — the torque problem (36) with bounds
* :mod:`~safe_invariance_env.core.solvers` — solvers by name, infeasible fallback
* :mod:`~safe_invariance_env.core.boundedness` — the Lyapunov row of Theorem 3
* :mod:`~safe_invariance_env.core.controller` — all of it for one sample
"""

from safe_invariance_env.core.boundedness import lyapunov_row
from safe_invariance_env.core.controller import InvarianceController, InvarianceStep
from safe_invariance_env.core.invariance import (
    EXACT_CHAIN_MIN_SLOPE,
    MODES,
    PseudoInputBound,
    active_set,
    corrective_pseudo_input,
    euler_pseudo_input,
    invariance_function,
    sampled_pseudo_input,
    secant_extra,
)
from safe_invariance_env.core.solvers import (
    DEFAULT_SOLVER,
    InfeasibleProblemError,
    SolverNotFoundError,
    TorqueSolution,
    available_solvers,
    get_solver,
    minimum_violation_solution,
    solve_torque_problem,
)
from safe_invariance_env.core.torque_problem import LinearRows, TorqueProblem, build_torque_problem
from safe_invariance_env.core.validation import InvalidInputError

__all__ = [
    "DEFAULT_SOLVER",
    "EXACT_CHAIN_MIN_SLOPE",
    "MODES",
    "InfeasibleProblemError",
    "InvalidInputError",
    "InvarianceController",
    "InvarianceStep",
    "LinearRows",
    "PseudoInputBound",
    "SolverNotFoundError",
    "TorqueProblem",
    "TorqueSolution",
    "active_set",
    "available_solvers",
    "build_torque_problem",
    "corrective_pseudo_input",
    "euler_pseudo_input",
    "get_solver",
    "invariance_function",
    "lyapunov_row",
    "minimum_violation_solution",
    "sampled_pseudo_input",
    "secant_extra",
    "solve_torque_problem",
]
