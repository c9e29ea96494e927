"""Policies × {shielded, unshielded} on paired seeds: episodes, result rows, a table.

Every (policy, shielded) pair runs the same episode seeds, in spawned worker processes.
The safety counts come from :class:`~safe_invariance_env.wrappers.safety_monitor.SafetyMonitor`
(physics steps of 1 ms; see its docstring for what a violation is and for the number the
guarantee says is 0). An episode is a success when the end effector ends within
``goal_tolerance`` of its target (the goal, or ``p_des``); the tracking error is the mean
distance to it over the episode's env steps.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from safe_invariance_env.core.validation import InvalidInputError
from safe_invariance_env.evaluation.separation import SeparationTally, separation_probe
from safe_invariance_env.execution import Backend, run_jobs
from safe_invariance_env.type_aliases import FloatArray
from safe_invariance_env.wrappers.latency import LatencyHistogram, merged
from safe_invariance_env.wrappers.safety_monitor import safety_rates

#: PandaHuman's physics step (s).
PHYSICS_STEP = 1e-3
#: Keys of each result row (:func:`summarize`), in table and JSON order.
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
    "episodes_violated_without_premise_break",
    "violations_without_premise_break",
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
    """One episode: its safety totals (``SafetyTotals.as_dict()``), return, tracking and,
    when traced, a per-env-step trace (times in s, distances in m)."""

    safety: dict[str, Any] = field(default_factory=dict)
    episode_return: float = 0.0
    tracking_error: float = 0.0
    success: bool = False
    clearance: list[float] = field(default_factory=list)
    trace: dict[str, list[float]] = field(default_factory=dict)
    separation: SeparationTally | None = None  # the ISO/TS 15066 view, when probed
    latency: LatencyHistogram | None = None  # the shield's time per physics step, if shielded


@dataclass(frozen=True)
class Job:
    """Episodes of one policy in one setting; picklable, runs in a worker process."""

    policy: str
    shielded: bool
    env_options: Mapping[str, Any]
    shield_options: Mapping[str, Any]
    seeds: tuple[int, ...]
    trace: bool = False
    p_des: tuple[float, ...] | None = None  # the impedance controller's target point, m
    separation_every: int = 0  # env steps between ISO/TS 15066 probes (0: none)


def controller_for(job: Job, env: Any) -> Any:
    """The job's nominal controller (the impedance controller holds ``p_des`` if given)."""
    from safe_invariance_env.controllers import ImpedanceController, make_controller

    if job.policy == "impedance" and job.p_des is not None:
        return ImpedanceController(p_des=job.p_des)
    return make_controller(job.policy, env)


def env_options_for(policy: str, env_options: Mapping[str, Any]) -> dict[str, Any]:
    """The env options a policy runs with: a named controller's torque action and its
    own control rate if it has one (a trained model runs with the options it was trained
    with)."""
    from safe_invariance_env.controllers import CONTROLLERS

    options = dict(env_options)
    kind = CONTROLLERS.get(policy)
    if kind is not None:
        options["action"] = "torque"  # the named controllers compute torques
        if kind.frame_skip is not None:
            options["frame_skip"] = kind.frame_skip
    return options


def describe_job(job: Job) -> str:
    """The job's seeds and settings, as a failure report names them."""
    seeds = f"{job.seeds[0]}…{job.seeds[-1]}" if len(job.seeds) > 1 else f"{job.seeds[0]}"
    return (
        f"policy {job.policy}, shield {'on' if job.shielded else 'off'}, seeds {seeds}, "
        f"env options {dict(job.env_options)}, shield options {dict(job.shield_options)}"
    )


def run_job(job: Job) -> list[Episode]:
    """Run the job's episodes (in whatever process calls it)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    from safe_invariance_env.envs.factory import find_wrapper, make_env
    from safe_invariance_env.envs.panda_human import PandaHumanEnv
    from safe_invariance_env.wrappers.invariance_shield import InvarianceShield

    torch.set_num_threads(1)
    env = make_env(job.env_options, {**job.shield_options, "enabled": job.shielded})
    controller = controller_for(job, env)
    base = env.unwrapped
    assert isinstance(base, PandaHumanEnv)
    shield = find_wrapper(env, InvarianceShield)
    human_rows = (
        None
        if shield is None
        else np.array([label.startswith("sphere") for label in shield.shield.constraints.labels])
    )
    episodes = []
    for index, seed in enumerate(job.seeds):
        controller.reset(seed)
        obs, _ = env.reset(seed=seed)
        if shield is not None:
            shield.latency.clear()
        episode = Episode()
        tracing = job.trace and index == 0
        distances: list[float] = []
        done = False
        probe = _SeparationProbe(base) if job.separation_every > 0 else None
        steps = 0
        while not done:
            obs, reward, terminated, truncated, info = env.step(controller(obs))
            done = terminated or truncated
            steps += 1
            if probe is not None and steps % job.separation_every == 0:
                probe(base)
            episode.episode_return += float(reward)
            episode.clearance.append(info["min_distance"])
            distance = (
                float(np.linalg.norm(obs[14:17] - np.asarray(job.p_des)))
                if job.p_des is not None
                else info["goal_distance"]
            )
            distances.append(distance)
            if tracing:
                _trace(episode.trace, obs, info, distance, shield, human_rows)
        episode.safety = info["safety_episode"]
        episode.tracking_error = float(np.mean(distances))
        episode.success = bool(distances[-1] < base.config.goal_tolerance)
        episode.separation = None if probe is None else probe.tally
        episode.latency = None if shield is None else shield.latency.copy()
        episodes.append(episode)
    env.close()
    return episodes


class _SeparationProbe:
    """The ISO/TS 15066 probe of an episode (:mod:`~.separation`): every protected point
    against the human's true spheres, braking from the state after an env step."""

    def __init__(self, base: Any) -> None:
        self.robot = base.robot_model()
        self.points = tuple(base.config.protected_points)
        self.radii = np.asarray(base.config.human.radii, dtype=float)
        self.tally = SeparationTally(self.points)
        self.scratch = mujoco.MjData(base.model)

    def __call__(self, base: Any) -> None:
        centres, velocities, _ = base.human_state(float(base.data.time))
        separation, required, stop = separation_probe(
            self.robot, base.data, self.points, centres, velocities, self.radii,
            base.limits.torque, self.scratch,
        )  # fmt: skip
        self.tally.add(separation, required, stop)


