"""``train.py``: the command line of :mod:`agents.training`.

    python train.py                                   # configs/train.yaml's values
    python train.py --config my.yaml --set ppo.learning_rate=1e-4 env.frame_skip=10
    python train.py --no-shield --name ppo_unshielded
    python train.py --compare-unshielded              # and its unshielded twin, same budget
    python train.py --resume runs/ppo_shielded        # after Ctrl-C (or a kill)
    python train.py --seeds 0 1 2 3 4                 # five runs, their mean and 95 % CI

Writes ``runs/<name>/`` (see :mod:`agents.training`) and prints the model
path and a one-line summary. Ctrl-C (SIGINT) or SIGTERM saves the run and prints one line
with the command that resumes it; the exit status is then 128 + the signal number.
"""

from __future__ import annotations

import argparse
import json
import shlex
import signal
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from agents.training import (
    DEFAULTS,
    resolve_config,
    resume,
    seed_summary,
    train,
    write_atomic,
)
from safe_invariance_env.cli.common import add_overrides, add_progress, run, stderr_line
from safe_invariance_env.cli.config import NonNegativeInt, PositiveInt, argument_type

__all__ = ["DEFAULTS", "main", "parse_args", "summary_line"]

PROG = "train.py"


def summary_line(summary: Mapping[str, Any]) -> str:
    """A run's summary in one line: budget, training-time safety, evaluation."""
    safety = summary["training_safety"]
    algorithm = {"ppo_lagrangian": "PPO-Lagrangian"}.get(summary.get("algorithm", ""), "PPO")
    text = (
        f"{algorithm} {summary['total_timesteps']} steps "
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
        prog=PROG, description="Train PPO on PandaHuman-v1 behind the invariance shield."
    )
    parser.add_argument("--config", type=Path, help="YAML config (default: built-in defaults)")
    add_overrides(parser, "override config keys, e.g. ppo.learning_rate=1e-4 env.frame_skip=10")
    parser.add_argument("--no-shield", action="store_true", help="train without the shield")
    parser.add_argument(
        "--compare-unshielded",
        action="store_true",
        help="then train the same config unshielded in runs/<name>/unshielded (same budget)",
    )
    parser.add_argument("--name", help="run name (folder under runs/)")
    parser.add_argument("--seed", type=argument_type(NonNegativeInt))
    parser.add_argument(
        "--seeds",
        type=argument_type(NonNegativeInt),
        nargs="+",
        metavar="SEED",
        help="train one run per seed (runs/<name>_seed<SEED>/, one after another) and write "
        "their mean and 95%% CI to runs/<name>_seeds.json",
    )
    parser.add_argument(
        "--total-timesteps",
        type=argument_type(PositiveInt),
        help="env steps over all envs (with --resume: the run's new total); PPO trains whole "
        "rollouts, so it is rounded up to a multiple of n_steps × n_envs (said when it is, "
        "unless --quiet)",
    )
    parser.add_argument("--n-envs", type=argument_type(PositiveInt))
    parser.add_argument(
        "--resume",
        type=Path,
        metavar="RUN",
        help="continue runs/<name> from its newest intact model or checkpoint with its own "
        "config (checked first; nothing in the folder changes unless training goes on)",
    )
    add_progress(parser, "no progress bars")
    args = parser.parse_args(argv)
    _check_flags(parser, args)
    return args


