"""``python -m safe_invariance_env.cli.model_error``: the guarantee on a perturbed plant.

    python -m safe_invariance_env.cli.model_error --json results/model_error.json

Runs :func:`~safe_invariance_env.evaluation.model_error.run_model_error_study` (the parts
are described there): the Remark 6 study on PandaHuman-v1 with ``plant_perturbation``
(±10 % mass and inertia, ±5 % motor constant, friction up to 0.5 N·m + 0.2 N·m·s/rad by
default), shielded with the bounds on the MuJoCo and the Pinocchio model; the same
episodes told no model error; the impedance controller's cost of the bound. Prints one
line per part; exits 1 if a bounded run let a violation through with no earlier premise
break, 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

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
from safe_invariance_env.evaluation.model_error import PLANT_PERTURBATION, run_model_error_study
from safe_invariance_env.evaluation.study import STUDY_ROBOTS

#: The module ``python -m`` runs (``__name__`` is ``"__main__"`` then).
MODULE = "safe_invariance_env.cli.model_error"


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog=program(MODULE),
        description="The shield with a stated model error on a perturbed plant: violations "
        "with and without the robust term, and its cost.",
    )
    parser.add_argument(
        "--physics-steps",
        type=argument_type(PositiveInt),
        default=1_000_000,
        help="counted physics steps of the bounded study per robot model",
    )
    parser.add_argument(
        "--robot", nargs="+", choices=STUDY_ROBOTS, default=list(STUDY_ROBOTS),
        help="the shield's robot model(s)",
    )  # fmt: skip
    for name, default, what in (
        ("mass", PLANT_PERTURBATION["mass"], "relative mass range"),
        ("inertia", PLANT_PERTURBATION["inertia"], "relative inertia range"),
        ("motor-constant", PLANT_PERTURBATION["motor_constant"], "relative motor constant range"),
        ("coulomb", PLANT_PERTURBATION["coulomb"], "largest Coulomb friction, N·m"),
        ("viscous", PLANT_PERTURBATION["viscous"], "largest viscous friction, N·m·s/rad"),
    ):
        parser.add_argument(f"--{name}", type=float, default=default, help=f"{what} ({default})")
    parser.add_argument(
        "--unbounded-episodes",
        type=argument_type(PositiveInt),
        default=12,
        help="whole episodes told no model error, per robot model",
    )
    parser.add_argument(
        "--cost-episodes",
        type=argument_type(PositiveInt),
        default=10,
        help="impedance-controller episodes with and without the bound",
    )
    add_backend(parser, backend_help="where jobs run", workers_help="local parallel jobs")
    add_json(parser, "write the report here")
    add_progress(parser)
    return parser.parse_args(argv)


def _model_error(args: argparse.Namespace) -> int:
    perturbation = {
        "mass": args.mass,
        "inertia": args.inertia,
        "motor_constant": args.motor_constant,
        "coulomb": args.coulomb,
        "viscous": args.viscous,
    }
    report = run_model_error_study(
        args.physics_steps,
        perturbation,
        args.robot,
        args.unbounded_episodes,
        args.cost_episodes,
        backend_of(args),
        args.progress,
    )
    failed = False
    for robot, study in report["bounded"].items():
        failed |= study["violations_without_premise_break"] > 0
        print(
            f"bounded, {robot} model: {study['physics_steps']} physics steps in "
            f"{study['episodes']} episodes, {study['violations_without_premise_break']} "
            f"violating with no earlier premise break, premise breaks "
            f"{study['premise_breaks'] or 'none'}"
        )
    for robot, part in report["unbounded"].items():
        print(
            f"told no model error, {robot} model: {part['violations']} violating physics "
            f"steps in {part['episodes_with_violation']} of {part['episodes']} episodes; "
            f"premise breaks {part['premise_breaks'] or 'none'}"
        )
    for name, row in report["cost"].items():
        print(
            f"impedance controller {name.replace('_', ' ')}: success {row['success_rate']:.2f}, "
            f"shield active {row['mean_shield_active']:.3f}"
        )
    if args.json:
        write_json(args.json, report)
    return 1 if failed else 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the report; exit status 0, 1 on a violation with no earlier break, 2 on bad input."""
    return run(program(MODULE), _model_error, parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
