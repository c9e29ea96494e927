"""Sweeps: training runs over config keys × seeds, on Ray Tune or one after another here.

A sweep file (YAML; every key but ``parameters`` optional)::

    name: lr_sweep               # trials write runs/<name>/<trial>/ (train.py's run folder)
    config: train.yaml           # a train.py config, relative to this file (default: defaults)
    set: {total_timesteps: 20000}    # overrides of every trial (dotted keys)
    search: grid                 # grid: every combination; random: `samples` draws
    samples: 4                   # random only: parameter draws (each runs every seed)
    search_seed: 0               # random only: the draws' seed
    parameters:                  # dotted config keys
      ppo.learning_rate: [1.0e-4, 3.0e-4]        # grid: the values
      # random: {uniform: [LOW, HIGH]}, {loguniform: [LOW, HIGH]} or {choice: [A, B]}
    seeds: [0, 1]
    evaluation_episodes: 4       # after training: the trained policy, shield as trained

Every trial trains one run (:func:`~agents.training.train`), evaluates its
model on the same seeds (10000, 10001, …) and reports one record (:data:`RECORD_KEYS`).
On the ``ray`` backend Ray Tune runs the trials (its variant generator, one trial per
``n_envs`` CPUs, its result storage under ``runs/<name>/tune/``); on ``local`` they run
one after another in this process. A grid gives the same trials on both; a random search
draws with Tune's generator on one and numpy's on the other (each repeatable with
``search_seed``), so their draws differ. :func:`write_comparison` writes the records as CSV,
Markdown and a plot.
"""

from __future__ import annotations

import copy
import csv
import itertools
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.training import DEFAULTS, check_config
from safe_invariance_env.cli.config import (
    NonNegativeInt,
    PositiveInt,
    check,
    check_schema,
    load_yaml,
    merge,
)
from safe_invariance_env.errors import ConfigError, JobsFailedError
from safe_invariance_env.execution import Backend, connect_ray

#: Types of a sweep file's keys.
SWEEP_SCHEMA: dict[str, Any] = {
    "name": str,
    "config": str | None,
    "set": dict[str, Any],
    "search": str,
    "samples": PositiveInt,
    "search_seed": NonNegativeInt,
    "parameters": dict[str, Any],
    "seeds": list[NonNegativeInt],
    "evaluation_episodes": PositiveInt,
}
SEARCHES = ("grid", "random")
#: Distributions of a random search's parameter.
DISTRIBUTIONS = ("uniform", "loguniform", "choice")
#: Keys of a trial's record, in table order (after the parameters).
RECORD_KEYS = (
    "trial",
    "seed",
    "success_rate",
    "mean_return",
    "violations",
    "violations_without_premise_break",
    "mean_shield_active",
    "training_violations_per_1e6",
    "train_seconds",
    "run",
)


@dataclass(frozen=True)
class Sweep:
    """A checked sweep file: the base train config, the search and where trials write."""

    name: str
    base: dict[str, Any]
    search: str
    samples: int
    search_seed: int
    parameters: dict[str, Any]
    seeds: tuple[int, ...]
    evaluation_episodes: int
    folder: Path

    @property
    def parameter_names(self) -> list[str]:
        return list(self.parameters)


def _nested(dotted: Mapping[str, Any]) -> dict[str, Any]:
    """``{"a.b": 1}`` → ``{"a": {"b": 1}}``."""
    out: dict[str, Any] = {}
    for key, value in dotted.items():
        *parents, leaf = key.split(".")
        node = out
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return out


def _check_parameter(search: str, key: str, spec: Any) -> Any:
    where = f"parameters.{key}"
    if search == "grid":
        values = check(where, spec, list[Any])
        if not values:
            raise ConfigError(f"{where}: expected a non-empty list of values, got []")
        return values
    spec = check(where, spec, dict[str, Any])
    if len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
        raise ConfigError(
            f"{where}: expected one of {{uniform: [LOW, HIGH]}}, {{loguniform: [LOW, HIGH]}} "
            f"or {{choice: [A, B, ...]}}, got {spec!r}"
        )
    [(kind, arguments)] = spec.items()
    if kind == "choice":
        choices = check(f"{where}.choice", arguments, list[Any])
        if not choices:
            raise ConfigError(f"{where}.choice: expected a non-empty list, got []")
        return spec
    bounds = check(f"{where}.{kind}", arguments, list[float])
    if len(bounds) != 2 or not bounds[0] < bounds[1] or (kind == "loguniform" and bounds[0] <= 0):
        wanted = "0 < LOW < HIGH" if kind == "loguniform" else "LOW < HIGH"
        raise ConfigError(f"{where}.{kind}: expected [LOW, HIGH] with {wanted}, got {arguments!r}")
    return {kind: bounds}