def _check_flags(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Exit 2 with usage for flags that contradict each other."""
    if args.no_shield and args.compare_unshielded:
        parser.error("--compare-unshielded trains the unshielded twin of a shielded run; drop one")
    if args.seeds is not None and args.seed is not None:
        parser.error("--seeds trains one run per seed; drop --seed")
    if args.seeds is not None and len(set(args.seeds)) != len(args.seeds):
        parser.error(f"--seeds: expected different seeds, got {args.seeds}")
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
                ("--seeds", args.seeds),
                ("--n-envs", args.n_envs),
            )
            if value
        ]
        if given:
            parser.error(f"--resume takes the run's own config; drop {', '.join(given)}")


def python_command() -> str:
    """The interpreter running this, as a user would type it from the current folder
    (``.venv/bin/python`` for README's set-up)."""
    executable = Path(sys.executable)
    try:
        return shlex.quote(str(executable.relative_to(Path.cwd())))
    except ValueError:
        return shlex.quote(str(executable))


def main(argv: Sequence[str] | None = None) -> int:
    """Train or resume one run; exit status 0, 2 on bad input, 128 + the signal number
    when interrupted (the run is saved and can be resumed)."""
    return run(PROG, _train, parse_args(argv))


def _config(args: argparse.Namespace) -> dict[str, Any]:
    """The config the flags give (defaults ← --config ← --set ← flags)."""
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
    return config


def _start(args: argparse.Namespace) -> tuple[Path, dict[str, Any]]:
    """Resume ``--resume``'s run, or train the config of the other flags: (run, summary)."""
    if args.resume is not None:
        return resume(args.resume, args.progress, args.total_timesteps)
    return train(_config(args), progress=args.progress)


def _train_seeds(args: argparse.Namespace) -> int:
    """``--seeds``: one run per seed, then their mean and 95 % CI in one file and line."""
    config = _config(args)
    summaries: dict[int, dict[str, Any]] = {}
    for seed in args.seeds:
        run_folder, summary = train(
            {**config, "seed": seed, "name": f"{config['name']}_seed{seed}"}, args.progress
        )
        if summary["interrupted"]:
            stderr_line(
                PROG,
                f"interrupted ({summary['signal']}) in seed {seed}'s run at "
                f"{summary['total_timesteps']} steps (seeds done: {sorted(summaries) or 'none'});"
                f" resume it with: {python_command()} train.py --resume "
                f"{shlex.quote(str(run_folder))}",
            )
            return 128 + signal.Signals[summary["signal"]]
        print(f"seed {seed}: {summary_line(summary)}")
        summaries[seed] = summary
    aggregate = seed_summary(summaries)
    path = Path(config["runs_dir"]) / f"{config['name']}_seeds.json"
    write_atomic(path, json.dumps(aggregate, indent=2))
    print(f"wrote {path}")
    print(seeds_line(aggregate))
    return 0


def seeds_line(aggregate: Mapping[str, Any]) -> str:
    """The seeds' aggregate in one line: mean ± 95 % CI half-width of what was measured."""

    def said(name: str, label: str, digits: int) -> str | None:
        entry = aggregate.get(name)
        if entry is None:
            return None
        spread = "" if entry["ci95"] is None else f" ± {entry['ci95']:.{digits}f}"
        return f"{label} {entry['mean']:.{digits}f}{spread}"

    parts = [
        said("eval_success_rate", "eval success", 2),
        said("eval_return", "eval return", 0),
        said("train_human_violation_steps", "human-sphere violating physics steps in training", 0),
        said("train_seconds", "training s", 0),
    ]
    return f"{len(aggregate['seeds'])} seeds (mean ± 95% CI): " + ", ".join(
        part for part in parts if part is not None
    )


def _train(args: argparse.Namespace) -> int:
    """Train or resume, then print where the model is and the summary line(s)."""
    try:
        if args.seeds is not None:
            return _train_seeds(args)
        run_folder, summary = _start(args)
    except KeyboardInterrupt:  # before training started: train() removed the new run folder
        stderr_line(PROG, "interrupted before training started; nothing saved")
        return 128 + signal.SIGINT
    if summary["interrupted"]:
        stderr_line(
            PROG,
            f"interrupted ({summary['signal']}) at {summary['total_timesteps']} steps;"
            f" saved {run_folder} (model.zip, summary.json, config.yaml); resume with:"
            f" {python_command()} train.py --resume {shlex.quote(str(run_folder))}",
        )
        return 128 + signal.Signals[summary["signal"]]
    print(f"saved model: {run_folder / 'model.zip'}")
    print(summary_line(summary))
    if "unshielded" in summary:
        print(f"unshielded twin ({summary['unshielded']['run']}): ", end="")
        print(summary_line({**summary["unshielded"], "shielded": False}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
