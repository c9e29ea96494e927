"""``python -m safe_invariance_env.cli.study``: the long Remark 6 study as one command.

    python -m safe_invariance_env.cli.study --physics-steps 1000000 --json study.json
    python -m safe_invariance_env.cli.study --physics-steps 100000000 --backend ray --address auto

Runs :func:`~safe_invariance_env.evaluation.study.run_study` per ``--mode`` (the study,
its scenario and its counts are described there), prints one line per mode and writes the
reports as JSON (keyed by mode). Exits 1 if the sampled law let a violation through with
no earlier premise break (what the guarantee says cannot happen), 2 on bad input.
Installed as ``safe-invariance-study``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from typing import Any

from safe_invariance_env.cli.common import (
    add_backend,
    add_json,
    add_progress,
    backend_of,
    program,
    run,
    write_json,
)
from safe_invariance_env.cli.config import PositiveInt, argument_type
from safe_invariance_env.evaluation.study import STUDY_MODES, run_study

#: The module ``python -m`` runs (``__name__`` is ``"__main__"`` then).
MODULE = "safe_invariance_env.cli.study"


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog=program(MODULE),
        description="Shielded physics steps in the hardest scenario until a target: "
        "violations with no earlier premise break, worst h, premise breaks.",
    )
    parser.add_argument(
        "--physics-steps",
        type=argument_type(PositiveInt),
        default=1_000_000,
        help="counted physics steps (before each episode's first premise break) per mode",
    )
    parser.add_argument(
        "--mode", nargs="+", choices=STUDY_MODES, default=["sampled"], help="shield law(s)"
    )
    add_backend(parser, backend_help="where jobs run", workers_help="local parallel jobs")
    parser.add_argument(
        "--episodes-per-job",
        type=argument_type(PositiveInt),
        default=6,
        help="episodes of one job (does not change the report)",
    )
    add_json(parser, "write the reports here")
    add_progress(parser)
    return parser.parse_args(argv)


def summary_line(report: Mapping[str, Any]) -> str:
    """One report in one line."""
    breaks = ", ".join(f"{n} {reason}" for reason, n in report["premise_breaks"].items())
    worst = "none" if report["worst_h"] is None else f"{report['worst_h']:+.3e}"
    return (
        f"{report['mode']}: {report['physics_steps']} physics steps with no premise break in "
        f"{report['episodes']} episodes; {report['violations_without_premise_break']} "
        f"violating with no earlier premise break; worst true h {worst}; "
        f"{report['episodes_cut_by_premise_break']} episodes cut ({breaks or 'none'}), "
        f"{report['infeasible_episodes']} infeasible; "
        f"{report['run_dependent']['seconds']:.0f} s on {report['run_dependent']['backend']}"
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the study; exit status 0, 1 if the sampled law was violated, 2 on bad input."""
    return run(program(MODULE), _study, parse_args(argv))


def _study(args: argparse.Namespace) -> int:
    """One study per ``--mode``, a line each, then ``--json``."""
    backend = backend_of(args)
    reports = {}
    for mode in args.mode:
        reports[mode] = run_study(
            args.physics_steps, mode, backend, args.episodes_per_job, args.progress
        )
        print(summary_line(reports[mode]))
    if args.json:
        write_json(args.json, reports)
    sampled = reports.get("sampled")
    return 1 if sampled and sampled["violations_without_premise_break"] > 0 else 0


if __name__ == "__main__":
    sys.exit(main())
