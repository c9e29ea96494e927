"""``python -m safe_invariance_env.census``: which rows conflict when the torque problem is
infeasible, episode by episode.

    python -m safe_invariance_env.census --scenario study --seeds 20 --markdown census.md
    python -m safe_invariance_env.census --scenario default --set shield_joint_room=0.3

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
from typing import Any

from safe_invariance_env.config import (
    NonNegativeInt,
    PositiveInt,
    argument_type,
    check_env_options,
    parse_overrides,
)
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
    parser.add_argument(
        "--set",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="PandaHuman-v0 options over the scenario's, e.g. shield_joint_room=0.3",
    )
    parser.add_argument("--json", type=Path, help="write the report here")
    parser.add_argument("--markdown", type=Path, help="write the table here")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser.parse_args(argv)


def scenario_with(name: str, overrides: Sequence[str]) -> dict[str, Any]:
    """The census scenario ``name``'s PandaHuman-v0 options with ``KEY=VALUE`` overrides
    (values parsed as YAML; ``pushes.rate=2`` sets one key of a section), checked:
    :class:`ConfigError` names an unknown or bad option."""
    scenario = dict(CENSUS_SCENARIOS[name])
    for key, value in parse_overrides(overrides).items():
        base = scenario.get(key)
        both = isinstance(base, dict) and isinstance(value, dict)
        scenario[key] = {**base, **value} if both else value
    check_env_options(scenario)
    return scenario


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        report = run_census(
            scenario_with(args.scenario, args.set),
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
