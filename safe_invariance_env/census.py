"""``python -m safe_invariance_env.census``: which rows conflict when the torque problem is
infeasible, episode by episode.

    python -m safe_invariance_env.census --scenario study --seeds 20 --markdown census.md

Runs :func:`~safe_invariance_env.evaluation.census.run_census` (the study's controllers,
whole 10 s episodes), prints the table of each episode's first infeasible step (the
conflicting rows, saturated joints, push, human speed, cause) and the counts, and writes
the report as JSON and/or Markdown. Exits 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from safe_invariance_env.config import NonNegativeInt, PositiveInt, argument_type
from safe_invariance_env.errors import SafeInvarianceError
from safe_invariance_env.evaluation.census import CENSUS_SCENARIOS, census_markdown, run_census


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m safe_invariance_env.census",
        description="Infeasible torque problems of shielded PandaHuman-v0 episodes: the "
        "conflicting rows of each episode's first, and their causes.",
    )
    parser.add_argument(
        "--scenario",
        choices=sorted(CENSUS_SCENARIOS),
        default="study",
        help="default: PandaHuman-v0's defaults; study: a conflict every episode, a push/s",
    )
    parser.add_argument(
        "--seeds", type=argument_type(PositiveInt), default=20, help="episodes per controller"
    )
    parser.add_argument(
        "--first-seed",
        type=argument_type(NonNegativeInt),
        default=0,
        help="seed of each controller's first episode (e.g. 20 for seeds not used to design)",
    )
    parser.add_argument("--controllers", nargs="+", help="a subset of the study's controllers")
    parser.add_argument("--json", type=Path, help="write the report here")
    parser.add_argument("--markdown", type=Path, help="write the table here")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        report = run_census(
            CENSUS_SCENARIOS[args.scenario],
            args.seeds,
            controllers=args.controllers,
            progress=not args.quiet,
            first_seed=args.first_seed,
        )
    except SafeInvarianceError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    table = census_markdown(report)
    print(table)
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))
        print(f"wrote {args.json}")
    if args.markdown:
        args.markdown.write_text(table + "\n")
        print(f"wrote {args.markdown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
