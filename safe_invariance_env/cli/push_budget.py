"""``python -m safe_invariance_env.cli.push_budget``: the measured external joint torque the
default arm's torque box carries beside the shield's rows (P4's push budget).

    python -m safe_invariance_env.cli.push_budget --seeds 0 1 2 --json results/push_budget.json

Runs :func:`~safe_invariance_env.evaluation.braking_budget.certified_push` on
PandaHuman-v1's arm and default shield design (joint rows 0.02 rad inside the limits, the
retreat cylinder at ``human.keep_out_radius`` − 1 mm, its rows' γ, the speed preference)
once per seed, prints the budget per seed and the smallest over them, and compares it with
what PandaHuman-v1 declares (docs/guarantee.md, P4). Exits 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from safe_invariance_env.cli.common import add_json, add_progress, program, run, write_json
from safe_invariance_env.cli.config import NonNegativeInt, PositiveInt, argument_type
from safe_invariance_env.envs.panda_constraints import RETREAT_GAMMA
from safe_invariance_env.envs.panda_human import (
    V1_EXTERNAL_TORQUE_BUDGET,
    V1_PUSH_MAGNITUDE,
    PandaHumanV1Env,
)
from safe_invariance_env.evaluation.braking_budget import certified_push

#: The module ``python -m`` runs (``__name__`` is ``"__main__"`` then).
MODULE = "safe_invariance_env.cli.push_budget"
#: The joint rows' margin and the cylinder's (m) of the default shield
#: (``panda_shield_constraints``: joint_margin 0.02 rad, margin 1 mm).
JOINT_MARGIN, CYLINDER_MARGIN = 0.02, 1e-3


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog=program(MODULE),
        description="The external joint torque PandaHuman-v1's torque box carries beside the "
        "shield's rows, per joint, measured over sampled configurations.",
    )
    parser.add_argument(
        "--seeds",
        nargs="+",
        type=argument_type(NonNegativeInt),
        default=[0, 1, 2],
        help="one certificate per seed (default 0 1 2)",
    )
    parser.add_argument(
        "--samples",
        type=argument_type(PositiveInt),
        default=20000,
        help="configurations for holding the arm still",
    )
    parser.add_argument(
        "--edge-samples",
        type=argument_type(PositiveInt),
        default=200000,
        help="configurations drawn for the retreat cylinder's edge (about 8 %% land there)",
    )
    add_json(parser, "write the report here")
    add_progress(parser)
    return parser.parse_args(argv)


def push_budget_report(
    seeds: Sequence[int], samples: int, edge_samples: int, progress: bool = True
) -> dict[str, Any]:
    """Per seed the certificate's T (N·m), holding-only T, the edge joint's spare, the push
    (N) within T and the draws near the edge; the smallest T over the seeds; and what
    PandaHuman-v1 declares (T, the push range). ``progress``: a bar over the seeds."""
    base = gym.make("SafeInvariance/PandaHuman-v1").unwrapped
    assert isinstance(base, PandaHumanV1Env)
    limits, config = base.limits, base.config
    per_seed = []
    for seed in tqdm(seeds, desc="push budget seeds", disable=not progress):
        certificate = certified_push(
            base.model, limits.names, limits.position_lower + JOINT_MARGIN,
            limits.position_upper - JOINT_MARGIN, limits.velocity, limits.torque,
            config.retreat_points or (), config.human.keep_out_radius - CYLINDER_MARGIN,
            push_bodies=config.pushes.bodies, edge_joint="joint2", deceleration=-RETREAT_GAMMA,
            speed_fraction=config.shield_speed_fraction, samples=samples,
            edge_samples=edge_samples, seed=seed,
        )  # fmt: skip
        per_seed.append({
            "seed": seed,
            "joint_torque": certificate.joint_torque.tolist(),
            "hold": certificate.hold.tolist(),
            "edge": certificate.edge,
            "edge_samples": certificate.edge_samples,
            "force": certificate.force,
            "reach": float(certificate.joint_torque[1] / certificate.force),
        })  # fmt: skip
    smallest = np.min([row["joint_torque"] for row in per_seed], axis=0)
    declared = np.array(V1_EXTERNAL_TORQUE_BUDGET)
    reach = max(row["reach"] for row in per_seed)
    base.close()
    return {
        "env_id": base.env_id,
        "joints": list(limits.names),
        "samples": samples,
        "edge_samples_drawn": edge_samples,
        "per_seed": per_seed,
        "joint_torque_min": smallest.tolist(),
        "declared": declared.tolist(),
        "declared_within": bool((declared <= smallest).all()),
        "push_magnitude": list(V1_PUSH_MAGNITUDE),
        "largest_push_torque": V1_PUSH_MAGNITUDE[1] * reach,
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Measure the budget and print it; exit status 0, 2 on bad input."""
    return run(program(MODULE), _push_budget, parse_args(argv))


def _push_budget(args: argparse.Namespace) -> int:
    report = push_budget_report(args.seeds, args.samples, args.edge_samples, args.progress)
    for row in report["per_seed"]:
        torques = ", ".join(f"{t:.2f}" for t in row["joint_torque"])
        print(
            f"seed {row['seed']}: T = ({torques}) N·m; joint 2 at the edge {row['edge']:.2f} N·m "
            f"over {row['edge_samples']} edge configurations; push within T {row['force']:.2f} N"
        )
    smallest = ", ".join(f"{t:.2f}" for t in report["joint_torque_min"])
    declared = ", ".join(f"{t:g}" for t in report["declared"])
    print(f"smallest over the seeds: ({smallest}) N·m; PandaHuman-v1 declares ({declared}) N·m, "
          f"{'within' if report['declared_within'] else 'NOT within'} it")  # fmt: skip
    if args.json:
        write_json(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
