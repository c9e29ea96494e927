"""``python -m agents.compare``: the shield's case in one table (PPO behind the shield next
to the standard safe-RL baselines).

    python -m agents.compare                                  # every row, 5 / 3 seeds
    python -m agents.compare --rows ppo_shielded --seeds 2 --set total_timesteps=20000
    python -m agents.compare --backend ray --workers 2        # the training runs as Ray tasks

Rows (:data:`ROWS`): PPO behind the shield (the default config); PPO without it, same
budget; that unshielded policy deployed behind the shield (its runs, evaluated shielded);
PPO-Lagrangian without the shield (``algorithm: ppo_lagrangian``, cost = ``info["cost"]``,
d = 25 per episode); torque-action PPO behind the shield (``env.action: torque``, its own
budget, ``--torque-timesteps``); the impedance controller behind the shield (no
learning, the reference).

Every training run is a ``train.py`` run folder, ``runs/<name>/<row>_seed<k>/`` (seeds
0 … k−1), trained without its own evaluation. A finished run is reused and an
interrupted one resumed, so the command picks up where it stopped. Every policy is then
evaluated on the same ``--episodes`` held-out goals (seeds 50000 on), which no training
(seeds < 10000 · n_envs) or model selection sees. Per row: each column's mean and 95 %
confidence interval over the training seeds (Student's t). Writes ``--json`` (default
``results/rl_comparison.json``), ``--markdown`` and ``--plot`` (learning curves with 95 %
bands over seeds).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.training import (
    check_config,
    mean_ci95,
    read_records,
    read_summary,
    resolve_config,
    resume,
    train,
    write_atomic,
)
from safe_invariance_env.cli.common import add_backend, add_overrides, add_progress, backend_of, run
from safe_invariance_env.cli.config import PositiveInt, argument_type, load_yaml, merge
from safe_invariance_env.errors import ConfigError
from safe_invariance_env.execution import Backend, run_jobs

PROG = "python -m agents.compare"
#: The first seed of the held-out goals every policy is evaluated on.
EVAL_SEED = 50_000


@dataclass(frozen=True)
class Row:
    """One row of the comparison: how its policies are trained (``overrides`` of the train
    config; None: not trained) or taken (``source``: another row's runs), and evaluated."""

    name: str
    algorithm: str
    shielded_training: bool | None  # None: no training
    shielded_eval: bool
    action: str
    overrides: Mapping[str, Any] | None = None
    source: str | None = None
    policy: str | None = None  # a named controller instead of trained runs
    torque_budget: bool = False  # trained at --torque-timesteps
    many_seeds: bool = True  # --seeds (else --other-seeds)
    notes: str = ""


ROWS: tuple[Row, ...] = (
    Row("ppo_shielded", "ppo", True, True, "ee_velocity", {}),
    Row("ppo_unshielded", "ppo", False, False, "ee_velocity", {"shield": {"enabled": False}}),
    Row("ppo_unshielded_deployed_shielded", "ppo", False, True, "ee_velocity",
        source="ppo_unshielded", notes="the ppo_unshielded policies, evaluated shielded"),
    Row("ppo_lagrangian", "ppo_lagrangian", False, False, "ee_velocity",
        {"algorithm": "ppo_lagrangian", "shield": {"enabled": False}}),
    Row("ppo_torque_shielded", "ppo", True, True, "torque", {"env": {"action": "torque"}},
        torque_budget=True, many_seeds=False),
    Row("impedance_shielded", "impedance", None, True, "torque", policy="impedance",
        many_seeds=False, notes="no learning"),
)  # fmt: skip
ROW_NAMES = tuple(row.name for row in ROWS)


@dataclass
class Plan:
    """What one invocation runs: rows, seeds per row, budgets and where runs go."""

    rows: tuple[Row, ...]
    seeds: int
    other_seeds: int
    episodes: int
    overrides: list[str]
    torque_timesteps: int | None
    runs_dir: Path
    backend: Backend
    progress: bool

    def seeds_of(self, row: Row) -> list[int]:
        source = next((r for r in self.rows if r.name == row.source), None) or row
        return list(range(self.seeds if source.many_seeds else self.other_seeds))


def run_config(plan: Plan, row: Row, seed: int) -> dict[str, Any]:
    """The train config of ``row``'s run with ``seed`` (no evaluation of its own)."""
    assert row.overrides is not None
    # the row's own keys (shield.enabled, algorithm, env.action) win over --set
    config = merge(resolve_config(None, plan.overrides), row.overrides)
    config.update(seed=seed, name=f"{row.name}_seed{seed}", eval_episodes=0,
                  compare_unshielded=False,  # absolute: a Ray worker may run elsewhere
                  runs_dir=str(plan.runs_dir.resolve()))  # fmt: skip
    if row.torque_budget and plan.torque_timesteps is not None:
        config["total_timesteps"] = plan.torque_timesteps
    return check_config(config)


@dataclass(frozen=True)
class TrainJob:
    """One training run of the comparison (picklable: a process or Ray task runs it)."""

    config: dict[str, Any]
    progress: bool = False  # the run's own bar (runs in this process only)


def train_or_reuse(job: TrainJob) -> dict[str, Any]:
    """The summary of the job's run folder: reused if it finished with this budget, else
    resumed (interrupted, killed with checkpoints, or a larger budget), or trained anew."""
    config = job.config
    folder = Path(config["runs_dir"]) / config["name"]
    if not folder.exists():
        return train(config, progress=job.progress)[1]
    if not (folder / "config.yaml").is_file():
        raise ConfigError(f"{folder}: exists but is not a train.py run folder (no config.yaml)")
    changed = config_changes(load_yaml(folder / "config.yaml"), config)
    if changed:  # reuse only a run of this very config (its budget aside)
        raise ConfigError(
            f"{folder}: trained with another config ({'; '.join(changed[:4])}); give the "
            "comparison another --name, or remove the run"
        )
    summary = read_summary(folder)
    finished = summary is not None and not summary.get("interrupted", False)
    if finished and summary["total_timesteps"] >= config["total_timesteps"]:
        return summary
    return resume(folder, job.progress, config["total_timesteps"])[1]


#: Keys a reused run may differ in: its budget (a resume extends it) and where it lies.
_FREE_KEYS = frozenset({"total_timesteps", "runs_dir", "name"})


def config_changes(stored: Mapping[str, Any], wanted: Mapping[str, Any]) -> list[str]:
    """``"key: stored → wanted"`` for every (dotted) key whose value differs, but
    :data:`_FREE_KEYS`."""

    def flat(node: Any, prefix: str = "") -> dict[str, Any]:
        if isinstance(node, Mapping):
            out: dict[str, Any] = {}
            for key, value in node.items():
                out.update(flat(value, f"{prefix}{key}."))
            return out
        return {prefix[:-1]: node}

    old, new = flat(json.loads(json.dumps(stored))), flat(json.loads(json.dumps(wanted)))
    return [
        f"{key}: {old.get(key)!r} → {new.get(key)!r}"
        for key in sorted(old.keys() | new.keys())
        if key.split(".")[0] not in _FREE_KEYS and old.get(key) != new.get(key)
    ]


def _evaluate(plan: Plan, row: Row, policy: str, options: Mapping[str, Any]) -> dict[str, Any]:
    """One policy on the held-out goals in ``row``'s evaluation setting."""
    from safe_invariance_env.evaluation import evaluate

    results, grouped = evaluate(
        [policy], options["env"], options["shield"], plan.episodes, EVAL_SEED,
        (row.shielded_eval,), plan.backend.workers, trace=False, progress=plan.progress,
        backend=plan.backend.name, address=plan.backend.address,
    )  # fmt: skip
    episodes = next(iter(grouped.values()))
    result = results[0]
    return {
        "success": result["success_rate"],
        "return": result["mean_return"],
        "eval_cost": float(np.mean([e.safety["cost"] for e in episodes])),
        "eval_violations": result["violations"] + result["limit_violations"],
        "eval_violations_without_premise_break": result["violations_without_premise_break"],
    }


def _training_columns(summary: Mapping[str, Any], run_folder: Path) -> dict[str, Any]:
    safety = summary["training_safety"]
    costs = [record["safety"].get("cost", 0.0) for record in read_records(run_folder)]
    return {
        "train_violation_steps": safety["violations"] + safety["limit_violations"],
        "train_violation_steps_without_premise_break": safety["violations_without_premise_break"],
        "train_episodes_violated": safety["episodes_with_violation"],
        "train_episodes_violated_without_premise_break": safety[
            "episodes_violated_without_premise_break"
        ],
        "train_cost": float(np.mean(costs)) if costs else 0.0,
        "env_steps": summary["total_timesteps"],
        "wall_seconds": summary["train_seconds"],
    }


#: Per-seed columns aggregated into each row (mean and 95 % CI over seeds).
COLUMNS = (
    "success", "return", "eval_cost", "eval_violations",
    "eval_violations_without_premise_break", "train_violation_steps",
    "train_violation_steps_without_premise_break", "train_episodes_violated",
    "train_episodes_violated_without_premise_break", "train_cost", "env_steps",
    "wall_seconds",
)  # fmt: skip


def compare(plan: Plan) -> dict[str, Any]:
    """Train (or reuse) every row's runs, evaluate every policy, aggregate: the JSON document."""
    started = time.perf_counter()
    trained = [row for row in plan.rows if row.overrides is not None]
    # One run at a time here shows each run's own bar; parallel jobs show the job count.
    here = plan.backend.name == "local" and plan.backend.workers <= 1
    jobs = [TrainJob(run_config(plan, row, seed), plan.progress and here)
            for row in trained for seed in plan.seeds_of(row)]  # fmt: skip
    summaries = run_jobs(
        train_or_reuse, jobs, plan.backend, describe=lambda j: f"run {j.config['name']}",
        progress=plan.progress and not here, label="training runs",
    )  # fmt: skip
    by_run = {job.config["name"]: s for job, s in zip(jobs, summaries, strict=True)}
    rows = []
    for row in plan.rows:
        per_seed = []
        if row.policy is not None:
            options = {"env": resolve_config(None, plan.overrides)["env"], "shield": {}}
            per_seed.append({"seed": None, **_evaluate(plan, row, row.policy, options)})
        else:
            source = row.source or row.name
            for seed in plan.seeds_of(row):
                folder = plan.runs_dir / f"{source}_seed{seed}"
                config = load_yaml(folder / "config.yaml")
                options = {"env": config["env"], "shield": config["shield"]}
                entry = {"seed": seed, "run": str(folder)}
                entry.update(_evaluate(plan, row, f"ppo:{folder}", options))
                entry.update(_training_columns(by_run[f"{source}_seed{seed}"], folder))
                if row.source is not None:  # the source row's runs: their training safety
                    entry = {key: value for key, value in entry.items()  # is that row's
                             if not key.startswith("train_")}  # fmt: skip
                per_seed.append(entry)
        rows.append(_row_document(row, per_seed))
    return {
        "rows": rows,
        "eval_seeds": [EVAL_SEED, EVAL_SEED + plan.episodes - 1],
        "overrides": plan.overrides,
        "torque_timesteps": plan.torque_timesteps,
        "run_dependent": {"backend": plan.backend.name, "seconds": time.perf_counter() - started},
    }


def _row_document(row: Row, per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    document: dict[str, Any] = {
        "name": row.name,
        "algorithm": row.algorithm,
        "shielded_training": row.shielded_training,
        "shielded_eval": row.shielded_eval,
        "action": row.action,
        "seeds": len(per_seed) if row.policy is None else 0,
        "notes": row.notes,
    }
    for column in COLUMNS:
        values = [entry[column] for entry in per_seed if column in entry]
        if values:
            stats = mean_ci95(values)
            document[f"{column}_mean"] = stats["mean"]
            document[f"{column}_ci95"] = stats["ci95"]
    document["per_seed"] = per_seed
    return document


def markdown(document: Mapping[str, Any]) -> str:
    """The comparison as a Markdown table (mean ± 95 % CI half-width over seeds)."""

    def cell(row: Mapping[str, Any], column: str, digits: int) -> str:
        mean = row.get(f"{column}_mean")
        if mean is None:
            return "—"
        spread = row.get(f"{column}_ci95")
        return f"{mean:.{digits}f}" + ("" if spread is None else f" ± {spread:.{digits}f}")

    header = ("row", "training", "eval", "seeds", "success", "return", "eval cost / episode",
              "training violating physics steps", "training cost / episode", "env steps",
              "training min")  # fmt: skip
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in document["rows"]:
        training = {None: "—", True: "shielded", False: "unshielded"}[row["shielded_training"]]
        minutes = row.get("wall_seconds_mean")
        lines.append("| " + " | ".join((
            f"`{row['name']}`", training, "shielded" if row["shielded_eval"] else "unshielded",
            str(row["seeds"]), cell(row, "success", 2), cell(row, "return", 0),
            cell(row, "eval_cost", 1), cell(row, "train_violation_steps", 0),
            cell(row, "train_cost", 1), cell(row, "env_steps", 0),
            "—" if minutes is None else f"{minutes / 60:.1f}",
        )) + " |")  # fmt: skip
    first, last = document["eval_seeds"]
    return "\n".join(lines) + f"\n\nEvaluation: the same held-out goals, seeds {first}–{last}."


def plot_curves(plan: Plan, path: Path, points: int = 40) -> None:
    """Training success against env steps per trained row: the mean over seeds of each
    run's trailing mean (10 % of its episodes), with a 95 % band (Student's t, clipped to
    the rate's range [0, 1])."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import stats

    from safe_invariance_env.evaluation.curves import trailing_means

    fig, ax = plt.subplots(figsize=(7, 4))
    for row in plan.rows:
        if row.overrides is None:
            continue
        curves, grid = [], None
        for seed in plan.seeds_of(row):
            records = read_records(plan.runs_dir / f"{row.name}_seed{seed}")
            if len(records) < 2:
                continue
            steps = np.array([r["step"] for r in records], dtype=float)
            success = trailing_means([float(r.get("success", False)) for r in records],
                                     max(len(records) // 10, 1))  # fmt: skip
            grid = np.linspace(steps[0], steps[-1], points) if grid is None else grid
            curves.append(np.interp(grid, steps, success))
        if not curves or grid is None:
            continue
        data = np.array(curves)
        mean = data.mean(axis=0)
        line = ax.plot(grid, mean, label=f"{row.name} ({len(curves)} seeds)")[0]
        if len(curves) > 1:
            half = stats.t.ppf(0.975, len(curves) - 1) * data.std(axis=0, ddof=1)
            half /= np.sqrt(len(curves))
            low, high = np.clip(mean - half, 0.0, 1.0), np.clip(mean + half, 0.0, 1.0)
            ax.fill_between(grid, low, high, color=line.get_color(), alpha=0.2)  # a rate
    ax.set(xlabel="env steps", ylabel="training success (trailing mean)", ylim=(-0.02, 1.02),
           title="Learning curves, mean and 95 % band over training seeds")  # fmt: skip
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    parser.add_argument("--name", default="rl_comparison", help="runs/<name>/ holds the runs")
    parser.add_argument("--rows", nargs="+", choices=ROW_NAMES, default=list(ROW_NAMES))
    parser.add_argument("--seeds", type=argument_type(PositiveInt), default=5,
                        help="training seeds of the PPO and Lagrangian rows")  # fmt: skip
    parser.add_argument("--other-seeds", type=argument_type(PositiveInt), default=3,
                        help="training seeds of the torque row")  # fmt: skip
    parser.add_argument("--episodes", type=argument_type(PositiveInt), default=100,
                        help="held-out goals every policy is evaluated on")  # fmt: skip
    parser.add_argument("--torque-timesteps", type=argument_type(PositiveInt),
                        help="the torque row's budget (default: total_timesteps)")  # fmt: skip
    add_overrides(parser, "train config overrides of every run (e.g. total_timesteps=200000)")
    parser.add_argument("--runs-dir", type=Path, default=Path("runs"))
    parser.add_argument("--json", type=Path, default=Path("results/rl_comparison.json"))
    parser.add_argument("--markdown", type=Path, help="also write the table here")
    parser.add_argument("--plot", type=Path, help="also draw the learning curves here (PNG)")
    add_backend(parser, "where the training runs and evaluations run",
                "jobs at once (each training run uses n_envs cores)", workers=1)  # fmt: skip
    add_progress(parser)
    args = parser.parse_args(argv)
    missing = {row.source for row in ROWS if row.name in args.rows and row.source} - set(args.rows)
    if missing:
        parser.error(f"--rows: the deployed row evaluates the runs of {sorted(missing)}; add it")
    return args


def _compare(args: argparse.Namespace) -> int:
    plan = Plan(
        rows=tuple(r for r in ROWS if r.name in args.rows), seeds=args.seeds,
        other_seeds=args.other_seeds, episodes=args.episodes, overrides=list(args.set),
        torque_timesteps=args.torque_timesteps, runs_dir=args.runs_dir / args.name,
        backend=backend_of(args), progress=args.progress,
    )  # fmt: skip
    resolve_config(None, plan.overrides)  # a bad override fails before any run
    document = compare(plan)
    table = markdown(document)
    print(table)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(args.json, json.dumps(document, indent=1))
    print(f"wrote {args.json}")
    if args.markdown:
        args.markdown.write_text(table + "\n")
    if args.plot:
        plot_curves(plan, args.plot)
        print(f"wrote {args.plot}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Exit status 0, 2 on bad input (one line)."""
    return run(PROG, _compare, parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
