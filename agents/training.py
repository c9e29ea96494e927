"""PPO (Stable-Baselines3) on PandaHuman-v1 behind the invariance shield, as a library.

:func:`resolve_config` checks a whole config (defaults ← YAML ← overrides) before anything
starts; :func:`train` trains, saves and evaluates one run and writes ``runs/<name>/``:
``config.yaml`` (the resolved config), ``model.zip`` with ``vecnormalize.pkl`` (the
``VecNormalize`` statistics, which :class:`~safe_invariance_env.controllers.SB3Policy` loads
beside the model), ``checkpoints/`` (models and statistics), ``tb/`` (TensorBoard:
``safety/*`` running totals, ``episodes/*`` means over each rollout's finished episodes),
``initial/`` (the untrained policy and its statistics, evaluated beside the trained one),
``episodes.jsonl`` (each finished training episode: env step, return, success,
:class:`SafetyMonitor` totals), ``curves.png`` (learning curves) and ``summary.json``
(training time, the training-time safety totals, the first and last 10 % of the episodes,
success, violations, shield activity and return of the trained policy vs a random one on
held-out evaluation episodes). With ``compare_unshielded`` the same config is then trained
without the shield in ``runs/<name>/unshielded/`` (evaluated unshielded and deployed
behind the shield) and summarised under ``"unshielded"``; ``curves.png`` shows both.
``train.py`` is the command line over this.

**Interruption.** SIGINT or SIGTERM stops training at the next env step; the model,
``summary.json`` (``"interrupted": true``, with what was measured so far) and the config
are saved, and :func:`resume` continues the run from its latest model or checkpoint. A
run is counted in the env steps PPO has learned from: the steps of a rollout cut short
(PPO learns from whole rollouts) are not counted, so an interrupted and resumed run
ends at the same step count as one that ran through.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import shutil
import signal
import sys
import threading
import time
import zipfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

from agents.ppo_options import check_ppo_options
from safe_invariance_env.cli.config import (
    ConfigError,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    check,
    check_env_options,
    check_schema,
    dump,
    dumps,
    load_yaml,
    merge,
    parse_overrides,
)
from safe_invariance_env.errors import SafeInvarianceError
from safe_invariance_env.evaluation.curves import episode_means
from safe_invariance_env.shield.settings import ShieldSettings
from safe_invariance_env.wrappers.safety_monitor import safety_rates

#: The default config; ``configs/train.yaml`` holds the same values (tested).
DEFAULTS: dict[str, Any] = {
    "name": "ppo_shielded",
    "algorithm": "ppo",
    "seed": 0,
    "total_timesteps": 600_000,
    "n_envs": 2,
    "shield": {"enabled": True, "solver": "active_set", "mode": "sampled", "margin": 0.001},
    "intervention_penalty": 0.1,
    "checkpoint_every": 20_000,
    "eval_episodes": 20,
    "train_episode_seconds": None,
    "compare_unshielded": False,
    "vec_normalize": True,
    "runs_dir": "runs",
    "env": {"action": "ee_velocity", "weight_progress": 3.0, "weight_precision": 1.0},
    "ppo": {
        "learning_rate": 3e-4,
        "n_steps": 512,
        "batch_size": 64,
        "n_epochs": 10,
        "gamma": 0.98,
        "gae_lambda": 0.95,
        "clip_range": 0.2,
        "ent_coef": 0.0,
        "policy_kwargs": {"net_arch": [128, 128], "log_std_init": -1.0},
    },
    "lagrangian": {"cost_limit": 25.0, "lambda_init": 0.001, "lambda_lr": 0.035},
}

#: ``algorithm``: SB3's PPO, or PPO-Lagrangian on the env's ``info["cost"]``
#: (``safe_invariance_env.controllers.lagrangian``, its options under ``lagrangian``).
ALGORITHMS = ("ppo", "ppo_lagrangian")


#: Types of the config's own keys. ``env`` and ``shield`` options are checked by building
#: the env (:func:`check_shield_options`), ``ppo`` ones against PPO's signature.
SCHEMA: dict[str, Any] = {
    "name": str,
    "algorithm": str,
    "seed": NonNegativeInt,
    "total_timesteps": PositiveInt,
    "n_envs": PositiveInt,
    "shield": {"enabled": bool},
    "intervention_penalty": NonNegativeFloat,
    "checkpoint_every": PositiveInt,
    "eval_episodes": NonNegativeInt,
    "train_episode_seconds": PositiveFloat | None,
    "compare_unshielded": bool,
    "vec_normalize": bool,
    "runs_dir": str,
    "env": dict[str, Any],
    "ppo": dict[str, Any],
    "lagrangian": {
        "cost_limit": NonNegativeFloat,
        "lambda_init": NonNegativeFloat,
        "lambda_lr": PositiveFloat,
    },
}


def resolve_config(
    config_path: Path | None,
    overrides: Sequence[str],
    defaults: Mapping[str, Any] | None = None,
    **flags: Any,
) -> dict[str, Any]:
    """Defaults ← ``defaults`` (a command's own, e.g. ``--no-shield``'s run name) ← config
    file ← ``--set`` overrides ← flags (top-level keys; None: not given), checked by
    :func:`check_config`."""
    config = merge(DEFAULTS, defaults or {})
    config = merge(config, load_yaml(config_path)) if config_path else config
    config = merge(config, parse_overrides(overrides))
    config = merge(config, {key: value for key, value in flags.items() if value is not None})
    return check_config(config)


def check_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """The whole config typed and checked (:class:`ConfigError` naming the key, what was
    expected and what was got), so that a bad value fails before a run folder exists."""
    config = check_schema(config, SCHEMA)
    if config["algorithm"] not in ALGORITHMS:
        raise ConfigError(
            f"algorithm: expected one of {', '.join(map(repr, ALGORITHMS))}, "
            f"got {config['algorithm']!r}"
        )
    check_env_options(config["env"])
    config["ppo"] = check_ppo_options(config["ppo"])
    check_shield_options(config)
    return config


def check_shield_options(config: Mapping[str, Any]) -> None:
    """The shield's settings checked, then the training env built once here, so a bad shield
    option fails before any run starts."""
    from safe_invariance_env.envs.factory import make_env

    settings = {key: value for key, value in config["shield"].items() if key != "enabled"}
    try:
        ShieldSettings.from_mapping(settings, where="shield")
    except SafeInvarianceError as error:
        text = str(error)
        raise ConfigError(text if text.startswith("shield:") else f"shield: {text}") from None
    try:
        make_env(config["env"], config["shield"], config["intervention_penalty"]).close()
    except SafeInvarianceError as error:
        raise ConfigError(f"shield: {error}") from None


class TrainingMonitor(BaseCallback):
    """A tqdm bar with the live return and violation counts, TensorBoard scalars
    (``safety/*``), the training-time safety totals (physics steps of 1 ms) and the stop
    request of an interrupted run.

    Reads the :class:`SafetyMonitor` totals of every finished episode
    (``info["safety_episode"]``) and appends each episode to ``log`` (JSON lines);
    ``previous`` are the log's records of the run before it was resumed. :meth:`safety`
    adds the episodes still running.
    """

    def __init__(
        self,
        total: int,
        progress: bool = True,
        log: Path | None = None,
        previous: Sequence[Mapping[str, Any]] = (),
        goal_tolerance: float = 0.05,
    ) -> None:
        super().__init__()
        self.total, self.progress, self.log = total, progress, log
        self.goal_tolerance = goal_tolerance
        self.records = list(previous)
        self.rollout_start = len(self.records)
        self.stop_signal: int | None = None
        self.stopped = False  # training ended by request, not by reaching the total
        self.bar: Any = None

    @property
    def finished(self) -> list[dict[str, Any]]:
        """The safety totals of every finished episode."""
        return [r["safety"] for r in self.records if "safety" in r]

    @property
    def returns(self) -> list[float]:
        """The return of every finished episode."""
        return [r["return"] for r in self.records if "return" in r]

    def drop_after(self, step: int) -> None:
        """Forget the episodes that ended after env step ``step`` (here and in the log)."""
        self.records = [r for r in self.records if r["step"] <= step]
        if self.log is not None:
            write_atomic(self.log, "".join(json.dumps(r) + "\n" for r in self.records))

    def request_stop(self, signum: int) -> None:
        """Stop training at the next env step (a signal handler calls this)."""
        self.stop_signal = signum

    def _on_training_start(self) -> None:
        self.bar = tqdm(
            total=self.total,
            initial=self.num_timesteps,
            desc="training",
            unit="step",
            smoothing=0.05,
            disable=not self.progress,
        )

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        records = []
        for info in infos:
            record: dict[str, Any] = {}
            if "safety_episode" in info:
                record["safety"] = info["safety_episode"]
                record["success"] = bool(info["goal_distance"] < self.goal_tolerance)
            if "episode" in info:
                record["return"] = float(info["episode"]["r"])
            if record:
                records.append({"step": self.num_timesteps, **record})
        self.records += records
        if records and self.log is not None:
            with self.log.open("a") as file:
                file.writelines(json.dumps(r) + "\n" for r in records)
        self.bar.update(len(infos))
        if self.n_calls % 50 == 0:
            self.bar.set_postfix(self.postfix(), refresh=False)
        self.stopped = self.stop_signal is not None
        return not self.stopped

    def _on_rollout_start(self) -> None:
        self.rollout_start = len(self.records)

    def _on_rollout_end(self) -> None:
        for key, value in self.safety().items():
            self.logger.record(f"safety/{key}", value)
        for key, value in episode_means(self.records[self.rollout_start :]).items():
            self.logger.record(f"episodes/{key}", value)

    def _on_training_end(self) -> None:
        self.bar.set_postfix(self.postfix())
        self.bar.close()

    def postfix(self) -> dict[str, Any]:
        returns = self.returns
        mean = np.mean(returns[-20:]) if returns else float("nan")
        finished = self.finished
        violations = sum(e["violations"] for e in finished)
        limits = sum(e["limit_violations"] for e in finished)
        return {"return": f"{mean:.1f}", "viol": violations, "limit": limits}

    def safety(self, running: bool = True) -> dict[str, float]:
        """Totals over every finished episode so far and, if ``running``, the ones still
        running."""
        current = [
            totals.as_dict()
            for totals in self.training_env.get_attr("episode_totals")
            if running and totals.env_steps
        ]
        return safety_rates([*self.finished, *current])


@contextmanager
def stop_on_signals(stop: Callable[[int], None]) -> Iterator[None]:
    """Within the block SIGINT and SIGTERM call ``stop(signum)`` instead of ending the
    process. A signal the process was started to ignore (``cmd &`` in a script ignores
    SIGINT) stays ignored; only the main thread can take signals (elsewhere: no change)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {
        signum: signal.signal(signum, lambda number, _frame: stop(number))
        for signum in (signal.SIGINT, signal.SIGTERM)
        if signal.getsignal(signum) is not signal.SIG_IGN
    }
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


@dataclass(frozen=True)
class SavedModel:
    """The newest model of a run folder: its file, the env steps it learned from and
    whether the run finished (``summary.json`` without ``"interrupted": true``)."""

    path: Path
    steps: int
    finished: bool
    interrupted: bool


_CHECKPOINT = re.compile(r"ppo_(\d+)_steps\.zip")


def read_summary(run: Path) -> dict[str, Any] | None:
    """A run folder's ``summary.json``, or None if there is none yet (or it is unreadable:
    a run killed while writing it is resumed from its checkpoints)."""
    file = run / "summary.json"
    if not file.is_file():
        return None
    try:
        summary = json.loads(file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return summary if isinstance(summary, dict) else None


def saved_models(run: Path) -> list[SavedModel]:
    """The models of a run folder, newest first: ``model.zip`` of a finished or
    interrupted run (its step count from ``summary.json``) and the checkpoints (a run
    killed without saving).

    Newest means most learned from. A checkpoint is named by SB3's step counter, which
    runs ahead of learning inside a rollout: ``ppo_128_steps.zip`` taken at the last step
    of the second 64-step rollout holds the weights of the first, as does the
    ``model.zip`` of a run stopped at that step (saved at 64 learned steps). They are
    ranked by :func:`learned_steps`, ``model.zip`` first on a tie."""
    if not (run / "config.yaml").is_file():
        raise ConfigError(f"{run}: not a train.py run folder (no config.yaml)")
    config = _run_config(run)
    per_rollout = rollout_steps(config)
    summary = read_summary(run)
    candidates = []
    steps = summary.get("total_timesteps") if summary is not None else None
    if isinstance(steps, int) and (run / "model.zip").is_file():
        candidates.append((steps, 1, steps, run / "model.zip"))
    for path in (run / "checkpoints").glob("ppo_*_steps.zip"):
        match = _CHECKPOINT.fullmatch(path.name)
        if match:
            counter = int(match.group(1))
            candidates.append((learned_steps(counter, per_rollout), 0, counter, path))
    if not candidates:
        raise ConfigError(
            f"{run}: expected model.zip with summary.json, or checkpoints/ppo_<steps>_steps.zip"
        )
    interrupted = summary is not None and bool(summary.get("interrupted", False))
    return [
        SavedModel(path, steps, bool(is_model) and not interrupted, interrupted and bool(is_model))
        for _, is_model, steps, path in sorted(candidates, reverse=True)
    ]


def latest_model(run: Path) -> SavedModel:
    """The newest model of a run folder (:func:`saved_models`)."""
    return saved_models(run)[0]


def damage(saved: SavedModel, vec_normalize: bool) -> str | None:
    """Why a saved model cannot be resumed from (None: it is intact): not a readable SB3
    zip (``data`` and ``policy.pth``, every member's CRC), or, for a ``vec_normalize`` run,
    statistics beside it that are missing or do not unpickle to ``VecNormalize``."""
    try:
        with zipfile.ZipFile(saved.path) as archive:
            missing = {"data", "policy.pth"} - set(archive.namelist())
            broken = archive.testzip()
    except (OSError, zipfile.BadZipFile, EOFError) as error:
        return f"{type(error).__name__}: {error}"
    if missing or broken:
        what = f"corrupt member {broken}" if broken else f"no {', '.join(sorted(missing))}"
        return f"not an SB3 model ({what})"
    if not vec_normalize:
        return None
    from stable_baselines3.common.vec_env import VecNormalize

    from safe_invariance_env.controllers.sb3 import normalization_path

    statistics = normalization_path(saved.path)
    if not statistics.is_file():
        return f"its VecNormalize statistics {statistics.name} are missing"
    try:
        loaded = pickle.loads(statistics.read_bytes())
    except Exception as error:  # unpickling garbage raises many kinds
        return f"{statistics.name} does not unpickle ({type(error).__name__})"
    if not isinstance(loaded, VecNormalize):
        return f"{statistics.name} holds a {type(loaded).__name__}, not VecNormalize statistics"
    return None


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename, so that a crash
    or a kill never leaves a half-written file."""
    temporary = path.with_name(f".{path.name}.tmp")
    temporary.write_text(text)
    os.replace(temporary, path)


#: What ``train.py --seeds`` aggregates over its runs: (name, path into summary.json).
SEED_METRICS = (
    ("eval_success_rate", ("eval_success_rate",)),
    ("eval_return", ("eval_return_trained",)),
    ("eval_violations", ("eval_violations",)),
    ("eval_violations_without_premise_break", ("eval_violations_without_premise_break",)),
    ("train_human_violation_steps", ("training_safety", "violations")),
    ("train_limit_violation_steps", ("training_safety", "limit_violations")),
    ("train_episodes_violated_without_premise_break",
     ("training_safety", "episodes_violated_without_premise_break")),
    ("train_seconds", ("train_seconds",)),
    ("total_timesteps", ("total_timesteps",)),
)  # fmt: skip


def mean_ci95(values: Sequence[float]) -> dict[str, Any]:
    """Mean, the half-width of its 95 % confidence interval (Student's t with n − 1 degrees
    of freedom; None for one value) and the values."""
    from scipy import stats

    data = np.asarray(values, dtype=float)
    half = None
    if data.size > 1:
        half = float(stats.t.ppf(0.975, data.size - 1) * data.std(ddof=1) / np.sqrt(data.size))
    return {"mean": float(data.mean()), "ci95": half, "values": data.tolist()}


def seed_summary(summaries: Mapping[int, Mapping[str, Any]]) -> dict[str, Any]:
    """The runs of ``train.py --seeds`` (summary.json by seed) in one document: every
    :data:`SEED_METRICS` entry the summaries have, as :func:`mean_ci95` over the seeds."""
    out: dict[str, Any] = {
        "seeds": sorted(summaries),
        "runs": [summaries[seed]["run"] for seed in sorted(summaries)],
    }
    for name, path in SEED_METRICS:
        values = []
        for seed in sorted(summaries):
            node: Any = summaries[seed]
            for key in path:
                node = node.get(key) if isinstance(node, Mapping) else None
            if node is not None:
                values.append(float(node))
        if len(values) == len(summaries):
            out[name] = mean_ci95(values)
    return out


def rollout_steps(config: Mapping[str, Any]) -> int:
    """The env steps of one PPO rollout of a run config: ``n_steps`` (SB3's default 2048)
    in each of ``n_envs`` envs."""
    return int(config["ppo"].get("n_steps", 2048)) * int(config["n_envs"])


def learned_steps(num_timesteps: int, per_rollout: int) -> int:
    """The env steps of the whole rollouts PPO has learned from when its counter reads
    ``num_timesteps`` inside a rollout (PPO learns once a rollout is complete)."""
    return max(num_timesteps - 1, 0) // per_rollout * per_rollout


def _unique_dir(root: Path, name: str) -> Path:
    path, k = root / name, 2
    while path.exists():
        path, k = root / f"{name}-{k}", k + 1
    return path


def training_env_options(config: Mapping[str, Any]) -> dict[str, Any]:
    """The env options of the training envs: ``env`` with ``train_episode_seconds`` (s),
    if set, as the episode length (evaluation keeps ``env``'s own)."""
    options = dict(config["env"])
    if config.get("train_episode_seconds") is not None:
        options["episode_seconds"] = config["train_episode_seconds"]
    return options


def _shield_latency(vec_env: Any) -> dict[str, Any]:
    """p50 / p99 / max of the shield's time per physics step in every training env since
    this process started them (µs; ``LatencyHistogram.summary``)."""
    from safe_invariance_env.wrappers.latency import merged

    return merged(vec_env.get_attr("latency")).summary()


def _algorithm(config: Mapping[str, Any]) -> tuple[Any, dict[str, Any]]:
    """The SB3 class of the config's ``algorithm`` and the keywords it adds to ``ppo``'s."""
    from stable_baselines3 import PPO

    if config["algorithm"] == "ppo_lagrangian":
        from safe_invariance_env.controllers.lagrangian import LagrangianPPO

        return LagrangianPPO, dict(config["lagrangian"])
    return PPO, {}


#: The kernels a training env step runs, as (module, kernel) (``compiled_module``).
_ENV_KERNELS = (
    ("safe_invariance_env.envs.panda_kernels", "env_substeps"),
    ("safe_invariance_env.shield.compiled.kernels", "shield_data"),
)


def _compile_before_workers(make_env: Callable[[], Any], n_envs: int) -> None:
    """Compile the env step's kernels in this process, once, if numba has no cache of them:
    the ``n_envs`` env processes then load the cache instead of each compiling them at
    once (three compile lines, and a bar at 0 steps for a minute and a half)."""
    from safe_invariance_env._jit import cache_index
    from safe_invariance_env.shield.backends import compiled_module, use_compiled

    if not use_compiled():
        return
    missing = []
    for name, kernel in _ENV_KERNELS:
        module = compiled_module(name, kernel)
        index = None if module is None else cache_index(getattr(module, kernel))
        if index is not None and not index.exists():
            missing.append(kernel)
    if not missing:
        return
    print(
        f"train.py: compiling the env step and shield kernels once before the {n_envs} env "
        "processes start (about a minute, once per machine; numba caches them)",
        file=sys.stderr,
        flush=True,
    )
    env = make_env()
    try:
        env.step(env.action_space.sample())
    finally:
        env.close()


def _env_factory(config: Mapping[str, Any], rank: int, own_process: bool):
    def make() -> Any:
        from stable_baselines3.common.monitor import Monitor

        from safe_invariance_env.envs.factory import make_env

        if own_process:  # the training process alone decides when to stop (Ctrl-C reaches all)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
        options = training_env_options(config)
        env = make_env(options, config["shield"], config["intervention_penalty"])
        env = Monitor(env)
        env.reset(seed=config["seed"] + 1000 * rank)
        return env

    return make


#: The untrained policy of a run (its weights before the first update), for the evaluation.
INITIAL = "initial"


def save_model(model: Any, folder: Path) -> None:
    """``model.zip`` and, under ``VecNormalize``, ``vecnormalize.pkl`` in ``folder``, each
    written to a temporary file and renamed (the statistics first: a kill in between
    leaves the old model with statistics at least as new)."""
    folder.mkdir(exist_ok=True)
    if model.get_vec_normalize_env() is not None:
        temporary = folder / ".vecnormalize.tmp.pkl"
        model.get_vec_normalize_env().save(str(temporary))
        os.replace(temporary, folder / "vecnormalize.pkl")
    temporary = folder / ".model.tmp.zip"
    model.save(temporary)
    os.replace(temporary, folder / "model.zip")


def train(config: Mapping[str, Any], progress: bool = True) -> tuple[Path, dict[str, Any]]:
    """Train, save and summarise a new run of a checked config; returns (run folder,
    summary). If the run cannot start, its folder is removed again."""
    run = _unique_dir(Path(config["runs_dir"]), str(config["name"]))
    run.mkdir(parents=True)
    try:
        config = {**config, "name": run.name}
        dump(config, run / "config.yaml")
        model, vec_env = _setup(run, config, None, 0)
    except BaseException:
        shutil.rmtree(run, ignore_errors=True)
        raise
    try:
        save_model(model, run / INITIAL)
    except BaseException:
        vec_env.close()
        shutil.rmtree(run, ignore_errors=True)
        raise
    return _learn(run, config, model, vec_env, progress)


def resume(
    run: Path, progress: bool = True, total_timesteps: int | None = None
) -> tuple[Path, dict[str, Any]]:
    """Continue a run folder from its latest model or checkpoint with the run's config
    (``total_timesteps`` replaces its budget) until it finishes; returns (run, summary)."""
    if not run.is_dir():
        raise ConfigError(f"--resume: no such run folder: {run}")
    config = _run_config(run)
    if total_timesteps is not None:
        config["total_timesteps"] = check("total_timesteps", total_timesteps, PositiveInt)
    saved = _intact_model(run, config)
    per_rollout = rollout_steps(config)
    # model.zip holds the learned step count; a checkpoint may be taken inside a rollout
    from_model = saved.path == run / "model.zip"
    start = saved.steps if from_model else learned_steps(saved.steps, per_rollout)
    if start >= config["total_timesteps"]:
        state = "finished at" if saved.finished else "has"
        raise ConfigError(
            f"{run} {state} {start} steps of total_timesteps {config['total_timesteps']}; "
            f"to train on, expected --total-timesteps > {start}"
        )
    seconds = (read_summary(run) or {}).get("train_seconds", 0.0) if from_model else 0.0
    records = read_records(run)
    try:
        model, vec_env = _setup(run, config, saved.path, start)
    except (SafeInvarianceError, KeyboardInterrupt):
        raise
    except Exception as error:
        cause = " ".join(str(error).split())[:200]
        raise ConfigError(
            f"{saved.path}: cannot be loaded ({type(error).__name__}: {cause})"
        ) from None
    write_atomic(run / "config.yaml", dumps(config))  # training continues from here on
    return _learn(run, config, model, vec_env, progress, (records, seconds))


def _run_config(run: Path) -> dict[str, Any]:
    """A run folder's ``config.yaml``, checked as ``--set`` checks (unknown keys refused)."""
    file = run / "config.yaml"
    try:
        return check_config(merge(DEFAULTS, load_yaml(file)))
    except ConfigError as error:
        text = str(error)
        raise ConfigError(text if text.startswith(str(file)) else f"{file}: {text}") from None


def _intact_model(run: Path, config: Mapping[str, Any]) -> SavedModel:
    """The newest model of ``run`` that :func:`damage` finds intact; one line on stderr if
    newer ones are not, :class:`ConfigError` naming every model and its damage if none is."""
    damaged: list[str] = []
    for saved in saved_models(run):
        why = damage(saved, bool(config["vec_normalize"]))
        if why is None:
            if damaged:
                print(
                    f"train.py: {'; '.join(damaged)}; resuming from "
                    f"{saved.path.relative_to(run)} ({saved.steps} steps) instead",
                    file=sys.stderr,
                )
            return saved
        damaged.append(f"{saved.path.relative_to(run)} is damaged ({why})")
    raise ConfigError(f"{run}: no intact model to resume from: {'; '.join(damaged)}")


def _setup(
    run: Path, config: Mapping[str, Any], model_path: Path | None, start: int
) -> tuple[Any, Any]:
    """The env processes (under ``VecNormalize`` when the config asks) and the PPO model:
    new, or loaded from ``model_path`` with its saved statistics and set to ``start``
    learned steps."""
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    from safe_invariance_env.controllers.sb3 import normalization_path

    torch.set_num_threads(1)  # the env processes have the cores; the MLP is small
    n_envs = config["n_envs"]
    factories = [_env_factory(config, rank, n_envs > 1) for rank in range(n_envs)]
    if n_envs > 1:
        _compile_before_workers(factories[0], n_envs)
    vec_env = (
        SubprocVecEnv(factories, start_method="spawn") if n_envs > 1 else DummyVecEnv(factories)
    )
    try:
        vec_env.seed(config["seed"] + start)  # a resumed run does not replay its first episodes
        if config["vec_normalize"]:
            statistics = None if model_path is None else normalization_path(model_path)
            if statistics is not None and statistics.is_file():
                vec_env = VecNormalize.load(str(statistics), vec_env)
            else:  # returns are discounted with PPO's gamma, as rl-zoo3 does
                vec_env = VecNormalize(vec_env, gamma=config["ppo"].get("gamma", 0.99))
        algorithm, extra = _algorithm(config)
        if model_path is None:
            model = algorithm(
                "MlpPolicy",
                vec_env,
                seed=config["seed"],
                device="cpu",
                tensorboard_log=str(run / "tb"),
                verbose=0,
                **config["ppo"],
                **extra,
            )
        else:  # the zip holds the PPO options (and the TensorBoard folder it was saved from)
            model = algorithm.load(model_path, env=vec_env, device="cpu")
            model.tensorboard_log = str(run / "tb")  # a moved or copied run logs in its own
            model.set_random_seed(config["seed"] + start)
            model.num_timesteps = start
    except BaseException:
        vec_env.close()
        raise
    return model, vec_env


def _learn(
    run: Path,
    config: Mapping[str, Any],
    model: Any,
    vec_env: Any,
    progress: bool,
    resumed: tuple[Sequence[Mapping[str, Any]], float] | None = None,
) -> tuple[Path, dict[str, Any]]:
    """Train ``model`` up to the config's total (stopping early on SIGINT/SIGTERM), save it,
    its ``VecNormalize`` statistics and the summary; a finished run is then evaluated, its
    unshielded twin trained if the config asks, and ``curves.png`` drawn. ``resumed``: the
    episode records and the training seconds of the run before it was resumed."""
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback

    from safe_invariance_env.envs.panda_human import PandaHumanConfig

    per_rollout = model.n_steps * model.n_envs  # PPO collects whole rollouts
    steps = -(-config["total_timesteps"] // per_rollout) * per_rollout
    if steps != config["total_timesteps"] and progress:
        print(
            f"total_timesteps {config['total_timesteps']} is not a whole number of rollouts "
            f"(n_steps {model.n_steps} × n_envs {model.n_envs} = {per_rollout}): PPO trains "
            f"{steps} steps"
        )
    previous, previous_seconds = resumed or ([], 0.0)
    tolerance = PandaHumanConfig.from_options(config["env"]).goal_tolerance
    monitor = TrainingMonitor(steps, progress, run / "episodes.jsonl", previous, tolerance)
    monitor.drop_after(model.num_timesteps)  # episodes after a resumed checkpoint did not count
    checkpoints = CheckpointCallback(
        max(config["checkpoint_every"] // config["n_envs"], 1),
        str(run / "checkpoints"),
        "ppo",
        save_vecnormalize=True,
    )
    start = time.perf_counter()
    with stop_on_signals(monitor.request_stop):
        model.learn(
            config["total_timesteps"] - model.num_timesteps,
            callback=CallbackList([monitor, checkpoints]),
            tb_log_name="ppo",
            reset_num_timesteps=resumed is None,  # a resumed run goes on in its tb/ppo_1
        )
        interrupted = monitor.stopped
        if interrupted:
            model.num_timesteps = learned_steps(model.num_timesteps, per_rollout)
            monitor.drop_after(model.num_timesteps)
        save_model(model, run)
        training_safety = monitor.safety(running=not interrupted)
        latency = _shield_latency(vec_env) if config["shield"].get("enabled", True) else None
        vec_env.close()
    tenth = max(len(monitor.records) // 10, 1)
    summary: dict[str, Any] = {
        "run": str(run),
        "interrupted": interrupted,
        "shielded": bool(config["shield"].get("enabled", True)),
        "total_timesteps": int(model.num_timesteps),
        "train_seconds": previous_seconds + time.perf_counter() - start,
        "training_safety": training_safety,
        "training_first_10pct": episode_means(monitor.records[:tenth]),
        "training_last_10pct": episode_means(monitor.records[-tenth:]),
    }
    summary["algorithm"] = config["algorithm"]
    if config["algorithm"] == "ppo_lagrangian":  # where the multiplier ended, and why
        summary["lagrangian"] = {
            "lambda": model.penalty,
            "recent_episode_cost": float(np.mean(model.episode_costs))
            if model.episode_costs
            else None,
            "cost_limit": model.cost_limit,
        }
    if latency is not None:
        summary["shield_latency"] = latency
    if interrupted:
        summary["signal"] = signal.Signals(monitor.stop_signal).name
    write_atomic(run / "summary.json", json.dumps(summary, indent=2))
    if monitor.stop_signal is not None:
        return run, summary
    if config["eval_episodes"]:
        evaluate_start = time.perf_counter()
        summary.update(evaluate_run(run, config, progress))
        summary["eval_seconds"] = time.perf_counter() - evaluate_start
        write_atomic(run / "summary.json", json.dumps(summary, indent=2))
    label = "shielded" if summary["shielded"] else "unshielded"
    curves, evaluations = {label: monitor.records}, {label: evaluation_points(summary)}
    if config["compare_unshielded"] and summary["shielded"]:
        twin = {**config, "name": "unshielded", "runs_dir": str(run), "compare_unshielded": False}
        twin["shield"] = {**config["shield"], "enabled": False}
        twin_run, twin_summary = train(twin, progress)
        summary["unshielded"] = {key: twin_summary[key] for key in COMPARED if key in twin_summary}
        write_atomic(run / "summary.json", json.dumps(summary, indent=2))
        curves["unshielded"] = read_records(twin_run)
        evaluations["unshielded"] = evaluation_points(twin_summary)
    from safe_invariance_env.evaluation.plots import plot_learning_curves

    plot_learning_curves(curves, run / "curves.png", evaluations)
    return run, summary


#: The keys of an unshielded twin's summary copied into its shielded run's (``unshielded``).
COMPARED = (
    "run",
    "interrupted",
    "total_timesteps",
    "train_seconds",
    "training_safety",
    "training_first_10pct",
    "training_last_10pct",
    "eval_episodes",
    "eval_success_rate",
    "eval_return_trained",
    "eval_return_random",
    "eval_violations",
    "eval_violations_without_premise_break",
    "eval_shield_active",
    "eval_initial",
    "eval_deployed_shielded",
)


def evaluation_points(summary: Mapping[str, Any]) -> dict[str, dict[str, float]]:
    """A run's held-out evaluation as ``curves.png`` marks it: success rate and shield
    activity of the untrained policy (``eval_initial``) and of the trained one, on the
    same seeds, in the run's own setting (none if the run was not evaluated)."""
    points: dict[str, dict[str, float]] = {}
    if "eval_initial" in summary:
        initial = summary["eval_initial"]
        points["untrained"] = {
            "success_rate": initial["success_rate"],
            "shield_active": initial["shield_active"],
        }
    if "eval_success_rate" in summary:
        points["trained"] = {
            "success_rate": summary["eval_success_rate"],
            "shield_active": summary["eval_shield_active"],
        }
    return points


def read_records(run: Path) -> list[dict[str, Any]]:
    """The episode records of a run folder's ``episodes.jsonl`` (none if it has none)."""
    log = run / "episodes.jsonl"
    if not log.is_file():
        return []
    lines = log.read_text(errors="replace").splitlines()
    records = []
    for number, line in enumerate(lines, 1):
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            if number == len(lines):  # the line a kill cut short while it was appended
                break
            raise ConfigError(f"{log}: line {number} is not a JSON record") from None
        if not isinstance(record, dict) or not isinstance(record.get("step"), int):
            raise ConfigError(f"{log}: line {number}: expected a record with an integer 'step'")
        records.append(record)
    return records


def _eval_keys(row: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "success_rate": row["success_rate"],
        "return": row["mean_return"],
        "violations": row["violations"] + row["limit_violations"],
        "violations_without_premise_break": row["violations_without_premise_break"],
        "episodes_violated_without_premise_break": row["episodes_violated_without_premise_break"],
        "shield_active": row["mean_shield_active"],
    }


def evaluate_run(run: Path, config: Mapping[str, Any], progress: bool) -> dict[str, Any]:
    """The trained policy and a random one on ``eval_episodes`` held-out seeds (10 000 on;
    training episodes are seeded from ``seed``), in the run's setting: ``eval_*`` keys. The
    run's untrained policy on the same seeds (``eval_initial``: success, return, violations,
    shield activity), which tells what training changed from what the seeds' humans did.
    An unshielded run is also deployed behind the shield (``eval_deployed_shielded``)."""
    from safe_invariance_env.evaluation import evaluate

    shielded = bool(config["shield"].get("enabled", True))
    model = str(run / "model.zip")
    initial = run / INITIAL / "model.zip"
    policies = [model, str(initial), "random"] if initial.is_file() else [model, "random"]
    rows, _ = evaluate(
        policies,
        config["env"],
        {k: v for k, v in config["shield"].items() if k != "enabled"},
        config["eval_episodes"],
        seed=EVAL_SEED,
        settings=(shielded,) if shielded else (False, True),
        workers=min(2, config["n_envs"]),
        trace=False,
        progress=progress,
    )
    by_setting = {(row["policy"], row["shielded"]): row for row in rows}
    trained = _eval_keys(by_setting[(model, shielded)])
    out: dict[str, Any] = {
        "eval_episodes": config["eval_episodes"],
        "eval_seeds": [EVAL_SEED, EVAL_SEED + config["eval_episodes"] - 1],
        "eval_success_rate": trained["success_rate"],
        "eval_return_trained": trained["return"],
        "eval_return_random": by_setting[("random", shielded)]["mean_return"],
        "eval_violations": trained["violations"],
        "eval_violations_without_premise_break": trained["violations_without_premise_break"],
        "eval_episodes_violated_without_premise_break": trained[
            "episodes_violated_without_premise_break"
        ],
        "eval_shield_active": trained["shield_active"],
    }
    if initial.is_file():
        out["eval_initial"] = _eval_keys(by_setting[(str(initial), shielded)])
    if not shielded:
        out["eval_deployed_shielded"] = _eval_keys(by_setting[(model, True)])
    return out


#: The first seed of the evaluation after training.
EVAL_SEED = 10_000
