"""Evaluate policies shielded vs unshielded on PandaHuman-v0: table, JSON, plots, video.

    python evaluate.py --policy impedance random adversarial --run runs/ppo_shielded
    python evaluate.py --preset paper-experiment

Every (policy, shielded) pair runs the same episode seeds, in parallel processes. Counts
are per physics step (1 ms): ``violations`` counts steps with a protected robot point
inside a human sphere, ``limit_violations`` steps beyond a joint position/speed limit or
below the table (the env's true constraints, without the shield's margins).
``episodes_violated_while_feasible`` counts episodes with a violation before the shield's
first infeasible sub-step: the guarantee says 0 (see ``GuaranteeCheck``). An episode is a
success when the end effector ends within ``goal_tolerance`` of its target (the goal, or
p_des in the preset); the tracking error is the mean distance to it over the episode.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from safe_invariance_env.core.solvers import SolverNotFoundError
from safe_invariance_env.core.validation import InvalidInputError
from safe_invariance_env.scripts.config import ConfigError, check_env_options, load_yaml

#: Keys of each result row in the JSON (``results``) and the Markdown table.
RESULT_KEYS = (
    "policy",
    "shielded",
    "control_hz",
    "episodes",
    "steps",
    "physics_steps",
    "violations",
    "limit_violations",
    "violations_per_1e6",
    "episodes_with_violation",
    "episodes_violated_while_feasible",
    "episodes_with_infeasible",
    "min_clearance",
    "mean_shield_active",
    "infeasible_substeps",
    "success_rate",
    "mean_return",
    "mean_tracking_error",
)


@dataclass
class Episode:
    """One episode's totals, and its per-env-step trace (times in s, distances in m)."""

    steps: int = 0
    physics_steps: int = 0
    violations: int = 0
    limit_violations: int = 0
    infeasible: int = 0
    shield_active: float = 0.0
    episode_return: float = 0.0
    tracking_error: float = 0.0
    success: bool = False
    violated_while_feasible: bool = False
    clearance: list[float] = field(default_factory=list)
    trace: dict[str, list[float]] = field(default_factory=dict)


@dataclass(frozen=True)
class Job:
    """Episodes of one policy in one setting; picklable, runs in a worker process."""

    policy: str
    shielded: bool
    env_options: Mapping[str, Any]
    shield_options: Mapping[str, Any]
    seeds: tuple[int, ...]
    trace: bool = False
    p_des: tuple[float, float, float] | None = None


def _sphere_rows(env: Any) -> np.ndarray | None:
    shield = _find_shield(env)
    if shield is None:
        return None
    return np.array([label.startswith("sphere") for label in shield.shield.constraints.labels])


def _find_shield(env: Any) -> Any:
    from safe_invariance_env.envs.invariance_shield import InvarianceShield

    while env is not None:
        if isinstance(env, InvarianceShield):
            return env
        env = getattr(env, "env", None)
    return None


def controller_for(job: Job, env: Any) -> Any:
    from safe_invariance_env.agents import ImpedanceController, make_controller

    if job.policy == "impedance" and job.p_des is not None:
        return ImpedanceController(p_des=job.p_des)
    return make_controller(job.policy, env)


def env_options_for(policy: str, env_options: Mapping[str, Any]) -> dict[str, Any]:
    """The env options a policy runs with: its own control rate if it has one."""
    from safe_invariance_env.agents import CONTROLLERS

    options = dict(env_options)
    kind = CONTROLLERS.get(policy)
    if kind is not None and kind.frame_skip is not None:
        options["frame_skip"] = kind.frame_skip
    return options


