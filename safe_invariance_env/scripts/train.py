"""``train.py``: the command line of :mod:`safe_invariance_env.training`.

    python train.py                                   # configs/train.yaml's values
    python train.py --config my.yaml --set ppo.learning_rate=1e-4 env.frame_skip=10
    python train.py --no-shield --name ppo_unshielded
    python train.py --compare-unshielded              # and its unshielded twin, same budget
    python train.py --resume runs/ppo_shielded        # after Ctrl-C (or a kill)

Writes ``runs/<name>/`` (see :mod:`safe_invariance_env.training`) and prints the model
path and a one-line summary. Ctrl-C (SIGINT) or SIGTERM saves the run and prints one line
with the command that resumes it; the exit status is then 128 + the signal number.
"""

from __future__ import annotations

import argparse
import shlex
import signal
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from safe_invariance_env.config import NonNegativeInt, PositiveInt, argument_type
from safe_invariance_env.errors import SafeInvarianceError
from safe_invariance_env.training import DEFAULTS, resolve_config, resume, train

__all__ = ["DEFAULTS", "main", "parse_args", "summary_line"]


def summary_line(summary: Mapping[str, Any]) -> str:
    safety = summary["training_safety"]
    text = (
        f"PPO {summary['total_timesteps']} steps "
        f"({'shielded' if summary['shielded'] else 'unshielded'}) in "
        f"{summary['train_seconds'] / 60:.1f} min; training violations per 1e6 physics steps: "
        f"{safety['violations_per_1e6']:.0f} human, {safety['limit_violations_per_1e6']:.0f} limits"
        f" ({safety['episodes_violated_without_premise_break']} of {safety['episodes']} episodes"
        f" violated with no earlier premise break, {safety['episodes_with_infeasible']} had an"
        " infeasible step)"
    )
    if "eval_return_trained" in summary:
        text += (
            f"; eval over {summary['eval_episodes']} held-out episodes: success "
            f"{summary['eval_success_rate']:.2f}, shield active {summary['eval_shield_active']:.2f}"
        )
        if "eval_initial" in summary:
            initial = summary["eval_initial"]
            text += (
                f" (untrained policy on the same seeds: {initial['shield_active']:.2f},"
                f" success {initial['success_rate']:.2f})"
            )
        text += (
            f", {summary['eval_violations']} violations"
            f" ({summary['eval_violations_without_premise_break']} with no earlier premise break),"
            f" return trained {summary['eval_return_trained']:.1f}"
            f" vs random {summary['eval_return_random']:.1f}"
        )
    if "eval_deployed_shielded" in summary:
        deployed = summary["eval_deployed_shielded"]
        text += (
            f"; deployed behind the shield: success {deployed['success_rate']:.2f},"
            f" {deployed['violations']} violations, return {deployed['return']:.1f}"
        )
    return text


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="train.py", description="Train PPO on PandaHuman-v0 behind the invariance shield."
    )
    parser.add_argument("--config", type=Path, help="YAML config (default: built-in defaults)")
    parser.add_argument(
        "--set",
        nargs="+",
        action="extend",
        default=[],
        metavar="KEY=VALUE",
        help="override config keys, e.g. ppo.learning_rate=1e-4 env.frame_skip=10",
    )
    parser.add_argument("--no-shield", action="store_true", help="train without the shield")
    parser.add_argument(
        "--compare-unshielded",
        action="store_true",
        help="then train the same config unshielded in runs/<name>/unshielded (same budget)",
    )
    parser.add_argument("--name", help="run name (folder under runs/)")
    parser.add_argument("--seed", type=argument_type(NonNegativeInt))
    parser.add_argument(
        "--total-timesteps",
        type=argument_type(PositiveInt),
        help="env steps over all envs (with --resume: the run's new total)",
    )
    parser.add_argument("--n-envs", type=argument_type(PositiveInt))
    parser.add_argument(
        "--resume",
        type=Path,
        metavar="RUN",
        help="continue runs/<name> from its latest model or checkpoint with its own config",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    args = parser.parse_args(argv)
    if args.no_shield and args.compare_unshielded:
        parser.error("--compare-unshielded trains the unshielded twin of a shielded run; drop one")
    if args.resume is not None:
        given = [
            flag
            for flag, value in (
                ("--config", args.config),
                ("--set", args.set),
                ("--no-shield", args.no_shield),
                ("--compare-unshielded", args.compare_unshielded),
                ("--name", args.name),
                ("--seed", args.seed),
                ("--n-envs", args.n_envs),
            )
            if value
        ]
        if given:
            parser.error(f"--resume takes the run's own config; drop {', '.join(given)}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        if args.resume is not None:
            run, summary = resume(args.resume, not args.quiet, args.total_timesteps)
        else:
            config = resolve_config(
                args.config,
                args.set,
                {"name": "ppo_unshielded"} if args.no_shield else None,
                name=args.name,
                seed=args.seed,
                total_timesteps=args.total_timesteps,
                n_envs=args.n_envs,
                compare_unshielded=args.compare_unshielded or None,
            )
            if args.no_shield:
                config["shield"] = {**config["shield"], "enabled": False}
            run, summary = train(config, progress=not args.quiet)
    except SafeInvarianceError as error:
        print(f"train.py: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # before training started: train() removed the new run folder
        print("train.py: interrupted before training started; nothing saved", file=sys.stderr)
        return 128 + signal.SIGINT
    if summary["interrupted"]:
        print(
            f"train.py: interrupted ({summary['signal']}) at {summary['total_timesteps']} steps;"
            f" saved {run} (model.zip, summary.json, config.yaml); resume with:"
            f" python train.py --resume {shlex.quote(str(run))}",
            file=sys.stderr,
        )
        return 128 + signal.Signals[summary["signal"]]
    print(f"saved model: {run / 'model.zip'}")
    print(summary_line(summary))
    if "unshielded" in summary:
        print(f"unshielded twin ({summary['unshielded']['run']}): ", end="")
        print(summary_line({**summary["unshielded"], "shielded": False}))
    return 0
