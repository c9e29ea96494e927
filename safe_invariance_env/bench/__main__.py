"""``python -m safe_invariance_env.bench [--json bench.json] [--quick]``: what the shield costs.

Measures in one run, on this machine, and prints a table (see the README, "Benchmarks"):

1. the shield call (MjData → τ_c) on the Panda for 1, 10, 50 and 400 rows, per backend
   (compiled, numpy) and solver, split into model read and the rest (median and p99 µs);
2. the physical limit: one ``mj_step``, the model quantities from MuJoCo, and one
   physics step unshielded and shielded per backend, and the shield's ratio to them;
3. a peer: the same torque problems as a cvxpy CBF-QP (parameters reused, and rebuilt),
   checked to agree with ours;
4. PandaHuman-v1 env steps/s unshielded vs shielded per backend and solver, and with the
   exact chain (interleaved), SB3 PPO training frames/s with and without the shield, and
   Pusher-v5 env steps/s unshielded vs shielded (the compiled env step of any arm);
5. scaling: shield time vs rows (with the log-log growth), on a 2-DOF arm vs the 7-DOF
   Panda, and per physics step (p50 / p99 / max) with 1, 2, 4, 8 shielded envs in one
   process; ``--plot PNG`` draws it.

Every shield time is given with its tail: p50 / p99 / max per row count and backend, and
inside the env step from the wrappers' own histograms (``InvarianceShield.latency``).
``--from JSON`` prints (and plots) an earlier run's report without measuring.

The full run takes ≈ 2 min on this 2-core machine (2026-12-19); ``--quick`` is a
smoke test with tiny sample counts (its numbers mean nothing). Absolute times vary with the
machine and its load; compare the ratios, which are measured within one run. Installed as
``safe-invariance-bench``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from tqdm import tqdm

from safe_invariance_env.bench import sections
from safe_invariance_env.bench.setups import ROW_COUNTS
from safe_invariance_env.bench.timing import row_growth
from safe_invariance_env.core.solvers import available_solvers

#: What the shield's cost is judged against (default backend, ``active_set``): (limit,
#: whether larger is better, stretch goal or None). The limits are what a release must
#: keep; the stretch goals of the first, second and fourth are the performance issue's
#: targets (shielded ≥ 0.8 × unshielded, ≤ 2 × ``mj_step``, 400-row p99 ≤ 150 µs).
TARGETS = {
    "shielded_throughput_ratio": (0.5, True, 0.8),
    "shielded_physics_step_over_mj_step": (8.0, False, 2.0),
    "compiled_call_over_model_10_rows": (2.0, False, None),
    "compiled_call_400_rows_p99_us": (1000.0, False, 150.0),
    "ppo_fps_ratio": (0.7, True, None),
    "pusher_throughput_ratio": (0.5, True, None),
    "peer_speedup_min": (10.0, True, None),
}


@dataclass(frozen=True)
class Budget:
    """Sample counts of one run."""

    physics_steps: int = 2000  # per (rows, solver) cell
    keep_problems: int = 200  # per row count, for the peer
    repeats: int = 3000  # physical-limit calls
    rebuilt_calls: int = 20  # peer problems rebuilt from scratch
    rounds: int = 5  # interleaved throughput rounds of every variant
    fast_rounds: int = 20  # more rounds of the unshielded env and the compiled variants
    env_steps: int = 100  # per variant and round
    pusher_rounds: int = 15  # interleaved Pusher-v5 rounds
    pusher_env_steps: int = 400  # per variant and round (5 physics steps each)
    ppo_timesteps: int = 2048
    ppo_n_steps: int = 256
    dof_steps: int = 2000
    env_counts: tuple[int, ...] = (1, 2, 4, 8)  # shielded envs in one process
    count_env_steps: int = 100  # per env and count


QUICK = Budget(
    physics_steps=60,
    keep_problems=4,
    repeats=50,
    rebuilt_calls=1,
    rounds=1,
    fast_rounds=1,
    env_steps=2,
    pusher_rounds=1,
    pusher_env_steps=5,
    ppo_timesteps=32,
    ppo_n_steps=32,
    dof_steps=60,
    env_counts=(1, 2),
    count_env_steps=2,
)


def run(budget: Budget, solvers: tuple[str, ...], progress: bool = True) -> dict[str, Any]:
    """All five sections; returns the bench.json document."""
    started = time.perf_counter()
    load_before = os.getloadavg()
    report: dict[str, Any] = {}
    steps = [
        ("shield calls", "shield_call"),
        ("physical limit", "physical_limit"),
        ("cvxpy peer", "peer"),
        ("env throughput", "throughput"),
        ("PPO fps", "ppo"),
        ("Pusher-v5", "pusher"),
        ("DOF scaling", "scaling"),
    ]
    bar = tqdm(steps, desc="bench", disable=not progress, unit="section")
    problems: dict[int, list] = {}
    for label, key in bar:
        bar.set_description(label)
        if key == "shield_call":
            report[key], problems = sections.shield_calls(
                ROW_COUNTS, solvers, budget.physics_steps, budget.keep_problems
            )
        elif key == "physical_limit":
            points = sections.panda_points(10)
            report[key] = sections.physical_limit(points, budget.repeats)
        elif key == "peer":
            report[key] = sections.peer_comparison(
                problems, report["shield_call"], budget.rebuilt_calls
            )
        elif key == "throughput":
            report[key] = sections.env_throughput(
                solvers, budget.rounds, budget.env_steps, fast_rounds=budget.fast_rounds
            )
        elif key == "ppo":
            report[key] = sections.ppo_fps(budget.ppo_timesteps, budget.ppo_n_steps)
        elif key == "pusher":
            report[key] = sections.pusher_throughput(budget.pusher_rounds, budget.pusher_env_steps)
        else:
            analytic = [
                r
                for r in report["shield_call"]
                if r["solver"] == "active_set" and r["backend"] == "compiled"
            ]
            report[key] = {
                "rows": [
                    {"rows": r["rows"], "shield": r["shield"], "total": r["total"]}
                    for r in analytic
                ],
                "dof": sections.dof_scaling(budget.dof_steps, spheres=10),
                "envs": sections.env_count_scaling(budget.env_counts, budget.count_env_steps),
            }
            report[key]["row_growth"] = row_growth(report[key]["rows"])
    report["targets"] = targets(report)
    report["meta"] = {
        "date": datetime.date.today().isoformat(),
        "seconds": time.perf_counter() - started,
        "cpus": os.cpu_count(),
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
        "machine": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "mujoco": mujoco.__version__,
        "solvers": list(solvers),
        "budget": asdict(budget),
    }
    return report


def _cell(
    report: dict[str, Any], rows: int, solver: str, backend: str = "compiled"
) -> dict[str, Any]:
    return next(
        r
        for r in report["shield_call"]
        if r["rows"] == rows and r["solver"] == solver and r["backend"] == backend
    )


def targets(report: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Each of :data:`TARGETS` with its measured value, its limit and whether it is met."""
    limit = report["physical_limit"]
    values = {
        "shielded_throughput_ratio": report["throughput"]["compiled:active_set"][
            "ratio_to_unshielded"
        ],
        "shielded_physics_step_over_mj_step": limit["env_physics_step_shielded"]["median_us"]
        / limit["mj_step"]["median_us"],
        "compiled_call_over_model_10_rows": _cell(report, 10, "active_set")["total"]["median_us"]
        / limit["backend_compute"]["median_us"],
        "compiled_call_400_rows_p99_us": _cell(report, 400, "active_set")["total"]["p99_us"],
        "ppo_fps_ratio": report["ppo"]["ratio"],
        "pusher_throughput_ratio": report["pusher"]["compiled_loop"]["ratio_to_unshielded"],
    }
    speedups = [
        entry[key]["qp_ratio"]
        for entry in report["peer"]
        for key in entry
        if key.startswith("cvxpy_")
    ]
    if speedups:
        values["peer_speedup_min"] = min(speedups)
    out = {}
    for name, value in values.items():
        bound, larger, stretch = TARGETS[name]
        out[name] = {
            "value": value,
            "limit": bound,
            "met": bool(value >= bound if larger else value <= bound),
            "stretch": stretch,
            "stretch_met": None
            if stretch is None
            else bool(value >= stretch if larger else value <= stretch),
        }
    return out