def run_job(job: Job) -> list[Episode]:
    """Run the job's episodes (in whatever process calls it)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    from safe_invariance_env.scripts.common import GuaranteeCheck, make_env

    torch.set_num_threads(1)
    shield = {**job.shield_options, "enabled": job.shielded}
    env = make_env(job.env_options, shield)
    controller = controller_for(job, env)
    base = env.unwrapped
    sphere_rows = _sphere_rows(env)
    shield_wrapper = _find_shield(env)
    episodes = []
    for index, seed in enumerate(job.seeds):
        controller.reset(seed)
        obs, _ = env.reset(seed=seed)
        episode = Episode()
        guarantee = GuaranteeCheck()
        tracing = job.trace and index == 0
        distances: list[float] = []
        done = False
        while not done:
            obs, reward, terminated, truncated, info = env.step(controller(obs))
            done = terminated or truncated
            guarantee.update(info)
            episode.steps += 1
            episode.physics_steps += base.frame_skip
            episode.violations += info["violations"]
            episode.limit_violations += info["limit_violations"]
            episode.infeasible += info.get("infeasible_steps", 0)
            episode.shield_active += info.get("shield_active", 0.0)
            episode.episode_return += reward
            episode.clearance.append(info["min_distance"])
            distance = (
                float(np.linalg.norm(obs[14:17] - np.asarray(job.p_des)))
                if job.p_des is not None
                else info["goal_distance"]
            )
            distances.append(distance)
            if tracing:
                _trace(episode.trace, obs, info, distance, shield_wrapper, sphere_rows)
        episode.shield_active /= episode.steps
        episode.tracking_error = float(np.mean(distances))
        episode.success = bool(distances[-1] < base.config.goal_tolerance)
        episode.violated_while_feasible = guarantee.violated_while_feasible
        episodes.append(episode)
    env.close()
    return episodes


def _trace(
    trace: dict[str, list[float]],
    obs: np.ndarray,
    info: Mapping[str, Any],
    distance: float,
    shield: Any,
    sphere_rows: np.ndarray | None,
) -> None:
    from safe_invariance_env.agents.controllers import human_offsets

    offsets = human_offsets(obs).astype(float)
    nearest = offsets[np.argmin(np.linalg.norm(offsets, axis=1))]  # centre − p
    toward = nearest / max(float(np.linalg.norm(nearest)), 1e-9)
    phi = np.nan
    if shield is not None and shield.last_step is not None and sphere_rows is not None:
        phi = float(shield.last_step.phi[sphere_rows].max())
    for key, value in (
        ("time", info["time"]),
        ("clearance", info["min_distance"]),
        ("deviation", distance),
        ("phi", phi),
        ("force_toward", float(np.asarray(info["push_force"]) @ toward)),
    ):
        trace.setdefault(key, []).append(float(value))


def summarize(policy: str, shielded: bool, frame_skip: int, episodes: Sequence[Episode]) -> dict:
    """One result row (keys :data:`RESULT_KEYS`)."""
    physics = sum(e.physics_steps for e in episodes)
    violations = sum(e.violations for e in episodes)
    limits = sum(e.limit_violations for e in episodes)
    return {
        "policy": policy,
        "shielded": shielded,
        "control_hz": round(1000.0 / frame_skip, 1),
        "episodes": len(episodes),
        "steps": sum(e.steps for e in episodes),
        "physics_steps": physics,
        "violations": violations,
        "limit_violations": limits,
        "violations_per_1e6": 1e6 * (violations + limits) / physics,
        "episodes_with_violation": sum(e.violations + e.limit_violations > 0 for e in episodes),
        "episodes_violated_while_feasible": sum(e.violated_while_feasible for e in episodes),
        "episodes_with_infeasible": sum(e.infeasible > 0 for e in episodes),
        "min_clearance": min(min(e.clearance) for e in episodes),
        "mean_shield_active": float(np.mean([e.shield_active for e in episodes])),
        "infeasible_substeps": sum(e.infeasible for e in episodes),
        "success_rate": float(np.mean([e.success for e in episodes])),
        "mean_return": float(np.mean([e.episode_return for e in episodes])),
        "mean_tracking_error": float(np.mean([e.tracking_error for e in episodes])),
    }


def evaluate(
    policies: Sequence[str],
    env_options: Mapping[str, Any],
    shield_options: Mapping[str, Any],
    episodes: int,
    seed: int = 0,
    settings: Sequence[bool] = (True, False),
    workers: int = 2,
    trace: bool = True,
    p_des: Sequence[float] | None = None,
    progress: bool = True,
) -> tuple[list[dict], dict[tuple[str, bool], list[Episode]]]:
    """Result rows and the episodes of every (policy, shielded) pair.

    Episodes are split into chunks over ``workers`` processes (1: run here, no pool). The
    processes are spawned, so a script calling this with ``workers > 1`` needs the usual
    ``if __name__ == "__main__":`` guard.
    """
    from tqdm import tqdm

    if episodes < 1:
        raise InvalidInputError(f"episodes: expected >= 1, got {episodes}")
    chunk = max(1, math.ceil(episodes / 2)) if workers > 1 else episodes
    seeds = [seed + k for k in range(episodes)]
    jobs = []
    for policy in policies:
        options = env_options_for(policy, env_options)
        for shielded in settings:
            for start in range(0, episodes, chunk):
                jobs.append(
                    Job(
                        policy,
                        shielded,
                        options,
                        shield_options,
                        tuple(seeds[start : start + chunk]),
                        trace=trace and start == 0,
                        p_des=None if p_des is None else tuple(map(float, p_des)),
                    )
                )
    bar = tqdm(total=len(jobs), desc="evaluating", unit="job", disable=not progress)
    results: list[list[Episode]] = []
    if workers <= 1:
        for job in jobs:
            results.append(run_job(job))
            bar.update()
    else:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
            for done in pool.map(run_job, jobs):
                results.append(done)
                bar.update()
    bar.close()
    grouped: dict[tuple[str, bool], list[Episode]] = {}
    for job, done in zip(jobs, results, strict=True):
        grouped.setdefault((job.policy, job.shielded), []).extend(done)
    rows = [
        summarize(
            policy, shielded, env_options_for(policy, env_options).get("frame_skip", 20), runs
        )
        for (policy, shielded), runs in grouped.items()
    ]
    return rows, grouped


# -- output ---------------------------------------------------------------------------------

_COLUMNS = (
    ("policy", "policy", "{}"),
    ("shielded", "shield", "{}"),
    ("control_hz", "Hz", "{:g}"),
    ("episodes", "eps", "{}"),
    ("physics_steps", "physics steps", "{}"),
    ("violations", "human viol.", "{}"),
    ("limit_violations", "limit viol.", "{}"),
    ("violations_per_1e6", "viol./1e6", "{:.0f}"),
    ("episodes_with_violation", "eps w/ viol.", "{}"),
    ("episodes_violated_while_feasible", "viol. while feasible", "{}"),
    ("min_clearance", "min clear. m", "{:+.3f}"),
    ("mean_shield_active", "shield active", "{:.2f}"),
    ("infeasible_substeps", "infeasible steps", "{}"),
    ("episodes_with_infeasible", "eps infeasible", "{}"),
    ("success_rate", "success", "{:.2f}"),
    ("mean_return", "return", "{:.1f}"),
    ("mean_tracking_error", "track. err. m", "{:.3f}"),
)


def markdown_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The result rows as a Markdown table (also readable in a terminal)."""
    header = [title for _, title, _ in _COLUMNS]
    body = [
        [
            ("on" if row[key] else "off") if key == "shielded" else fmt.format(row[key])
            for key, _, fmt in _COLUMNS
        ]
        for row in rows
    ]
    widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(header)]
    lines = [
        "| " + " | ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)) + " |",
        "|" + "|".join("-" * (w + 2) for w in widths) + "|",
    ]
    lines += [
        "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) + " |" for r in body
    ]
    return "\n".join(lines)


