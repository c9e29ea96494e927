"""``evaluate.py``: the command line of :mod:`safe_invariance_env.evaluation`.

    python evaluate.py --policy impedance random adversarial --run runs/ppo_shielded
    python evaluate.py --preset paper-experiment

Prints the table of policies × {shielded, unshielded} on paired seeds (a few columns;
``--wide`` all of them, their meanings in ``--help``), writes JSON, Markdown, plots
(``--plots DIR``) and a video (``--video PATH``) on request. ``--preset paper-experiment``
runs :mod:`safe_invariance_env.paper.experiment` and prints its table and Fig. 8–9 numbers.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from safe_invariance_env.cli.common import (
    add_backend,
    add_json,
    add_progress,
    run,
    write_json,
)
from safe_invariance_env.cli.config import (
    ConfigError,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    argument_type,
    check_env_options,
    load_yaml,
)
from safe_invariance_env.evaluation import (
    COLUMNS,
    COMPACT_COLUMNS,
    Column,
    Episode,
    Job,
    column_help,
    env_options_for,
    evaluate,
    markdown_table,
    separation_table,
    shield_latency,
)
from safe_invariance_env.paper.experiment import run_paper_experiment

PROG = "evaluate.py"
#: Where ``--preset paper-experiment`` writes its figures unless ``--plots`` is given.
PAPER_FIGURES = Path("figures/evaluation")
#: The policies evaluated when ``--policy`` is not given (a ``--run`` model is added).
DEFAULT_POLICIES = ("impedance", "random", "adversarial")
#: ``--only`` → the shield settings evaluated.
SETTINGS: dict[str | None, tuple[bool, ...]] = {
    "shielded": (True,),
    "unshielded": (False,),
    None: (True, False),
}


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Evaluate policies shielded vs unshielded on PandaHuman-v1.",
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
    add_backend(
        parser,
        backend_help="where the episodes run: local processes, or Ray tasks "
        "(pip install -e '.[ray]')",
        workers_help="parallel processes",
    )
    parser.add_argument("--env-config", type=Path, help="YAML of PandaHuman-v1 options")
    parser.add_argument(
        "--only", choices=["shielded", "unshielded"], help="run one setting instead of both"
    )
    parser.add_argument("--wide", action="store_true", help="print every column of the table")
    parser.add_argument(
        "--iso-15066",
        nargs="?",
        const=0.2,
        default=0.0,
        type=argument_type(PositiveFloat),
        metavar="PERIOD",
        help="also report each robot point's separation against ISO/TS 15066's protective "
        "separation distance, with a braking probe about every PERIOD s (default 0.2)",
    )
    add_json(parser, "write the results as JSON here")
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
    add_progress(parser)
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Evaluate (or run the paper preset) and print the table; exit status 0, 2 on bad
    input."""
    args = parse_args(argv)
    return run(PROG, _paper_experiment if args.preset == "paper-experiment" else _evaluate, args)


def _columns(args: argparse.Namespace) -> Sequence[Column]:
    """The table's columns: all with ``--wide``, else the compact ones."""
    return COLUMNS if args.wide else COMPACT_COLUMNS


def _paper_experiment(args: argparse.Namespace) -> int:
    """Both trials of the paper's experiment: the table, the Fig. 8–9 numbers, the figures
    (in ``--plots`` or :data:`PAPER_FIGURES`) and ``--json``."""
    folder = args.plots or PAPER_FIGURES
    rows = run_paper_experiment(folder, args.workers, args.progress)
    print(markdown_table(rows, _columns(args)))
    for row in rows:
        if "max_phi" in row:
            print(
                f"{row['policy']}: shielded max Φ = {row['max_phi']:+.2e}, "
                f"max deviation after 1 s = {row['max_deviation']:.3f} m"
            )
    print(f"wrote {folder}/paper_no_contact.png and {folder}/paper_pushes.png")
    if args.json:
        write_json(args.json, {"preset": "paper-experiment", "results": rows})
    return 0


@dataclass(frozen=True)
class _Inputs:
    """What one evaluation runs: the policy specs, the one ``--video`` records, and the
    PandaHuman-v1 and shield options."""

    policies: list[str]
    video_policy: str
    env_options: dict[str, Any]
    shield_options: dict[str, Any]