def load_sweep(
    path: str | Path, overrides: Mapping[str, Any] | None = None, runs_dir: str | None = None
) -> Sweep:
    """The sweep file at ``path`` checked: unknown keys, bad values and parameters that are
    not config keys raise :class:`ConfigError`; ``overrides`` (nested) apply to every trial."""
    file = Path(path)
    raw = load_yaml(file)
    unknown = sorted(set(raw) - set(SWEEP_SCHEMA))
    if unknown:
        raise ConfigError(f"{file}: unknown sweep key(s) {unknown}; valid: {list(SWEEP_SCHEMA)}")
    if "parameters" not in raw:
        raise ConfigError(f"{file}: expected a 'parameters' mapping of config keys to search")
    sweep = check_schema(raw, SWEEP_SCHEMA)
    search = sweep.get("search", "grid")
    if search not in SEARCHES:
        raise ConfigError(f"search: expected one of {SEARCHES}, got {search!r}")
    if search == "grid" and "samples" in sweep:
        raise ConfigError("samples: only a random search draws samples; drop it or set search")
    base = copy.deepcopy(DEFAULTS)
    if sweep.get("config"):
        base = merge(base, load_yaml(file.parent / sweep["config"]))
    base = merge(base, _nested(sweep.get("set", {})))
    base = merge(base, overrides or {})
    parameters = {
        key: _check_parameter(search, key, spec) for key, spec in sweep["parameters"].items()
    }
    if not parameters:
        raise ConfigError("parameters: expected at least one config key to search")
    taken = sorted({"seed", "name", "runs_dir"} & set(parameters))
    if taken:
        raise ConfigError(f"parameters: {taken} are set by the sweep itself (seeds:, name:)")
    seeds = tuple(sweep.get("seeds", [base["seed"]]))
    if not seeds or len(set(seeds)) != len(seeds):
        raise ConfigError(f"seeds: expected a non-empty list of distinct seeds, got {list(seeds)}")
    name = sweep.get("name", file.stem)
    folder = Path(runs_dir or base["runs_dir"]).resolve() / name
    checked = Sweep(
        name,
        base,
        search,
        sweep.get("samples", 1),
        sweep.get("search_seed", 0),
        parameters,
        seeds,
        sweep.get("evaluation_episodes", 4),
        folder,
    )
    for params in _local_variants(checked):  # a bad key or value fails before any trial
        trial_config(checked, params, seeds[0], "check")
    return checked


def trial_config(sweep: Sweep, params: Mapping[str, Any], seed: int, name: str) -> dict:
    """The checked train config of one trial (:class:`ConfigError` names a bad key)."""
    try:
        config = merge(sweep.base, _nested(params))
    except ConfigError as error:
        raise ConfigError(f"parameters: {error}") from None
    return check_config({**config, "seed": seed, "name": name, "runs_dir": str(sweep.folder)})


def trial_name(params: Mapping[str, Any], seed: int) -> str:
    """A run folder name from the trial's parameters and seed, e.g.
    ``learning_rate-0.0003_seed-0``."""
    parts = [f"{key.rsplit('.', 1)[-1]}-{_short(value)}" for key, value in params.items()]
    return re.sub(r"[^A-Za-z0-9_.\-]", "", "_".join([*parts, f"seed-{seed}"]))


def _short(value: Any) -> str:
    return f"{value:.4g}" if isinstance(value, float) else str(value).replace(" ", "")


