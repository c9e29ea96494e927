"""``evaluate.py``: the command line of :mod:`safe_invariance_env.evaluation`.

    python evaluate.py --policy impedance random adversarial --run runs/ppo_shielded
    python evaluate.py --preset paper-experiment

Prints the table of policies × {shielded, unshielded} on paired seeds, writes JSON,
Markdown, plots and a video on request. Counts are physics steps (1 ms): ``human viol.``
steps with a protected robot point inside a human sphere, ``limit viol.`` steps beyond a
joint position/speed limit or below the table (the env's true constraints, without the
shield's margins); ``eps viol. w/o premise break`` counts episodes with a violation before
any premise of the guarantee broke — the guarantee says 0 (see ``SafetyMonitor``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from safe_invariance_env.config import ConfigError, check_env_options, load_yaml
from safe_invariance_env.core.solvers import SolverNotFoundError
from safe_invariance_env.core.validation import InvalidInputError
from safe_invariance_env.evaluation import Job, env_options_for, evaluate, markdown_table

# -- command line -------------------------------------------------------------------------


def _run_config(run: Path) -> dict[str, Any]:
    if not run.is_dir():
        raise ConfigError(f"--run: no such run folder: {run}")
    config_file = run / "config.yaml"
    if not (run / "model.zip").is_file() or not config_file.is_file():
        raise ConfigError(f"--run {run}: expected model.zip and config.yaml (written by train.py)")
    return load_yaml(config_file)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="evaluate.py",
        description="Evaluate policies shielded vs unshielded on PandaHuman-v0.",
    )
    parser.add_argument(
        "--policy",
        nargs="+",
        default=None,
        help="impedance, zero, random, adversarial, ppo:PATH or a model .zip "
        "(default: impedance random adversarial, plus the --run model)",
    )
    parser.add_argument("--run", type=Path, help="a train.py run folder: adds its model as 'ppo'")
    parser.add_argument("--preset", choices=["paper-experiment"], help="the paper's Sec. V")
    parser.add_argument("--episodes", type=int, default=10, help="per policy and setting")
    parser.add_argument("--seed", type=int, default=1000, help="first episode seed")
    parser.add_argument("--workers", type=int, default=2, help="parallel processes")
    parser.add_argument("--env-config", type=Path, help="YAML of PandaHuman-v0 options")
    parser.add_argument(
        "--only", choices=["shielded", "unshielded"], help="run one setting instead of both"
    )
    parser.add_argument("--json", type=Path, help="write the results as JSON here")
    parser.add_argument("--markdown", type=Path, help="write the table as Markdown here")
    parser.add_argument("--plots", type=Path, default=Path("figures/evaluation"), help="PNG folder")
    parser.add_argument("--video", type=Path, help="write one episode as .gif or .mp4")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        if args.preset == "paper-experiment":
            from safe_invariance_env.scripts.paper_experiment import run_preset

            return run_preset(args.plots, args.workers, args.json)
        return _evaluate_cli(args)
    except (ConfigError, InvalidInputError, FileNotFoundError, SolverNotFoundError) as error:
        message = error.args[0] if isinstance(error, KeyError) and error.args else error
        print(f"evaluate.py: error: {message}", file=sys.stderr)
        return 2


def _evaluate_cli(args: argparse.Namespace) -> int:
    env_options: dict[str, Any] = {}
    shield_options: dict[str, Any] = {}
    policies = list(args.policy or ["impedance", "random", "adversarial"])
    if args.run is not None:
        config = _run_config(args.run)
        env_options = dict(config.get("env", {}))
        shield_options = {k: v for k, v in config.get("shield", {}).items() if k != "enabled"}
        policies.append(str(args.run / "model.zip"))
    if args.env_config is not None:
        env_options = {**env_options, **load_yaml(args.env_config)}
    check_env_options(env_options)
    from safe_invariance_env.agents import make_controller
    from safe_invariance_env.envs.factory import make_env
    from safe_invariance_env.evaluation.plots import plot_clearance_histograms, plot_episode
    from safe_invariance_env.evaluation.video import write_video

    probe = make_env(env_options, {**shield_options, "enabled": True})
    for policy in policies:  # fail here, not in a worker
        make_controller(policy, probe)
    probe.close()
    settings = {"shielded": (True,), "unshielded": (False,), None: (True, False)}[args.only]
    start = time.perf_counter()
    rows, grouped = evaluate(
        policies, env_options, shield_options, args.episodes, args.seed, settings, args.workers
    )
    for row in rows:
        row["policy"] = _short(row["policy"])
    grouped = {(_short(p), s): v for (p, s), v in grouped.items()}
    table = markdown_table(rows)
    print(table)
    print(
        f"({time.perf_counter() - start:.0f} s, seeds {args.seed}…{args.seed + args.episodes - 1})"
    )
    if args.markdown:
        args.markdown.write_text(table + "\n")
    if args.json:
        payload = {"env": env_options, "shield": shield_options, "results": rows}
        args.json.write_text(json.dumps(payload, indent=2, default=_jsonable))
        print(f"wrote {args.json}")
    args.plots.mkdir(parents=True, exist_ok=True)
    for policy in dict.fromkeys(p for p, _ in grouped):
        plot_episode(grouped, policy, args.plots / f"episode_{policy}.png")
    plot_clearance_histograms(grouped, args.plots / "clearance_histograms.png")
    print(f"wrote plots to {args.plots}/")
    if args.video:
        job = Job(
            policies[0],
            settings[0],
            env_options_for(policies[0], env_options),
            shield_options,
            (args.seed,),
        )
        write_video(job, args.video)
        print(f"wrote {args.video}")
    return 0


def _short(policy: str) -> str:
    return "ppo" if policy.endswith(".zip") or policy.startswith("ppo:") else policy


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, tuple | np.ndarray):
        return list(value)
    return asdict(value) if hasattr(value, "__dataclass_fields__") else str(value)