def _trace(
    trace: dict[str, list[float]],
    obs: np.ndarray,
    info: Mapping[str, Any],
    distance: float,
    shield: Any,
    human_rows: np.ndarray | None,
) -> None:
    from safe_invariance_env.controllers.nominal import human_offsets

    offsets = human_offsets(obs).astype(float)
    nearest = offsets[np.argmin(np.linalg.norm(offsets, axis=1))]  # centre − p
    toward = nearest / max(float(np.linalg.norm(nearest)), 1e-9)
    phi = np.nan
    if (
        shield is not None
        and shield.last_step is not None
        and human_rows is not None  # None exactly when shield is
        and human_rows.any()
    ):
        phi = float(shield.last_step.phi[human_rows].max())
    for key, value in (
        ("time", info["time"]),
        ("clearance", info["min_distance"]),
        ("deviation", distance),
        ("phi", phi),
        ("force_toward", float(np.asarray(info["push_force"]) @ toward)),
    ):
        trace.setdefault(key, []).append(float(value))


def shield_latency(episodes: Sequence[Episode]) -> dict[str, Any] | None:
    """p50 / p99 / max of the shield's time per physics step over ``episodes``, µs
    (:meth:`LatencyHistogram.summary`); None if none was shielded. Wall-clock: it differs
    between runs, and is kept apart from the result rows."""
    histograms = [e.latency for e in episodes if e.latency is not None]
    return merged(histograms).summary() if histograms else None


def summarize(policy: str, shielded: bool, frame_skip: int, episodes: Sequence[Episode]) -> dict:
    """One result row (keys :data:`RESULT_KEYS`)."""
    safety = safety_rates([e.safety for e in episodes])
    row = {
        "policy": policy,
        "shielded": shielded,
        "control_hz": round(1000.0 / frame_skip, 1),
        "steps": sum(e.safety["env_steps"] for e in episodes),
        **safety,
        "violations_per_1e6": safety["violations_per_1e6"] + safety["limit_violations_per_1e6"],
        "success_rate": float(np.mean([e.success for e in episodes])),
        "mean_return": float(np.mean([e.episode_return for e in episodes])),
        "mean_tracking_error": float(np.mean([e.tracking_error for e in episodes])),
    }
    result = {key: row[key] for key in RESULT_KEYS}
    tallies = [e.separation for e in episodes if e.separation is not None]
    if tallies:
        total = SeparationTally(tallies[0].points)
        for tally in tallies:
            total.merge(tally)
        result["iso_15066"] = total.as_dict()
    return result


def evaluate(
    policies: Sequence[str],
    env_options: Mapping[str, Any],
    shield_options: Mapping[str, Any],
    episodes: int,
    seed: int = 0,
    settings: Sequence[bool] = (True, False),
    workers: int = 2,
    trace: bool = True,
    p_des: Sequence[float] | FloatArray | None = None,
    progress: bool = True,
    backend: str = "local",
    address: str | None = None,
    separation_period: float = 0.0,
) -> tuple[list[dict], dict[tuple[str, bool], list[Episode]]]:
    """Result rows and the episodes of every (policy, shielded) pair.

    Episodes are split into ``workers`` chunks per pair, run as jobs on ``backend``
    (:mod:`~safe_invariance_env.execution`: ``local`` processes, 1 worker: run here, or
    ``ray`` tasks, ``address``: an existing cluster); every backend gives the same results.
    ``separation_period`` > 0 (s) adds each row's ISO/TS 15066 view (``"iso_15066"``,
    :mod:`~safe_invariance_env.evaluation.separation`), probed about that often.
    Local processes are spawned, so a script calling this with ``workers > 1`` needs the
    usual ``if __name__ == "__main__":`` guard.
    """
    if episodes < 1:
        raise InvalidInputError(f"episodes: expected >= 1, got {episodes}")
    where = Backend(backend, workers, address)
    chunk = max(1, math.ceil(episodes / workers))
    seeds = [seed + k for k in range(episodes)]
    jobs = []
    if not (np.isfinite(separation_period) and separation_period >= 0.0):
        raise InvalidInputError(
            f"separation_period: expected a time >= 0 s, got {separation_period!r}"
        )
    for policy in policies:
        options = env_options_for(policy, env_options)
        env_step = int(options.get("frame_skip", 20)) * PHYSICS_STEP
        every = max(1, round(separation_period / env_step)) if separation_period > 0 else 0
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
                        separation_every=every,
                    )
                )
    results = run_jobs(run_job, jobs, where, describe_job, progress, "evaluation jobs")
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