def run_trial(sweep: Sweep, params: Mapping[str, Any], seed: int) -> dict[str, Any]:
    """Train and evaluate one trial (in whatever process calls it); its record."""
    from agents.training import train
    from safe_invariance_env.evaluation import evaluate

    config = trial_config(sweep, params, seed, trial_name(params, seed))
    run, summary = train(config, progress=False)
    shield = config["shield"]
    [row], _ = evaluate(
        [str(run / "model.zip")],
        config["env"],
        {k: v for k, v in shield.items() if k != "enabled"},
        sweep.evaluation_episodes,
        seed=10_000,
        settings=(bool(shield.get("enabled", True)),),
        workers=1,
        trace=False,
        progress=False,
    )
    training = summary["training_safety"]
    return {
        **params,
        "trial": run.name,
        "seed": seed,
        "success_rate": row["success_rate"],
        "mean_return": row["mean_return"],
        "violations": row["violations"] + row["limit_violations"],
        "violations_without_premise_break": row["violations_without_premise_break"],
        "mean_shield_active": row["mean_shield_active"],
        "training_violations_per_1e6": training["violations_per_1e6"]
        + training["limit_violations_per_1e6"],
        "train_seconds": summary["train_seconds"],
        "run": str(run),
    }


def _local_variants(sweep: Sweep) -> list[dict[str, Any]]:
    """The parameter settings of a sweep run here: the grid, or ``samples`` draws."""
    if sweep.search == "grid":
        keys = list(sweep.parameters)
        return [
            dict(zip(keys, values, strict=True))
            for values in itertools.product(*sweep.parameters.values())
        ]
    rng = np.random.default_rng(sweep.search_seed)
    draws = []
    for _ in range(sweep.samples):
        draw = {}
        for key, spec in sweep.parameters.items():
            [(kind, arguments)] = spec.items()
            if kind == "choice":
                draw[key] = arguments[int(rng.integers(len(arguments)))]
            elif kind == "uniform":
                draw[key] = float(rng.uniform(*arguments))
            else:
                draw[key] = float(np.exp(rng.uniform(*np.log(arguments))))
        draws.append(draw)
    return draws


def run_sweep(sweep: Sweep, backend: Backend, progress: bool = True) -> list[dict[str, Any]]:
    """Every trial's record (parameters, then :data:`RECORD_KEYS`), in trial order.

    A failed trial does not stop the others; once all have ended,
    :class:`JobsFailedError` names each failed one (parameters and seed) and holds the
    others' records in ``results``.
    """
    if backend.name == "ray":
        return _run_on_tune(sweep, backend)
    from tqdm import tqdm

    trials = [(params, seed) for params in _local_variants(sweep) for seed in sweep.seeds]
    records: list[dict[str, Any] | None] = []
    failures = []
    for params, seed in tqdm(trials, desc="sweep trials", unit="trial", disable=not progress):
        try:
            records.append(run_trial(sweep, params, seed))
        except Exception as error:
            records.append(None)
            failures.append((_describe(params, seed), f"{type(error).__name__}: {error}"))
    _raise_failures(records, failures)
    return records


def _describe(params: Mapping[str, Any], seed: int) -> str:
    return ", ".join([*(f"{k}={v!r}" for k, v in params.items()), f"seed={seed}"])


def _raise_failures(records: list[Any], failures: list[tuple[str, str]]) -> None:
    if failures:
        raise JobsFailedError.of("sweep trials", records, failures)


def _tune_trainable(tune_config: dict[str, Any], sweep: Sweep) -> None:
    from ray import tune

    tune.report(run_trial(sweep, tune_config["params"], tune_config["seed"]))


def _tune_space(sweep: Sweep) -> dict[str, Any]:
    from ray import tune

    params: dict[str, Any] = {}
    for key, spec in sweep.parameters.items():
        if sweep.search == "grid":
            params[key] = tune.grid_search(spec)
        else:
            [(kind, arguments)] = spec.items()
            distribution = getattr(tune, kind)  # tune.uniform, tune.loguniform, tune.choice
            params[key] = distribution(arguments) if kind == "choice" else distribution(*arguments)
    return {"params": params, "seed": tune.grid_search(list(sweep.seeds))}


