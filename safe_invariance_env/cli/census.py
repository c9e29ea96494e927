"""``python -m safe_invariance_env.cli.census``: which rows conflict when the torque problem is
infeasible, episode by episode.

    python -m safe_invariance_env.cli.census --scenario study --seeds 20 --markdown census.md
    python -m safe_invariance_env.cli.census --scenario default --set shield_joint_room=0.3

Runs :func:`~safe_invariance_env.evaluation.census.run_census` (the study's controllers,
whole 10 s episodes), prints the table of each episode's first infeasible step (the
conflicting rows, saturated joints, push, human speed, cause) and the counts, and writes
the report as JSON and/or Markdown. Exits 2 on bad input. Installed as
``safe-invariance-census``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from safe_invariance_env.cli.common import (
    add_json,
    add_overrides,
    add_progress,
    program,
    run,
    write_json,
)
from safe_invariance_env.cli.config import (
    NonNegativeInt,
    PositiveInt,
    argument_type,
    check_env_options,
    parse_overrides,
)
from safe_invariance_env.evaluation.census import CENSUS_SCENARIOS, census_markdown, run_census

#: The module ``python -m`` runs (``__name__`` is ``"__main__"`` then).
MODULE = "safe_invariance_env.cli.census"


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog=program(MODULE),
        description="Infeasible torque problems of shielded PandaHuman-v1 episodes: the "
        "conflicting rows of each episode's first, and their causes.",
    )
    parser.add_argument(
        "--scenario",
        choices=sorted(CENSUS_SCENARIOS),
        default="study",
        help="default: PandaHuman-v1's defaults; study: a conflict every episode, a push/s",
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
    add_overrides(parser, "PandaHuman-v1 options over the scenario's, e.g. shield_joint_room=0.3")
    add_json(parser, "write the report here")
    parser.add_argument("--markdown", type=Path, metavar="PATH", help="write the table here")
    add_progress(parser)
    return parser.parse_args(argv)


def scenario_with(name: str, overrides: Sequence[str]) -> dict[str, Any]:
    """The census scenario ``name``'s PandaHuman-v1 options with ``KEY=VALUE`` overrides
    (values parsed as YAML; ``pushes.rate=2`` sets one key of a section), checked:
    :class:`ConfigError` names an unknown or bad option."""
    scenario = dict(CENSUS_SCENARIOS[name])
    for key, value in parse_overrides(overrides).items():
        base = scenario.get(key)
        if isinstance(base, dict) and isinstance(value, dict):
            value = {**base, **value}  # a section: the keys given over the scenario's
        scenario[key] = value
    check_env_options(scenario)
    return scenario


def main(argv: Sequence[str] | None = None) -> int:
    """Run the census and print its table; exit status 0, 2 on bad input."""
    return run(program(MODULE), _census, parse_args(argv))


def _census(args: argparse.Namespace) -> int:
    """The census, its table, then ``--json`` and ``--markdown``."""
    report = run_census(
        scenario_with(args.scenario, args.set),
        args.seeds,
        controllers=args.controllers,
        progress=args.progress,
        first_seed=args.first_seed,
    )
    table = census_markdown(report)
    print(table)
    if args.json:
        write_json(args.json, report)
    if args.markdown:
        args.markdown.write_text(table + "\n")
        print(f"wrote {args.markdown}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