def _evaluate(args: argparse.Namespace) -> int:
    """Policies × settings on paired seeds: the table, then the files asked for."""
    inputs = _inputs(args)
    settings = SETTINGS[args.only]
    start = time.perf_counter()
    rows, grouped = evaluate(
        inputs.policies,
        inputs.env_options,
        inputs.shield_options,
        args.episodes,
        args.seed,
        settings,
        args.workers,
        progress=args.progress,
        backend=args.backend,
        address=args.address,
        separation_period=args.iso_15066,
    )
    seconds = time.perf_counter() - start
    labels = policy_labels([*inputs.policies, inputs.video_policy])
    for row in rows:
        row["policy"] = labels[row["policy"]]
    grouped = {(labels[p], s): v for (p, s), v in grouped.items()}
    table = markdown_table(rows, _columns(args))
    print(table)
    print(f"({seconds:.0f} s, seeds {args.seed}…{args.seed + args.episodes - 1})")
    if args.iso_15066:
        print(separation_table(rows))
    latency = {
        f"{policy} shield {'on' if shielded else 'off'}": summary
        for (policy, shielded), episodes in grouped.items()
        if (summary := shield_latency(episodes)) is not None
    }
    for name, summary in latency.items():
        print(
            f"shield time per physics step, {name}: p50 {summary['p50_us']:.1f} µs, "
            f"p99 {summary['p99_us']:.1f} µs, max {summary['max_us']:.1f} µs "
            f"({summary['samples']} steps)"
        )
    if args.markdown:
        args.markdown.write_text(table + "\n")
    if args.json:
        payload = _payload(args, inputs, rows, seconds)
        payload["run_dependent"]["shield_latency"] = latency
        write_json(args.json, payload, default=_jsonable)
    if args.plots:
        _write_plots(grouped, args.plots)
    if args.video:
        _write_video(args, inputs, settings[0], labels[inputs.video_policy])
    return 0


def _inputs(args: argparse.Namespace) -> _Inputs:
    """The policies and options of ``args`` (a ``--run`` adds its model and its config's
    env and shield options, ``--env-config`` its env options over them), checked here
    so that a bad one fails before any episode runs."""
    env_options: dict[str, Any] = {}
    shield_options: dict[str, Any] = {}
    policies = list(args.policy or DEFAULT_POLICIES)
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
    checked = [*policies, video_policy] if args.video else policies
    _check_policies(checked, env_options, shield_options)
    return _Inputs(policies, video_policy, env_options, shield_options)


def _check_policies(
    policies: Sequence[str], env_options: dict[str, Any], shield_options: dict[str, Any]
) -> None:
    """Build each policy once against a shielded env of these options (an unknown spec,
    a model of another env and a bad shield option fail here, not in a worker)."""
    from safe_invariance_env.controllers import make_controller
    from safe_invariance_env.envs.factory import make_env

    probe = make_env(env_options, {**shield_options, "enabled": True})
    try:
        for policy in policies:
            make_controller(policy, probe)
    finally:
        probe.close()


def _run_model(run_folder: Path) -> tuple[Path, dict[str, Any]]:
    """The newest model of a train.py run folder and the run's config; says in one line
    when that is not the model of a finished run."""
    from agents.training import latest_model

    if not run_folder.is_dir():
        raise ConfigError(f"--run: no such run folder: {run_folder}")
    saved = latest_model(run_folder)
    if not saved.finished:
        state = "was interrupted" if saved.interrupted else "did not finish (no model.zip)"
        print(f"{PROG}: {run_folder} {state}; evaluating {saved.path} ({saved.steps} steps)")
    return saved.path, load_yaml(run_folder / "config.yaml")


def _payload(
    args: argparse.Namespace, inputs: _Inputs, rows: list[dict], seconds: float
) -> dict[str, Any]:
    """The ``--json`` document: the options, the rows, and what differs between runs."""
    return {
        "env": inputs.env_options,
        "shield": inputs.shield_options,
        "results": rows,
        "run_dependent": {
            "backend": args.backend,
            "address": args.address,
            "workers": args.workers,
            "seconds": seconds,
        },
    }


def _write_plots(grouped: dict[tuple[str, bool], list[Episode]], folder: Path) -> None:
    """One episode plot per policy and the clearance histograms, as PNGs in ``folder``."""
    from safe_invariance_env.evaluation.plots import plot_clearance_histograms, plot_episode

    folder.mkdir(parents=True, exist_ok=True)
    for policy in dict.fromkeys(p for p, _ in grouped):
        file_name = re.sub(r"[^\w.-]+", "_", policy)
        plot_episode(grouped, policy, folder / f"episode_{file_name}.png")
    plot_clearance_histograms(grouped, folder / "clearance_histograms.png")
    print(f"wrote plots to {folder}/")


def _write_video(args: argparse.Namespace, inputs: _Inputs, shielded: bool, label: str) -> None:
    """``--video``: the first seed's episode of the video policy, in the first setting."""
    from safe_invariance_env.evaluation.video import write_video

    policy = inputs.video_policy
    env_options = env_options_for(policy, inputs.env_options)
    write_video(Job(policy, shielded, env_options, inputs.shield_options, (args.seed,)), args.video)
    print(f"wrote {args.video} ({label}, shield {'on' if shielded else 'off'})")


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


if __name__ == "__main__":
    sys.exit(main())
