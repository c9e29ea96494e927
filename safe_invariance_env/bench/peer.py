"""The peer: the same torque problem as a CBF-QP safety filter written the common way, in cvxpy.

    τ = argmin ‖τ − τ_no‖²  s.t.  A τ ≤ h,  τ_min ≤ τ ≤ τ_max

with a ``cp.Variable`` τ and the rows as ``cp.Parameter`` objects, so that cvxpy compiles
the problem once (DPP) and each call only sets the parameter values and solves — the
form most CBF-QP filters in Python take. :func:`solve_rebuilt` builds the problem anew
every call, as naive filters do. Needs the ``bench`` extra (``pip install -e '.[bench]'``).
"""

from __future__ import annotations

import importlib.util

import numpy as np

from safe_invariance_env.core.torque_problem import TorqueProblem
from safe_invariance_env.type_aliases import FloatArray

#: Solvers tried through cvxpy, in order of preference, when installed.
PEER_SOLVERS = ("CLARABEL", "DAQP")
_NO_ROW = 1e9  # h of a padding row 0·τ ≤ h (rows left out of the problem)


def available() -> bool:
    """True if cvxpy can be imported."""
    return importlib.util.find_spec("cvxpy") is not None


def solvers() -> tuple[str, ...]:
    """The PEER_SOLVERS that cvxpy has on this installation."""
    import cvxpy as cp

    installed = set(cp.installed_solvers())
    return tuple(name for name in PEER_SOLVERS if name in installed)


class CvxpyCbfQp:
    """A parametrised cvxpy QP for ``rows`` rows and ``n`` torques, compiled on first solve."""

    def __init__(self, rows: int, n: int, solver: str) -> None:
        import cvxpy as cp

        self.rows, self.solver = rows, solver
        self.tau = cp.Variable(n)
        self.tau_nominal = cp.Parameter(n)
        self.A = cp.Parameter((rows, n))
        self.h = cp.Parameter(rows)
        self.lower = cp.Parameter(n)
        self.upper = cp.Parameter(n)
        self.problem = cp.Problem(
            cp.Minimize(cp.sum_squares(self.tau - self.tau_nominal)),
            [self.A @ self.tau <= self.h, self.tau >= self.lower, self.tau <= self.upper],
        )
        assert self.problem.is_dpp()

    def solve(self, problem: TorqueProblem) -> FloatArray:
        """τ for one torque problem (rows left out of ``problem`` become padding rows)."""
        k = problem.G.shape[0]
        A = np.zeros((self.rows, problem.n))
        h = np.full(self.rows, _NO_ROW)
        A[:k], h[:k] = problem.G, problem.h
        self.A.value, self.h.value = A, h
        self.tau_nominal.value = problem.tau_nominal
        self.lower.value, self.upper.value = problem.lower, problem.upper
        self.problem.solve(solver=self.solver)
        return np.asarray(self.tau.value, dtype=float)


def solve_rebuilt(problem: TorqueProblem, solver: str) -> FloatArray:
    """The same QP built from constants and compiled anew for this one call."""
    import cvxpy as cp

    tau = cp.Variable(problem.n)
    constraints = [problem.G @ tau <= problem.h, tau >= problem.lower, tau <= problem.upper]
    cp.Problem(cp.Minimize(cp.sum_squares(tau - problem.tau_nominal)), constraints).solve(
        solver=solver
    )
    return np.asarray(tau.value, dtype=float)
