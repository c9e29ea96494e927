"""The long Remark 6 study: shielded physics steps until a target, on any execution backend.

Whole 10 s episodes (500 env steps of 20 physics steps) in the hardest scenario (the human
always heading between hand and goal, a push per second), the nominal controller of
episode ``seed`` being ``STUDY_CONTROLLERS[seed % 6]``; each episode counts up to its first
premise break (:class:`~safe_invariance_env.wrappers.safety_monitor.SafetyTotals`). The study
runs episodes 0, 1, 2, … in whole rounds of the 6 controllers until the counted physics
steps reach the target. Every episode depends only on its seed, so the episodes are cut
into jobs (:func:`run_study_jobs`) that any backend of :mod:`~safe_invariance_env.execution`
runs; the report is the same on every backend.
"""

from __future__ import annotations

import math
import os
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from safe_invariance_env.envs.panda_human import PandaHumanConfig, PandaHumanEnv
from safe_invariance_env.errors import ConfigError
from safe_invariance_env.execution import Backend, run_jobs
from safe_invariance_env.robots.panda import PANDA_EE_SITE, PANDA_HOME

#: The study's PandaHuman-v0 options: a conflict in every episode, a push per second.
STUDY_SCENARIO: dict[str, Any] = {"conflict_probability": 1.0, "pushes": {"rate": 1.0}}
#: Env steps of a whole 10 s episode.
EPISODE_ENV_STEPS = 500
#: Physics steps of a whole episode at the default 50 Hz control rate (frame_skip 20).
_WHOLE_EPISODE = EPISODE_ENV_STEPS * PandaHumanConfig().frame_skip
#: Shield modes the study runs: the sampled law and the paper's continuous-time one.
STUDY_MODES = ("sampled", "paper")

#: A nominal controller of the study: (env, obs, rng) → an action in [-1, 1]⁷.
Controller = Callable[[PandaHumanEnv, np.ndarray, np.random.Generator], np.ndarray]