def _us(stats: dict[str, float]) -> str:
    return f"{stats['median_us']:8.1f} / {stats['p99_us']:8.1f}"


def _tail(stats: dict[str, float]) -> str:
    """p50 / p99 / max, µs (a bench file written before max was measured shows ``—``)."""
    largest = f"{stats['max_us']:8.1f}" if "max_us" in stats else f"{'—':>8}"
    return f"{stats['median_us']:7.1f} / {stats['p99_us']:7.1f} / {largest}"


def print_report(report: dict[str, Any]) -> None:
    """The tables, in the order of the sections."""
    _print_header(report["meta"])
    _print_shield_calls(report["shield_call"])
    _print_physical_limit(report)
    _print_peer(report["peer"])
    _print_throughput(report["throughput"], report["ppo"])
    if "pusher" in report:  # (absent from bench files written before it)
        _print_pusher(report["pusher"])
    _print_scaling(report["scaling"])
    _print_targets(report["targets"])


def _print_header(meta: dict[str, Any]) -> None:
    """When, where and under what load the report was measured."""
    print(
        f"\nsafe_invariance_env benchmark — {meta['date']}, {meta['cpus']} CPUs, "
        f"load {meta['load_average_before'][0]:.1f} → {meta['load_average_after'][0]:.1f}, "
        f"{meta['seconds']:.0f} s. Absolute times vary; compare ratios."
    )