def plot_episode(grouped: Mapping[tuple[str, bool], list[Episode]], policy: str, path: Path):
    """Clearance, Φ of the human rows and deviation over time, shielded vs unshielded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for shielded, style in ((True, "-"), (False, "--")):
        trace = grouped.get((policy, shielded), [Episode()])[0].trace
        if not trace:
            continue
        label = "shielded" if shielded else "unshielded"
        t = trace["time"]
        axes[0].plot(t, trace["clearance"], style, label=label)
        if shielded:
            axes[1].plot(t, trace["phi"], style, label=label)
        axes[2].plot(t, trace["deviation"], style, label=label)
    axes[0].axhline(0.0, color="k", lw=0.8)
    axes[0].set_ylabel("clearance to human (m)")
    axes[1].axhline(0.0, color="k", lw=0.8)
    axes[1].set_ylabel("Φ (human rows)")
    axes[2].set_ylabel("distance to target (m)")
    axes[2].set_xlabel("time (s)")
    axes[0].legend()
    axes[0].set_title(f"{policy}: one episode")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def plot_clearance_histograms(grouped: Mapping[tuple[str, bool], list[Episode]], path: Path):
    """Per-step clearance histograms, shielded vs unshielded, one panel per policy."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    policies = list(dict.fromkeys(policy for policy, _ in grouped))
    figure, axes = plt.subplots(1, len(policies), figsize=(4 * len(policies), 3.2), squeeze=False)
    for axis, policy in zip(axes[0], policies, strict=True):
        values = {
            shielded: np.concatenate([e.clearance for e in grouped[(policy, shielded)]])
            for shielded in (True, False)
            if grouped.get((policy, shielded))
        }
        bins = np.histogram_bin_edges(np.concatenate(list(values.values())), bins=60)
        for shielded, clearance in values.items():
            label = "shielded" if shielded else "unshielded"
            axis.hist(clearance, bins=bins, alpha=0.6, label=label)
        axis.set_yscale("log")
        axis.axvline(0.0, color="k", lw=0.8)
        axis.set_title(policy)
        axis.set_xlabel("clearance per env step (m)")
    axes[0][0].set_ylabel("env steps")
    axes[0][0].legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def write_video(job: Job, path: Path, fps: int = 25) -> None:
    """Render one episode of ``job`` to a GIF (Pillow) or MP4 (imageio's ffmpeg)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from safe_invariance_env.scripts.common import make_env

    env = make_env(
        job.env_options, {**job.shield_options, "enabled": job.shielded}, 0.0, "rgb_array"
    )
    controller = controller_for(job, env)
    base = env.unwrapped
    every = max(1, round(1.0 / (fps * base.dt)))
    obs, _ = env.reset(seed=job.seeds[0])
    frames, step, done = [env.render()], 0, False
    while not done:
        obs, _, terminated, truncated, _ = env.step(controller(obs))
        done = terminated or truncated
        step += 1
        if step % every == 0:
            frames.append(env.render())
    env.close()
    if path.suffix.lower() == ".gif":
        from PIL import Image

        images = [Image.fromarray(frame) for frame in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=1000 // fps, loop=0)
    else:
        try:
            import imageio.v3 as iio

            iio.imwrite(path, np.stack(frames), fps=fps)
        except Exception as error:  # the plugin, not our data, failed
            reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error)
            raise InvalidInputError(
                f"--video {path}: cannot write {path.suffix} here ({reason}); use a .gif path"
            ) from None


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

            return run_preset(args)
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
    from safe_invariance_env.scripts.common import make_env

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