@dataclass(frozen=True)
class Column:
    """A column of :func:`markdown_table`: title, the row's value, its format, its meaning."""

    title: str
    value: Callable[[Mapping[str, Any]], Any]
    fmt: str
    meaning: str


def _key(name: str) -> Callable[[Mapping[str, Any]], Any]:
    return lambda row: row[name]


#: Every column (``evaluate.py --wide``); counts are physics steps of 1 ms.
COLUMNS = (
    Column("policy", _key("policy"), "{}", "the nominal policy"),
    Column("shield", lambda row: "on" if row["shielded"] else "off", "{}", "shield on or off"),
    Column("Hz", _key("control_hz"), "{:g}", "the policy's control rate"),
    Column("eps", _key("episodes"), "{}", "episodes (the same seeds in every row)"),
    Column("physics steps", _key("physics_steps"), "{}", "physics steps of 1 ms, all episodes"),
    Column(
        "violations",
        lambda row: row["violations"] + row["limit_violations"],
        "{}",
        "human viol. + limit viol. (the env's true constraints, without the shield's margins)",
    ),
    Column("human viol.", _key("violations"), "{}", "physics steps inside a human sphere"),
    Column(
        "limit viol.",
        _key("limit_violations"),
        "{}",
        "physics steps beyond a joint position/speed limit or below the table",
    ),
    Column("viol./1e6", _key("violations_per_1e6"), "{:.0f}", "violations per 1e6 physics steps"),
    Column(
        "viol. w/o break",
        _key("violations_without_premise_break"),
        "{}",
        "violations with no earlier premise break in their episode (info['premise_broken']"
        " names each break); the guarantee says 0",
    ),
    Column("eps w/ viol.", _key("episodes_with_violation"), "{}", "episodes with a violation"),
    Column(
        "eps viol. w/o break",
        _key("episodes_violated_without_premise_break"),
        "{}",
        "episodes with a violation before any premise break; the guarantee says 0",
    ),
    Column(
        "min clear. m",
        _key("min_clearance"),
        "{:+.3f}",
        "smallest distance of a protected robot point to a human sphere (< 0: inside)",
    ),
    Column(
        "shield active",
        _key("mean_shield_active"),
        "{:.2f}",
        "fraction of physics steps the shield corrected",
    ),
    Column(
        "infeasible steps",
        _key("infeasible_substeps"),
        "{}",
        "physics steps whose torque problem had no solution (Assumption 6 broken)",
    ),
    Column("eps infeasible", _key("episodes_with_infeasible"), "{}", "episodes with such a step"),
    Column(
        "success",
        _key("success_rate"),
        "{:.2f}",
        "fraction of episodes ending within goal_tolerance of the target",
    ),
    Column(
        "return",
        _key("mean_return"),
        "{:.1f}",
        "mean episode return (1 kHz policies sum 20x more rewards than 50 Hz ones)",
    ),
    Column(
        "track. err. m",
        _key("mean_tracking_error"),
        "{:.3f}",
        "mean distance of the end effector to its target",
    ),
)
#: The default columns of ``evaluate.py`` (≤ 100 characters wide for the default policies).
COMPACT_COLUMNS = tuple(
    c
    for c in COLUMNS
    if c.title
    in ("policy", "shield", "violations", "viol. w/o break", "min clear. m", "success", "return")
)


def markdown_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[Column] = COLUMNS) -> str:
    """The result rows as a Markdown table (also readable in a terminal)."""
    header = [column.title for column in columns]
    body = [[column.fmt.format(column.value(row)) for column in columns] for row in rows]
    widths = [max(len(h), *(len(r[i]) for r in body)) for i, h in enumerate(header)]
    lines = [
        "| " + " | ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)) + " |",
        "|" + "|".join("-" * (w + 2) for w in widths) + "|",
    ]
    lines += [
        "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) + " |" for r in body
    ]
    return "\n".join(lines)


def column_help(columns: Sequence[Column] = COLUMNS, width: int = 88) -> str:
    """Each column's title and meaning, wrapped to ``width`` characters."""
    import textwrap

    indent = 4 + max(len(column.title) for column in columns)
    return "\n".join(
        textwrap.fill(
            column.meaning,
            width,
            initial_indent=f"  {column.title.ljust(indent - 4)}  ",
            subsequent_indent=" " * indent,
        )
        for column in columns
    )