def _print_shield_calls(cells: list[dict[str, Any]]) -> None:
    """Section 1: each (rows, backend, solver) cell's model read, shield and total (µs)."""
    print("\n1. Shield call on the Panda (µs; model, shield: p50 / p99; total: p50 / p99 / max)")
    print(
        f"{'rows':>5} {'backend':<9} {'solver':<11} {'model':>19} {'shield':>19} {'total':>26} "
        f"{'corr.':>6}"
    )
    for r in cells:
        print(
            f"{r['rows']:>5} {r['backend']:<9} {r['solver']:<11} {_us(r['model'])} "
            f"{_us(r['shield'])} {_tail(r['total'])} {100 * r['corrected_fraction']:5.0f}%"
        )


def _print_physical_limit(report: dict[str, Any]) -> None:
    """Section 2: MuJoCo's own costs against the compiled 10-row call, and physics steps
    against one ``mj_step``."""
    limit = report["physical_limit"]
    analytic10 = _cell(report, 10, "active_set")["total"]["median_us"]
    print(f"\n2. Physical limit ({len(limit['points'])} points; µs, median / p99)")
    for key in ("mj_step", "backend_compute", "backend_read", "evaluate_data"):
        ratio = analytic10 / limit[key]["median_us"]
        print(f"   {key:<16} {_us(limit[key])}   compiled 10-row call / this = {ratio:5.1f}×")
    for key in (
        "physics_step",
        "physics_step_shielded_compiled",
        "physics_step_shielded_numpy",
        "env_physics_step_unshielded",
        "env_physics_step_shielded",
    ):
        ratio = limit[key]["median_us"] / limit["mj_step"]["median_us"]
        print(f"   {key:<31} {_us(limit[key])}   / mj_step = {ratio:5.1f}×")


def _print_peer(peer: list[dict[str, Any]]) -> None:
    """Section 3: the cvxpy peer's times and ratios to ours, per row count."""
    print("\n3. Peer: cvxpy CBF-QP on the same problems (µs median; ratio = peer / ours)")
    for entry in peer:
        if "skipped" in entry:
            print(f"   skipped: {entry['skipped']}")
            continue
        for key, value in entry.items():
            if key.startswith("cvxpy_"):
                print(
                    f"   {entry['rows']:>4} rows  ours QP {entry['ours_qp']['median_us']:7.1f}  "
                    f"{key:<15} DPP {value['dpp']['median_us']:8.1f} "
                    f"(×{value['qp_ratio']:5.1f}; end to end ×{value['shield_ratio']:4.1f})  "
                    f"rebuilt {value['rebuilt']['median_us']:8.0f}  "
                    f"max |Δτ| {value['max_tau_difference']:.1e}"
                )


def _print_throughput(throughput: dict[str, Any], ppo: dict[str, Any]) -> None:
    """Section 4: env steps/s per variant, and PPO's frames/s with and without the shield."""
    print(
        f"\n4. PandaHuman-v1 throughput (interleaved, median of {throughput['rounds']} rounds;"
        f" unshielded and compiled: {throughput['rounds'] + throughput['fast_rounds']})"
    )
    for name, value in throughput.items():
        if isinstance(value, dict):
            print(
                f"   {name:<26} {value['steps_per_s']:7.0f} env steps/s "
                f"({value['us_per_physics_step']:6.1f} µs per physics step), "
                f"ratio {value['ratio_to_unshielded']:.2f}"
            )
    tails = {name: v["shield_latency"] for name, v in throughput.items()
             if isinstance(v, dict) and "shield_latency" in v}  # fmt: skip
    if tails:
        print("   the shield's time per physics step in those runs (µs, p50 / p99 / max):")
        for name, latency in tails.items():
            print(
                f"   {name:<26} {latency['p50_us']:7.1f} / {latency['p99_us']:7.1f} / "
                f"{latency['max_us']:8.1f}  ({latency['samples']} physics steps)"
            )
    print(
        f"   PPO ({ppo['timesteps']} steps): {ppo['unshielded']['fps']:.0f} fps unshielded, "
        f"{ppo['shielded']['fps']:.0f} fps shielded, ratio {ppo['ratio']:.2f}"
    )


