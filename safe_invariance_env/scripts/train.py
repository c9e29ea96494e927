"""Train SB3 PPO on PandaHuman-v0 behind the invariance shield (or without: ``--no-shield``).

    python train.py                                   # configs/train.yaml's values
    python train.py --config my.yaml --set ppo.learning_rate=1e-4 env.frame_skip=10
    python train.py --no-shield --name ppo_unshielded

Writes ``runs/<name>/``: ``config.yaml`` (the resolved config), ``model.zip``,
``checkpoints/``, ``tb/`` (TensorBoard: ``tensorboard --logdir runs``) and
``summary.json`` (training time, training-time violations per 10⁶ physics steps,
returns of the trained policy vs a random one on the same evaluation episodes).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from tqdm import tqdm

from safe_invariance_env.core.solvers import SolverNotFoundError
from safe_invariance_env.core.validation import InvalidInputError
from safe_invariance_env.scripts.common import GuaranteeCheck
from safe_invariance_env.scripts.config import (
    ConfigError,
    check_env_options,
    check_ppo_options,
    dump,
    load_yaml,
    merge,
    parse_overrides,
)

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
    from safe_invariance_env.scripts.common import make_env

    try:
        make_env(config["env"], config["shield"], config["intervention_penalty"]).close()
    except (ValueError, TypeError, SolverNotFoundError) as error:
        message = error.args[0] if isinstance(error, KeyError) and error.args else error
        raise ConfigError(f"shield: {message}") from None


class TrainingMonitor(BaseCallback):
    """A tqdm bar with the live return and violation counts, TensorBoard scalars
    (``safety/*``) and the training-time safety totals (per physics step, 1 ms)."""

    def __init__(self, total: int, frame_skip: int, progress: bool = True) -> None:
        super().__init__()
        self.total, self.frame_skip, self.progress = total, frame_skip, progress
        self.physics_steps = self.violations = self.limit_violations = self.infeasible = 0
        self.env_steps = 0
        self.shield_active = 0.0
        self.returns: list[float] = []
        self.bar: Any = None
        self.episodes = self.violated_while_feasible = self.infeasible_episodes = 0
        self._checks: list[GuaranteeCheck] = []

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
        if not self._checks:
            self._checks = [GuaranteeCheck() for _ in infos]
        for rank, info in enumerate(infos):
            check = self._checks[rank]
            check.update(info)
            self.physics_steps += self.frame_skip
            self.violations += info["violations"]
            self.limit_violations += info["limit_violations"]
            self.infeasible += info.get("infeasible_steps", 0)
            self.shield_active += info.get("shield_active", 0.0)
            self.env_steps += 1
            if "episode" in info:
                self.returns.append(float(info["episode"]["r"]))
                self.episodes += 1
                self.violated_while_feasible += check.violated_while_feasible
                self.infeasible_episodes += check.infeasible_seen
                self._checks[rank] = GuaranteeCheck()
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
        return {"return": f"{mean:.1f}", "viol": self.violations, "limit": self.limit_violations}

    def safety(self) -> dict[str, float]:
        per = 1e6 / max(self.physics_steps, 1)
        return {
            "physics_steps": self.physics_steps,
            "violations": self.violations,
            "limit_violations": self.limit_violations,
            "violations_per_1e6": per * self.violations,
            "limit_violations_per_1e6": per * self.limit_violations,
            "infeasible_substeps": self.infeasible,
            "episodes": self.episodes,
            "episodes_with_infeasible": self.infeasible_episodes,
            "episodes_violated_while_feasible": self.violated_while_feasible,
            "mean_shield_active": self.shield_active / max(self.env_steps, 1),
        }


def _unique_dir(root: Path, name: str) -> Path:
    path, k = root / name, 2
    while path.exists():
        path, k = root / f"{name}-{k}", k + 1
    return path


def _env_factory(config: Mapping[str, Any], rank: int):
    def make() -> Any:
        from stable_baselines3.common.monitor import Monitor

        from safe_invariance_env.scripts.common import make_env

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

    from safe_invariance_env.envs.panda_human import PandaHumanConfig
    from safe_invariance_env.scripts.evaluate import evaluate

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
    frame_skip = PandaHumanConfig.from_options(config["env"]).frame_skip
    per_rollout = model.n_steps * model.n_envs  # PPO collects whole rollouts
    steps = -(-config["total_timesteps"] // per_rollout) * per_rollout
    monitor = TrainingMonitor(steps, frame_skip, progress)
    checkpoints = CheckpointCallback(
        max(config["checkpoint_every"] // config["n_envs"], 1), str(run / "checkpoints"), "ppo"
    )
    start = time.perf_counter()
    model.learn(
        config["total_timesteps"], callback=CallbackList([monitor, checkpoints]), tb_log_name="ppo"
    )
    train_seconds = time.perf_counter() - start
    model.save(run / "model.zip")
    vec_env.close()
    summary: dict[str, Any] = {
        "run": str(run),
        "shielded": bool(config["shield"].get("enabled", True)),
        "total_timesteps": int(model.num_timesteps),
        "train_seconds": train_seconds,
        "training_safety": monitor.safety(),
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


def summary_line(summary: Mapping[str, Any]) -> str:
    safety = summary["training_safety"]
    text = (
        f"PPO {summary['total_timesteps']} steps "
        f"({'shielded' if summary['shielded'] else 'unshielded'}) in "
        f"{summary['train_seconds'] / 60:.1f} min; training violations per 1e6 physics steps: "
        f"{safety['violations_per_1e6']:.0f} human, {safety['limit_violations_per_1e6']:.0f} limits"
        f" ({safety['episodes_violated_while_feasible']} of {safety['episodes']} episodes violated"
        f" while feasible, {safety['episodes_with_infeasible']} had an infeasible step)"
    )
    if "eval_return_trained" in summary:
        text += (
            f"; eval return over {summary['eval_episodes']} episodes: trained "
            f"{summary['eval_return_trained']:.1f} vs random {summary['eval_return_random']:.1f}"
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
    parser.add_argument("--name", help="run name (folder under runs/)")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--total-timesteps", type=int)
    parser.add_argument("--n-envs", type=int)
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        config = resolve_config(
            args.config,
            args.set,
            name=args.name or ("ppo_unshielded" if args.no_shield else None),
            seed=args.seed,
            total_timesteps=args.total_timesteps,
            n_envs=args.n_envs,
        )
        if args.no_shield:
            config["shield"] = {**config["shield"], "enabled": False}
        run, summary = train(config, progress=not args.quiet)
    except (ConfigError, InvalidInputError, FileNotFoundError) as error:
        print(f"train.py: error: {error}", file=sys.stderr)
        return 2
    print(f"saved model: {run / 'model.zip'}")
    print(summary_line(summary))
    return 0
