"""PPO (Stable-Baselines3) on PandaHuman-v0 behind the invariance shield, as a library.

:func:`resolve_config` checks a config (defaults ← YAML ← overrides) before anything
starts; :func:`train` trains, saves and evaluates one run and writes ``runs/<name>/``:
``config.yaml`` (the resolved config), ``model.zip``, ``checkpoints/``, ``tb/``
(TensorBoard, with ``safety/*`` scalars) and ``summary.json`` (training time, the
training-time safety totals of :class:`SafetyMonitor`, returns of the trained policy vs a
random one on the same evaluation episodes). ``train.py`` is the command line over this.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

from safe_invariance_env.config import (
    ConfigError,
    check_env_options,
    check_ppo_options,
    dump,
    load_yaml,
    merge,
    parse_overrides,
)
from safe_invariance_env.core.solvers import SolverNotFoundError
from safe_invariance_env.envs.safety_monitor import safety_rates

#: The default config; ``configs/train.yaml`` holds the same values (tested).
DEFAULTS: dict[str, Any] = {
    "name": "ppo_shielded",
    "seed": 0,
    "total_timesteps": 80_000,
    "n_envs": 2,
    "shield": {"enabled": True, "solver": "active_set", "mode": "sampled", "margin": 0.001},
    "intervention_penalty": 0.1,
    "checkpoint_every": 20_000,
    "eval_episodes": 4,
    "runs_dir": "runs",
    "env": {},
    "ppo": {
        "learning_rate": 3e-4,
        "n_steps": 1024,
        "batch_size": 256,
        "n_epochs": 10,
        "gamma": 0.98,
        "gae_lambda": 0.95,
        "clip_range": 0.2,
        "ent_coef": 0.0,
        "policy_kwargs": {"net_arch": [128, 128], "log_std_init": -1.0},
    },
}


def resolve_config(
    config_path: Path | None, overrides: Sequence[str], **flags: Any
) -> dict[str, Any]:
    """Defaults ← config file ← ``--set`` overrides ← flags; checked throughout."""
    config = merge(DEFAULTS, load_yaml(config_path)) if config_path else dict(DEFAULTS)
    config = merge(config, parse_overrides(overrides))
    for key, value in flags.items():
        if value is not None:
            config = merge(config, parse_overrides([f"{key}={value}"]))
    for key in ("total_timesteps", "n_envs", "checkpoint_every", "eval_episodes"):
        if not isinstance(config[key], int) or config[key] < (0 if key == "eval_episodes" else 1):
            raise ConfigError(f"{key}: expected a positive integer, got {config[key]!r}")
    if (
        not isinstance(config["intervention_penalty"], int | float)
        or config["intervention_penalty"] < 0
    ):
        raise ConfigError(
            f"intervention_penalty: expected a number >= 0, got {config['intervention_penalty']!r}"
        )
    check_env_options(config["env"])
    check_ppo_options(config["ppo"])
    check_shield_options(config)
    return config


def check_shield_options(config: Mapping[str, Any]) -> None:
    """Build the training env once here, so a bad shield option fails before any run starts."""
    from safe_invariance_env.envs.factory import make_env

    try:
        make_env(config["env"], config["shield"], config["intervention_penalty"]).close()
    except (ValueError, TypeError, SolverNotFoundError) as error:
        message = error.args[0] if isinstance(error, KeyError) and error.args else error
        raise ConfigError(f"shield: {message}") from None


class TrainingMonitor(BaseCallback):
    """A tqdm bar with the live return and violation counts, TensorBoard scalars
    (``safety/*``) and the training-time safety totals (physics steps of 1 ms).

    Reads the :class:`SafetyMonitor` totals of every finished episode
    (``info["safety_episode"]``); :meth:`safety` adds the episodes still running.
    """

    def __init__(self, total: int, progress: bool = True) -> None:
        super().__init__()
        self.total, self.progress = total, progress
        self.finished: list[dict[str, Any]] = []
        self.returns: list[float] = []
        self.bar: Any = None

    def _on_training_start(self) -> None:
        self.bar = tqdm(
            total=self.total,
            desc="training",
            unit="step",
            smoothing=0.05,
            disable=not self.progress,
        )

    def _on_step(self) -> bool:
        infos = self.locals["infos"]
        for info in infos:
            if "safety_episode" in info:
                self.finished.append(info["safety_episode"])
            if "episode" in info:
                self.returns.append(float(info["episode"]["r"]))
        self.bar.update(len(infos))
        if self.n_calls % 50 == 0:
            self.bar.set_postfix(self.postfix(), refresh=False)
        return True

    def _on_rollout_end(self) -> None:
        for key, value in self.safety().items():
            self.logger.record(f"safety/{key}", value)

    def _on_training_end(self) -> None:
        self.bar.set_postfix(self.postfix())
        self.bar.close()

    def postfix(self) -> dict[str, Any]:
        mean = np.mean(self.returns[-20:]) if self.returns else float("nan")
        violations = sum(e["violations"] for e in self.finished)
        limits = sum(e["limit_violations"] for e in self.finished)
        return {"return": f"{mean:.1f}", "viol": violations, "limit": limits}

    def safety(self) -> dict[str, float]:
        """Totals over every episode so far, the ones still running included."""
        running = [
            totals.as_dict()
            for totals in self.training_env.get_attr("episode_totals")
            if totals.env_steps
        ]
        return safety_rates([*self.finished, *running])


def _unique_dir(root: Path, name: str) -> Path:
    path, k = root / name, 2
    while path.exists():
        path, k = root / f"{name}-{k}", k + 1
    return path


def _env_factory(config: Mapping[str, Any], rank: int):
    def make() -> Any:
        from stable_baselines3.common.monitor import Monitor

        from safe_invariance_env.envs.factory import make_env

        env = make_env(config["env"], config["shield"], config["intervention_penalty"])
        env = Monitor(env)
        env.reset(seed=config["seed"] + 1000 * rank)
        return env

    return make


def train(config: Mapping[str, Any], progress: bool = True) -> tuple[Path, dict[str, Any]]:
    """Train, save and summarise one run; returns (run folder, summary)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from safe_invariance_env.evaluation import evaluate

    run = _unique_dir(Path(config["runs_dir"]), str(config["name"]))
    run.mkdir(parents=True)
    config = {**config, "name": run.name}
    dump(config, run / "config.yaml")
    torch.set_num_threads(1)  # the env processes have the cores; the MLP is small
    factories = [_env_factory(config, rank) for rank in range(config["n_envs"])]
    vec_env = (
        SubprocVecEnv(factories, start_method="spawn")
        if config["n_envs"] > 1
        else DummyVecEnv(factories)
    )
    vec_env.seed(config["seed"])
    model = PPO(
        "MlpPolicy",
        vec_env,
        seed=config["seed"],
        device="cpu",
        tensorboard_log=str(run / "tb"),
        verbose=0,
        **config["ppo"],
    )
    per_rollout = model.n_steps * model.n_envs  # PPO collects whole rollouts
    steps = -(-config["total_timesteps"] // per_rollout) * per_rollout
    monitor = TrainingMonitor(steps, progress)
    checkpoints = CheckpointCallback(
        max(config["checkpoint_every"] // config["n_envs"], 1), str(run / "checkpoints"), "ppo"
    )
    start = time.perf_counter()
    model.learn(
        config["total_timesteps"], callback=CallbackList([monitor, checkpoints]), tb_log_name="ppo"
    )
    train_seconds = time.perf_counter() - start
    model.save(run / "model.zip")
    training_safety = monitor.safety()
    vec_env.close()
    summary: dict[str, Any] = {
        "run": str(run),
        "shielded": bool(config["shield"].get("enabled", True)),
        "total_timesteps": int(model.num_timesteps),
        "train_seconds": train_seconds,
        "training_safety": training_safety,
        "training_return_last_20": (
            float(np.mean(monitor.returns[-20:])) if monitor.returns else None
        ),
        "training_return_first_20": (
            float(np.mean(monitor.returns[:20])) if monitor.returns else None
        ),
    }
    if config["eval_episodes"]:
        shield = config["shield"]
        rows, _ = evaluate(
            [str(run / "model.zip"), "random"],
            config["env"],
            {k: v for k, v in shield.items() if k != "enabled"},
            config["eval_episodes"],
            seed=10_000,
            settings=(bool(shield.get("enabled", True)),),
            workers=min(2, config["n_envs"]),
            trace=False,
            progress=progress,
        )
        summary["eval_return_trained"] = rows[0]["mean_return"]
        summary["eval_return_random"] = rows[1]["mean_return"]
        summary["eval_episodes"] = config["eval_episodes"]
    (run / "summary.json").write_text(json.dumps(summary, indent=2))
    return run, summary
