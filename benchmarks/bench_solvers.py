"""Median time of one torque-problem solve (36) per solver, 7 torques, 1/5/20 rows.

    .venv/bin/python benchmarks/bench_solvers.py [--repeats 2000]

Three kinds of problem, each with the Panda's torque bounds (87, 87, 87, 87, 12, 12, 12 N·m):

* ``free``: τ_no meets every row (the common case at 1 kHz: no correction);
* ``one row``: τ_no violates exactly one row, as when one human sphere becomes active;
* ``random``: rows through a feasible point with a large τ_no, so several rows and bounds
  are active (the hard case).

Times are wall-clock medians on this machine; compare ratios, not absolute values.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from safe_invariance_env.core import TorqueProblem, available_solvers, solve_torque_problem
from safe_invariance_env.core.torque_problem import build_torque_problem

TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])


def make_problems(kind: str, rows: int, count: int, seed: int = 0) -> list[TorqueProblem]:
    rng = np.random.default_rng(seed)
    problems = []
    for _ in range(count):
        G = rng.normal(size=(rows, 7))
        tau_nominal = rng.uniform(-0.3, 0.3, 7) * TAU_MAX
        slack = rng.uniform(0.5, 5.0, rows)
        if kind == "free":
            h = G @ tau_nominal + slack
        elif kind == "one row":
            h = G @ tau_nominal + slack * 50.0
            h[0] = G[0] @ tau_nominal - slack[0]
        else:
            h = G @ (rng.uniform(-0.2, 0.2, 7) * TAU_MAX) + slack
            tau_nominal = rng.uniform(-1.5, 1.5, 7) * TAU_MAX
        problems.append(build_torque_problem(G, np.zeros(rows), h, tau_nominal, -TAU_MAX, TAU_MAX))
    return problems


def median_us(problems: list[TorqueProblem], solver: str) -> tuple[float, float]:
    """Median and 99th percentile of one solve, in µs; also checks every answer is feasible."""
    times = np.empty(len(problems))
    for i, problem in enumerate(problems):
        start = time.perf_counter()
        result = solve_torque_problem(problem, solver)
        times[i] = time.perf_counter() - start
        if not result.feasible:
            raise RuntimeError(f"{solver} reported a feasible benchmark problem as infeasible")
    return float(np.median(times) * 1e6), float(np.percentile(times, 99) * 1e6)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2000, help="problems per cell")
    args = parser.parse_args()
    solvers = available_solvers()
    print(f"median [p99] µs per solve, {args.repeats} problems per cell, 7 torques")
    print(f"{'problem':<10}{'rows':>5}" + "".join(f"{s:>22}" for s in solvers))
    for kind in ("free", "one row", "random"):
        for rows in (1, 5, 20):
            problems = make_problems(kind, rows, args.repeats)
            cells = []
            for solver in solvers:
                solve_torque_problem(problems[0], solver)  # warm-up (imports, caches)
                median, p99 = median_us(problems, solver)
                cells.append(f"{median:9.1f} [{p99:8.1f}]")
            print(f"{kind:<10}{rows:>5}" + "".join(f"{c:>22}" for c in cells))


if __name__ == "__main__":
    main()