def _run_on_tune(sweep: Sweep, backend: Backend) -> list[dict[str, Any]]:
    connect_ray(backend)
    from ray import tune
    from ray.tune.search import BasicVariantGenerator

    cpus = trial_config(sweep, _local_variants(sweep)[0], sweep.seeds[0], "check")["n_envs"]
    tuner = tune.Tuner(
        tune.with_resources(tune.with_parameters(_tune_trainable, sweep=sweep), {"cpu": cpus}),
        param_space=_tune_space(sweep),
        tune_config=tune.TuneConfig(
            # a random draw is kept for every seed; random_state makes the draws repeatable
            search_alg=BasicVariantGenerator(
                constant_grid_search=True, random_state=sweep.search_seed
            ),
            num_samples=sweep.samples if sweep.search == "random" else 1,
            trial_dirname_creator=lambda trial: trial_name(
                trial.config["params"], trial.config["seed"]
            ),
        ),
        run_config=tune.RunConfig(name="tune", storage_path=str(sweep.folder), verbose=1),
    )
    outcomes = []
    for result in tuner.fit():
        params, seed = result.config["params"], result.config["seed"]
        record = None if result.error else {k: result.metrics[k] for k in _record_keys(sweep)}
        outcomes.append((trial_name(params, seed), record, _describe(params, seed), result.error))
    if sweep.search == "grid":  # the order of a local sweep: settings, then seeds
        order = {
            trial_name(params, seed): index
            for index, (params, seed) in enumerate(
                (params, seed) for params in _local_variants(sweep) for seed in sweep.seeds
            )
        }
        outcomes.sort(key=lambda outcome: order[outcome[0]])
    records = [record for _, record, _, _ in outcomes]
    failures = [(trial, str(error)) for _, _, trial, error in outcomes if error is not None]
    _raise_failures(records, failures)
    return records


def _record_keys(sweep: Sweep) -> list[str]:
    return [*sweep.parameter_names, *RECORD_KEYS]


#: Record keys of the comparison table and plot: (title, format).
_COMPARED = {
    "success_rate": ("success", "{:.2f}"),
    "mean_return": ("return", "{:.1f}"),
    "violations": ("violations", "{}"),
    "violations_without_premise_break": ("viol. w/o break", "{}"),
    "mean_shield_active": ("shield active", "{:.3f}"),
    "training_violations_per_1e6": ("train viol./1e6", "{:.0f}"),
    "train_seconds": ("train s", "{:.0f}"),
}


def write_comparison(sweep: Sweep, records: Sequence[Mapping[str, Any]]) -> tuple[Path, Path, Path]:
    """``trials.csv``, ``trials.md`` and ``trials.png`` in the sweep's folder: one row per
    trial (evaluation: success, return, violations, shield activity; training violations)
    and a plot of those four per trial. Returns their paths."""
    sweep.folder.mkdir(parents=True, exist_ok=True)
    keys = _record_keys(sweep)
    csv_path = sweep.folder / "trials.csv"
    with csv_path.open("w", newline="") as file:
        writer = csv.DictWriter(file, keys)
        writer.writeheader()
        writer.writerows({key: record[key] for key in keys} for record in records)
    titles = ["trial", *(_COMPARED[key][0] for key in _COMPARED)]
    body = [
        [str(r["trial"]), *(fmt.format(r[key]) for key, (_, fmt) in _COMPARED.items())]
        for r in records
    ]
    widths = [max(len(t), *(len(row[i]) for row in body)) for i, t in enumerate(titles)]
    lines = [
        "| " + " | ".join(t.ljust(w) for t, w in zip(titles, widths, strict=True)) + " |",
        "|" + "|".join("-" * (w + 2) for w in widths) + "|",
        *(
            "| " + " | ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) + " |"
            for row in body
        ),
    ]
    markdown_path = sweep.folder / "trials.md"
    markdown_path.write_text(
        f"Sweep {sweep.name}: evaluation over {sweep.evaluation_episodes} episode(s) per trial "
        "(seeds 10000…), violations in physics steps of 1 ms\n\n" + "\n".join(lines) + "\n"
    )
    plot_path = sweep.folder / "trials.png"
    _plot(records, plot_path)
    return csv_path, markdown_path, plot_path


def _plot(records: Sequence[Mapping[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    shown = ("success_rate", "mean_return", "violations", "mean_shield_active")
    figure, axes = plt.subplots(1, len(shown), figsize=(4 * len(shown), 3.6))
    labels = [str(r["trial"]) for r in records]
    for axis, key in zip(axes, shown, strict=True):
        values = [r[key] for r in records]
        axis.bar(range(len(records)), values, color="tab:blue")
        if key != "mean_return":  # counts and fractions: from 0, a zero still visible
            axis.set_ylim(0, max(1.0, 1.1 * max(values)))
        axis.set_title(_COMPARED[key][0])
        axis.set_xticks(range(len(records)), labels, rotation=60, ha="right", fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)
