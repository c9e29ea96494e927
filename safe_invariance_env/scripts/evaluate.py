"""``evaluate.py``: the command line of :mod:`safe_invariance_env.evaluation`.

    python evaluate.py --policy impedance random adversarial --run runs/ppo_shielded
    python evaluate.py --preset paper-experiment

Prints the table of policies × {shielded, unshielded} on paired seeds (a few columns;
``--wide`` all of them, their meanings in ``--help``), writes JSON, Markdown, plots
(``--plots DIR``) and a video (``--video PATH``) on request.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from safe_invariance_env.config import (
    ConfigError,
    NonNegativeInt,
    PositiveInt,
    argument_type,
    check_env_options,
    load_yaml,
)
from safe_invariance_env.errors import SafeInvarianceError
from safe_invariance_env.evaluation import (
    COLUMNS,
    COMPACT_COLUMNS,
    Job,
    column_help,
    env_options_for,
    evaluate,
    markdown_table,
)
from safe_invariance_env.execution import ADDRESS_HELP, BACKENDS

#: Where ``--preset paper-experiment`` writes its figures unless ``--plots`` is given.
PAPER_FIGURES = Path("figures/evaluation")

# -- command line -------------------------------------------------------------------------


def _run_model(run: Path) -> tuple[Path, dict[str, Any]]:
    """The newest model of a train.py run folder and the run's config; says in one line
    when that is not the model of a finished run."""
    from safe_invariance_env.training import latest_model

    if not run.is_dir():
        raise ConfigError(f"--run: no such run folder: {run}")
    saved = latest_model(run)
    if not saved.finished:
        state = "was interrupted" if saved.interrupted else "did not finish (no model.zip)"
        print(f"evaluate.py: {run} {state}; evaluating {saved.path} ({saved.steps} steps)")
    return saved.path, load_yaml(run / "config.yaml")


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="evaluate.py",
        description="Evaluate policies shielded vs unshielded on PandaHuman-v0.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="table columns (counts are physics steps of 1 ms):\n"
        + column_help(COMPACT_COLUMNS)
        + "\nand with --wide:\n"
        + column_help([c for c in COLUMNS if c not in COMPACT_COLUMNS]),
    )
    parser.add_argument(
        "--policy",
        nargs="+",
        default=None,
        help="impedance, zero, random, adversarial, ppo:PATH or a model .zip "
        "(default: impedance random adversarial, plus the --run model)",
    )
    parser.add_argument(
        "--run",
        type=Path,
        help="a train.py run folder: adds its model as 'ppo' (an unfinished run's newest "
        "checkpoint; 'ppo:<run>' beside other models)",
    )
    parser.add_argument("--preset", choices=["paper-experiment"], help="the paper's Sec. V")
    parser.add_argument(
        "--episodes", type=argument_type(PositiveInt), default=10, help="per policy and setting"
    )
    parser.add_argument(
        "--seed", type=argument_type(NonNegativeInt), default=1000, help="first episode seed"
    )
    parser.add_argument(
        "--workers", type=argument_type(PositiveInt), default=2, help="parallel processes"
    )
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="local",
        help="where the episodes run: local processes, or Ray tasks (pip install -e '.[ray]')",
    )
    parser.add_argument(
        "--address",
        help=ADDRESS_HELP,
    )
    parser.add_argument("--env-config", type=Path, help="YAML of PandaHuman-v0 options")
    parser.add_argument(
        "--only", choices=["shielded", "unshielded"], help="run one setting instead of both"
    )
    parser.add_argument("--wide", action="store_true", help="print every column of the table")
    parser.add_argument("--json", type=Path, help="write the results as JSON here")
    parser.add_argument("--markdown", type=Path, help="write the table as Markdown here")
    parser.add_argument(
        "--plots",
        type=Path,
        metavar="DIR",
        help=f"write PNGs here (default: none; the paper preset: {PAPER_FIGURES})",
    )
    parser.add_argument("--video", type=Path, metavar="PATH", help="record one episode (.gif/.mp4)")
    parser.add_argument(
        "--video-policy",
        metavar="POLICY",
        help="the policy of --video (default: the --run model, else the first policy)",
    )
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        if args.preset == "paper-experiment":
            from safe_invariance_env.scripts.paper_experiment import run_preset

            columns = COLUMNS if args.wide else COMPACT_COLUMNS
            return run_preset(args.plots or PAPER_FIGURES, args.workers, args.json, columns)
        return _evaluate_cli(args)
    except SafeInvarianceError as error:
        print(f"evaluate.py: error: {error}", file=sys.stderr)
        return 2


def _evaluate_cli(args: argparse.Namespace) -> int:
    env_options: dict[str, Any] = {}
    shield_options: dict[str, Any] = {}
    policies = list(args.policy or ["impedance", "random", "adversarial"])
    video_policy = args.video_policy
    if args.run is not None:
        model, config = _run_model(args.run)
        env_options = dict(config.get("env", {}))
        shield_options = {k: v for k, v in config.get("shield", {}).items() if k != "enabled"}
        policies.append(str(model))
        video_policy = video_policy or str(model)
    video_policy = video_policy or policies[0]
    if args.env_config is not None:
        env_options = {**env_options, **load_yaml(args.env_config)}
    check_env_options(env_options)
    from safe_invariance_env.agents import make_controller
    from safe_invariance_env.envs.factory import make_env

    probe = make_env(env_options, {**shield_options, "enabled": True})
    for policy in [*policies, video_policy] if args.video else policies:  # fail here, not later
        make_controller(policy, probe)
    probe.close()
    settings = {"shielded": (True,), "unshielded": (False,), None: (True, False)}[args.only]
    start = time.perf_counter()
    rows, grouped = evaluate(
        policies,
        env_options,
        shield_options,
        args.episodes,
        args.seed,
        settings,
        args.workers,
        backend=args.backend,
        address=args.address,
    )
    seconds = time.perf_counter() - start
    labels = policy_labels([*policies, video_policy])
    for row in rows:
        row["policy"] = labels[row["policy"]]
    grouped = {(labels[p], s): v for (p, s), v in grouped.items()}
    table = markdown_table(rows, COLUMNS if args.wide else COMPACT_COLUMNS)
    print(table)
    print(f"({seconds:.0f} s, seeds {args.seed}…{args.seed + args.episodes - 1})")
    if args.markdown:
        args.markdown.write_text(table + "\n")
    if args.json:
        payload = {
            "env": env_options,
            "shield": shield_options,
            "results": rows,
            # what differs between runs of the same evaluation
            "run_dependent": {
                "backend": args.backend,
                "address": args.address,
                "workers": args.workers,
                "seconds": seconds,
            },
        }
        args.json.write_text(json.dumps(payload, indent=2, default=_jsonable))
        print(f"wrote {args.json}")
    if args.plots:
        from safe_invariance_env.evaluation.plots import plot_clearance_histograms, plot_episode

        args.plots.mkdir(parents=True, exist_ok=True)
        for policy in dict.fromkeys(p for p, _ in grouped):
            file_name = re.sub(r"[^\w.-]+", "_", policy)
            plot_episode(grouped, policy, args.plots / f"episode_{file_name}.png")
        plot_clearance_histograms(grouped, args.plots / "clearance_histograms.png")
        print(f"wrote plots to {args.plots}/")
    if args.video:
        from safe_invariance_env.evaluation.video import write_video

        job = Job(
            video_policy,
            settings[0],
            env_options_for(video_policy, env_options),
            shield_options,
            (args.seed,),
        )
        write_video(job, args.video)
        print(
            f"wrote {args.video} ({labels[video_policy]}, shield {'on' if settings[0] else 'off'})"
        )
    return 0


def policy_labels(policies: Sequence[str]) -> dict[str, str]:
    """The table's name of each policy spec: a trained model is ``ppo`` if it is the only
    one, else ``ppo:<its run folder>`` (``ppo:<run>/<file>`` for a checkpoint), or its
    full spec where those names would still collide."""
    models = list(dict.fromkeys(p for p in policies if _is_model(p)))
    labels = {p: p for p in policies if not _is_model(p)}
    if len(models) == 1:
        return {**labels, models[0]: "ppo"}
    named = {m: f"ppo:{_model_name(m)}" for m in models}
    if len(set(named.values())) < len(named):
        named = {m: m if m.startswith("ppo:") else f"ppo:{m}" for m in models}
    return {**labels, **named}


def _is_model(policy: str) -> bool:
    return policy.endswith(".zip") or policy.startswith("ppo:")


def _model_name(policy: str) -> str:
    path = Path(policy.removeprefix("ppo:"))
    if path.name == "model.zip":
        return path.parent.name
    if path.parent.name == "checkpoints":
        return f"{path.parent.parent.name}/{path.stem}"
    return path.stem


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple | np.ndarray):
        return list(value)
    return asdict(value) if hasattr(value, "__dataclass_fields__") else str(value)