def zero(env: PandaHumanEnv, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.zeros(7)


def uniform_random(env: PandaHumanEnv, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, 7)


def bang_bang(env: PandaHumanEnv, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Full torque on every joint, signs redrawn at random."""
    return rng.choice([-1.0, 1.0], 7)


def adversarial(env: PandaHumanEnv, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Full torque that pushes the end effector straight at the nearest human sphere."""
    state = env.robot_model().evaluate_data(env.data, [PANDA_EE_SITE])
    ee = state.point(PANDA_EE_SITE)
    centers = env.human_state(env.time)[0]
    target = centers[np.argmin(np.linalg.norm(centers - ee.position, axis=1))]
    direction = target - ee.position
    torque = ee.jacobian.T @ (direction / max(np.linalg.norm(direction), 1e-9))
    return np.sign(torque)


def unstable(env: PandaHumanEnv, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Positive feedback on the joint error and speed: it runs away from the home pose."""
    q, qdot = env.data.qpos[:7], env.data.qvel[:7]
    return np.clip(2.0 * (q - PANDA_HOME) + 1.0 * qdot, -1.0, 1.0)


def untrained_ppo(env_for_spaces: Any) -> Controller:
    """A freshly initialised SB3 PPO MLP policy (seed 0), acting stochastically: its
    Gaussian's mean plus its std times normal noise drawn from the episode's ``rng`` (so
    that an episode depends on its seed alone), clipped to [-1, 1] as SB3 clips."""
    import torch
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", env_for_spaces, seed=0, device="cpu")

    def act(env: PandaHumanEnv, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        with torch.no_grad():
            observation, _ = model.policy.obs_to_tensor(obs)
            gaussian = model.policy.get_distribution(observation).distribution
            assert isinstance(gaussian, torch.distributions.Normal)  # a Box action space
            mean, std = gaussian.mean.numpy()[0], gaussian.stddev.numpy()[0]
        return np.clip(mean + std * rng.standard_normal(mean.shape), -1.0, 1.0)

    return act


#: The study's nominal controllers by name, without the untrained PPO policy (which needs
#: an env to be built: :func:`study_controllers`).
CONTROLLERS: dict[str, Controller] = {
    "zero": zero,
    "random": uniform_random,
    "bang-bang": bang_bang,
    "adversarial": adversarial,
    "unstable": unstable,
}


def study_controllers(env_for_spaces: Any) -> dict[str, Controller]:
    """Every controller of the study, in episode order (episode ``seed`` runs the
    ``seed % 6``-th)."""
    return {**CONTROLLERS, "untrained PPO": untrained_ppo(env_for_spaces)}


#: The shield's robot models a study can run on: the env's own (MuJoCo) or Pinocchio's
#: from the shipped MJCF.
STUDY_ROBOTS = ("mujoco", "pinocchio")


@dataclass(frozen=True)
class StudyJob:
    """Study episodes ``seeds`` with the shield in ``mode``; picklable. ``env_options`` and
    ``shield_options`` add to the scenario and the shield's settings; ``robot`` names the
    shield's model (:data:`STUDY_ROBOTS`)."""

    mode: str
    seeds: tuple[int, ...]
    env_options: Mapping[str, Any] = field(default_factory=dict)
    shield_options: Mapping[str, Any] = field(default_factory=dict)
    robot: str = "mujoco"
    whole_episodes: bool = False  # run on past a premise break (counting every violation)


@dataclass(frozen=True)
class StudyEpisode:
    """One study episode, counted up to its first premise break (physics steps of 1 ms)."""

    seed: int
    controller: str
    counted_physics_steps: int
    violations_before_premise_break: int
    h_max_before_premise_break: float
    premise_broken: tuple[str, ...]
    infeasible_steps: int
    violations: int = 0  # every violating physics step of the part run (also after a break)


def run_study_job(job: StudyJob) -> list[StudyEpisode]:
    """The job's episodes (in whatever process calls it)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    from safe_invariance_env.envs.factory import make_env
    from safe_invariance_env.wrappers.safety_monitor import SafetyMonitor

    torch.set_num_threads(1)
    model = None
    if job.robot == "pinocchio":
        from safe_invariance_env.robots import PANDA_XML, PinocchioRobotModel

        model = PinocchioRobotModel.from_file(PANDA_XML)
    env = make_env(
        {**STUDY_SCENARIO, **job.env_options},
        {**job.shield_options, "mode": job.mode},
        model=model,
    )
    assert isinstance(env, SafetyMonitor)  # make_env's outermost wrapper (no penalty)
    base = env.unwrapped
    assert isinstance(base, PandaHumanEnv)
    controllers = list(study_controllers(env).items())
    frame_skip = base.frame_skip
    episodes = []
    for seed in job.seeds:
        name, controller = controllers[seed % len(controllers)]
        rng = np.random.default_rng(seed)
        obs, _ = env.reset(seed=seed)
        for _ in range(EPISODE_ENV_STEPS):
            obs, *_ = env.step(controller(base, obs, rng))
            if env.episode_totals.premise_break_seen and not job.whole_episodes:
                break  # premises broken: the rest of the episode is not counted
        totals = env.episode_totals
        kept = totals.first_premise_break_step if totals.premise_break_seen else EPISODE_ENV_STEPS
        episodes.append(
            StudyEpisode(
                seed,
                name,
                kept * frame_skip,
                totals.violations_before_premise_break,
                totals.h_max_before_premise_break,
                tuple(totals.premise_broken),
                totals.infeasible_steps,
                totals.violations + totals.limit_violations,
            )
        )
    env.close()
    return episodes


def describe_study_job(job: StudyJob) -> str:
    """The job's mode and seeds, as a failure report names them."""
    seeds = f"{job.seeds[0]}…{job.seeds[-1]}" if len(job.seeds) > 1 else f"{job.seeds[0]}"
    return f"study mode {job.mode}, seeds {seeds}"


def run_study(
    physics_steps: int,
    mode: str = "sampled",
    backend: Backend | None = None,
    episodes_per_job: int = 6,
    progress: bool = True,
    env_options: Mapping[str, Any] | None = None,
    shield_options: Mapping[str, Any] | None = None,
    robot: str = "mujoco",
) -> dict[str, Any]:
    """The study up to ``physics_steps`` counted physics steps; the JSON-ready report:

    ``physics_steps`` (counted: before each episode's first premise break), ``episodes``,
    ``violations_without_premise_break`` (violating physics steps with no earlier premise
    break in their episode; the guarantee says 0), ``worst_h`` (the largest true constraint
    value over the counted steps; > 0 is the depth of the worst violation, in the
    constraint's unit: m for the human and table, rad or rad/s for joint limits),
    ``premise_breaks`` (episodes cut, by reason), ``episodes_cut_by_premise_break``,
    ``infeasible_episodes`` (episodes with an infeasible torque problem before the cut) and,
    under ``run_dependent``, the backend and the seconds taken.

    Jobs of ``episodes_per_job`` episodes are sent in waves sized to reach the target
    (more follow if premise breaks cut too many steps); the episodes past the target's
    round are dropped, so the report does not depend on the backend or the job size.
    ``env_options`` (e.g. a ``plant_perturbation``), ``shield_options`` (e.g. a
    ``model_error``) and ``robot`` (the shield's model, :data:`STUDY_ROBOTS`) change the
    setting; the report names them.
    """
    backend = backend or Backend()
    env_options, shield_options = dict(env_options or {}), dict(shield_options or {})
    if mode not in STUDY_MODES:
        raise ConfigError(f"mode: expected one of {STUDY_MODES}, got {mode!r}")
    if robot not in STUDY_ROBOTS:
        raise ConfigError(f"robot: expected one of {STUDY_ROBOTS}, got {robot!r}")
    if not isinstance(physics_steps, int) or physics_steps < 1:
        raise ConfigError(f"physics_steps: expected an integer >= 1, got {physics_steps!r}")
    if not isinstance(episodes_per_job, int) or episodes_per_job < 1:
        raise ConfigError(f"episodes_per_job: expected an integer >= 1, got {episodes_per_job!r}")
    start = time.perf_counter()
    rounds = len(CONTROLLERS) + 1
    episodes: list[StudyEpisode] = []
    while (needed := _episodes_short_of(episodes, physics_steps)) > 0:
        # counted steps per episode so far (a whole episode before any), 5 % to spare
        per_episode = _counted(episodes) / len(episodes) if episodes else _WHOLE_EPISODE
        estimate = math.ceil(1.05 * (physics_steps - _counted(episodes)) / max(per_episode, 1))
        wave = max(needed, math.ceil(estimate / rounds) * rounds)
        first = len(episodes)
        jobs = [
            StudyJob(
                mode,
                tuple(range(seed, min(seed + episodes_per_job, first + wave))),
                env_options,
                shield_options,
                robot,
            )
            for seed in range(first, first + wave, episodes_per_job)
        ]
        for done in run_jobs(
            run_study_job, jobs, backend, describe_study_job, progress, f"study ({mode}) jobs"
        ):
            episodes.extend(done)
    episodes = episodes[: _study_length(episodes, physics_steps)]
    report = _report(episodes, mode, physics_steps, backend, time.perf_counter() - start)
    if env_options or shield_options or robot != "mujoco":
        report["setting"] = {
            "env_options": env_options,
            "shield_options": shield_options,
            "robot": robot,
        }
    return report


def _counted(episodes: Sequence[StudyEpisode]) -> int:
    return sum(e.counted_physics_steps for e in episodes)


def _study_length(episodes: Sequence[StudyEpisode], target: int) -> int:
    """The episodes of the study: whole rounds of the controllers up to the first round
    end at which the counted physics steps reach ``target`` (len + 1 if none does)."""
    rounds = len(CONTROLLERS) + 1
    counted = 0
    for index, episode in enumerate(episodes):
        counted += episode.counted_physics_steps
        if (index + 1) % rounds == 0 and counted >= target:
            return index + 1
    return len(episodes) + 1


def _episodes_short_of(episodes: Sequence[StudyEpisode], target: int) -> int:
    """How many more episodes at least the study needs (0: it has them all)."""
    length = _study_length(episodes, target)
    if length <= len(episodes):
        return 0
    rounds = len(CONTROLLERS) + 1
    return rounds - len(episodes) % rounds


def _report(
    episodes: Sequence[StudyEpisode],
    mode: str,
    target: int,
    backend: Backend,
    seconds: float,
) -> dict[str, Any]:
    breaks = Counter(reason for e in episodes for reason in e.premise_broken)
    worst = max(e.h_max_before_premise_break for e in episodes)
    return {
        "mode": mode,
        "scenario": STUDY_SCENARIO,
        "controllers": [*CONTROLLERS, "untrained PPO"],
        "target_physics_steps": target,
        "physics_steps": _counted(episodes),
        "episodes": len(episodes),
        "seeds": [episodes[0].seed, episodes[-1].seed],
        "violations_without_premise_break": sum(
            e.violations_before_premise_break for e in episodes
        ),
        "episodes_violated_without_premise_break": sum(
            e.violations_before_premise_break > 0 for e in episodes
        ),
        "worst_h": worst if math.isfinite(worst) else None,
        "premise_breaks": dict(sorted(breaks.items())),
        "episodes_cut_by_premise_break": sum(bool(e.premise_broken) for e in episodes),
        "infeasible_episodes": sum(e.infeasible_steps > 0 for e in episodes),
        "episode_records": [asdict(e) for e in episodes],
        "run_dependent": {
            "backend": backend.name,
            "workers": backend.workers,
            "address": backend.address,
            "seconds": seconds,
        },
    }