def _print_pusher(pusher: dict[str, Any]) -> None:
    """Section 4c: Pusher-v5 env steps/s per variant."""
    print(f"\n4c. Pusher-v5 throughput (interleaved, median of {pusher['rounds']} rounds)")
    for name, value in pusher.items():
        if isinstance(value, dict):
            print(
                f"   {name:<20} {value['steps_per_s']:7.0f} env steps/s, "
                f"ratio {value['ratio_to_unshielded']:.2f}"
            )


def _print_scaling(scaling: dict[str, Any]) -> None:
    """Section 5: shield time vs rows, and the 2-DOF arm vs the 7-DOF Panda."""
    print("\n5. Scaling (compiled, active_set; µs median)")
    for r in scaling["rows"]:
        print(f"   {r['rows']:>4} rows: shield {r['shield']['median_us']:7.1f}")
    growth = scaling.get("row_growth")
    if growth is not None:
        print(f"   growth 10 → 400 rows: total time ∝ rows^{growth:.2f} (log-log slope)")
    for r in scaling["dof"]:
        print(
            f"   {r['robot']:<9} {r['dof']} DOF, {r['rows']} rows: model "
            f"{r['model']['median_us']:6.1f}, shield {r['shield']['median_us']:6.1f} "
            f"(corrected {100 * r['corrected_fraction']:.0f}%, "
            f"infeasible {100 * r['infeasible_fraction']:.1f}%)"
        )
    for r in scaling.get("envs", []):  # (absent from bench files written before it)
        latency = r["shield_latency"]
        print(
            f"   {r['envs']} shielded env(s) in one process: {r['steps_per_s']:6.0f} env steps/s;"
            f" shield per physics step p50 / p99 / max {latency['p50_us']:.1f} / "
            f"{latency['p99_us']:.1f} / {latency['max_us']:.1f} µs"
        )


def _print_targets(measured: dict[str, dict[str, Any]]) -> None:
    """Each of :data:`TARGETS`: its value, its limit, and whether it (and its stretch goal)
    is met."""
    print("\nTargets")
    for name, value in measured.items():
        met = "met" if value["met"] else "NOT met"
        if value["stretch"] is not None:
            met += f"; stretch {value['stretch']:g} " + (
                "met" if value["stretch_met"] else "not met"
            )
        print(f"   {name:<36} {value['value']:9.2f}  (limit {value['limit']:g}): {met}")


def main(argv: Sequence[str] | None = None) -> int:
    """Measure, print the tables and write the report as JSON; exit status 0."""
    parser = argparse.ArgumentParser(
        prog="python -m safe_invariance_env.bench",
        description="What the invariance shield costs, measured on this machine.",
    )
    parser.add_argument(
        "--json", type=Path, default=Path("bench.json"), metavar="PATH", help="output file"
    )
    parser.add_argument("--quick", action="store_true", help="tiny smoke run (seconds)")
    parser.add_argument(
        "--plot", type=Path, metavar="PNG", help="also draw the scaling figure (log-log) there"
    )
    parser.add_argument(
        "--from",
        dest="source",
        type=Path,
        metavar="JSON",
        help="measure nothing: print (and --plot) the report of an earlier run",
    )
    # the options of cli.common.add_json/add_progress (cli is a layer above bench)
    parser.add_argument(
        "--no-progress", "--quiet", dest="progress", action="store_false", help="no progress bar"
    )
    args = parser.parse_args(argv)
    if args.source is not None:
        try:
            report = json.loads(args.source.read_text())
        except (OSError, json.JSONDecodeError) as error:
            parser.error(f"--from: cannot read {args.source}: {error}")
        print_report(report)
    else:
        solvers = tuple(s for s in ("active_set", "daqp", "clarabel") if s in available_solvers())
        report = run(QUICK if args.quick else Budget(), solvers, progress=args.progress)
        print_report(report)
        args.json.write_text(json.dumps(report, indent=1))
        print(f"\nwrote {args.json}")
    if args.plot is not None:
        from safe_invariance_env.bench.plots import plot_scaling

        plot_scaling(report, args.plot)
        print(f"wrote {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
