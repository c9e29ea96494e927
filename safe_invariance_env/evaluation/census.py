"""Census of infeasible torque problems: where and why the shield corners itself (P4).

Runs the study's nominal controllers (:data:`~safe_invariance_env.evaluation.study.CONTROLLERS`
and an untrained PPO policy) for whole episodes and records, for the first physics step of
each episode whose torque problem had no solution, what asked more than the robot could
do: an irreducible infeasible subset of the rows, preference rows at their guarantee (the
rows that conflict; no torque in the box meets them all, one does as soon as any is removed;
:func:`~safe_invariance_env.core.solvers.irreducible_infeasible_rows`), the joints at their
torque and speed limits, the measured push and the human's speed. ``cause`` names the
priority levels (:data:`~safe_invariance_env.constraints.base.PRIORITY_LEVELS`) among the
conflicting rows, e.g. ``"joint_position + speed, push"``; ``"check unsettled"`` is a step
whose problem was feasible but whose exact-chain check did not settle (docs/guarantee.md §4).
``torque_needed`` is the fraction of the torque box the rows needed
(:func:`~safe_invariance_env.core.solvers.torque_scale_needed`): ``kind`` is ``"torque"``
when a larger box would have met them, ``"kinematic"`` when no torque of any size does (the
rows ask for contradicting accelerations, e.g. a human walking into an arm held at its
joint limits), ``"unsettled"`` for an unsettled check. ``gravity_load`` is the largest
share of a joint's torque limit that holding the arm still against gravity takes there.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from safe_invariance_env.constraints.base import PRIORITY_LEVELS
from safe_invariance_env.core.solvers import irreducible_infeasible_rows, torque_scale_needed
from safe_invariance_env.core.torque_problem import assemble_unchecked
from safe_invariance_env.envs.factory import ENV_ID
from safe_invariance_env.envs.panda_human import PandaHumanEnv
from safe_invariance_env.errors import ConfigError
from safe_invariance_env.evaluation.study import EPISODE_ENV_STEPS, STUDY_SCENARIO, Controller
from safe_invariance_env.shield.step import ShieldStep
from safe_invariance_env.shield.torque_shield import TorqueShield
from safe_invariance_env.type_aliases import FloatArray
from safe_invariance_env.wrappers.invariance_shield import InvarianceShield

#: The census scenarios: PandaHuman-v1's defaults, and the study's (a conflict in every
#: episode, a push per second).
CENSUS_SCENARIOS: dict[str, dict[str, Any]] = {"default": {}, "study": STUDY_SCENARIO}
#: A joint counts as at its torque limit within this fraction of it.
TORQUE_FRACTION = 1e-3
#: A joint counts as at its speed limit above this fraction of it (the shield's speed rows
#: sit 0.01 rad/s inside the true limit, PandaHumanEnv.shield_constraints).
SPEED_FRACTION = 0.98


@dataclass(frozen=True)
class InfeasibleCase:
    """The first infeasible physics step of one episode."""

    controller: str
    seed: int
    time: float  # s
    conflicting: tuple[str, ...]  # labels of an irreducible infeasible subset of the rows
    given_up: tuple[str, ...]  # rows the prioritised fallback gave up
    saturated: tuple[str, ...]  # joints whose applied torque is at its limit
    at_speed_limit: tuple[str, ...]  # joints above SPEED_FRACTION of their speed limit
    push: float  # ‖measured external joint torque‖₂, N·m
    human_speed: float  # fastest sphere centre, m/s
    cause: str
    kind: str  # "torque", "kinematic" or "unsettled"
    torque_needed: float  # fraction of the torque box the rows needed (inf: kinematic)
    gravity_load: float  # max_j |g_j(q)| / τ_max,j, the box share gravity takes
    # From the env step of the first infeasible physics step to the episode's end:
    human_steps_after: int  # physics steps with a human sphere violated
    limit_steps_after: int  # physics steps with a joint or table limit violated
    speed_ratio_after: float  # max_j |q̇_j| / q̇_max,j at the env steps' ends


def kind_of(torque_needed: float, conflicting: bool) -> str:
    """``"kinematic"`` if no torque of any size meets the rows, ``"torque"`` if a larger box
    would, ``"unsettled"`` for a feasible step whose exact-chain check did not settle."""
    if not np.isfinite(torque_needed):
        return "kinematic"
    return "torque" if conflicting else "unsettled"


def cause_of(levels: Sequence[str], push: float) -> str:
    """The priority levels of the conflicting rows, joined, and ``", push"`` during one."""
    named = [level for level in PRIORITY_LEVELS if level in levels]
    others = sorted(set(levels) - set(PRIORITY_LEVELS))
    cause = " + ".join(named + others) if levels else "check unsettled"
    return f"{cause}, push" if push > 0.0 else cause


@dataclass(frozen=True)
class _Snapshot:
    """What the shield reported at an episode's first infeasible physics step."""

    time: float  # s
    step: ShieldStep
    tau_external: FloatArray | None  # measured external joint torque, N·m
    qdot: FloatArray  # joint speeds, rad/s
    gravity: FloatArray  # g(q), the torque that holds the arm still there, N·m


class _FirstInfeasible:
    """``on_infeasible`` observer that keeps an episode's first infeasible physics step
    (later ones follow from it); :meth:`clear` before each episode."""

    def __init__(self, base: PandaHumanEnv) -> None:
        self._base = base
        self._at_rest = mujoco.MjData(base.model)
        self._dofs = base.robot_model().dof_index
        self.first: _Snapshot | None = None

    def clear(self) -> None:
        """Forget the last episode's step."""
        self.first = None

    def __call__(self, t: float, step: ShieldStep, tau_external: FloatArray | None) -> None:
        """Keep step ``step`` at time ``t`` (s) if it is the episode's first, with the
        joint speeds and gravity torque there."""
        if self.first is None:
            base, at_rest = self._base, self._at_rest
            at_rest.qpos[:] = base.data.qpos
            mujoco.mj_forward(base.model, at_rest)  # qvel = 0: qfrc_bias is gravity alone
            gravity = at_rest.qfrc_bias[self._dofs].copy()
            self.first = _Snapshot(t, step, tau_external, base.data.qvel[:7].copy(), gravity)


@dataclass
class _EpisodeTally:
    """One episode's counts; the ``*_after`` ones from the env step of its first
    infeasible physics step to its end."""

    preference_steps: int = 0  # physics steps whose fallback relaxed preference rows
    violations: int = 0  # physics steps with a human sphere, joint or table limit violated
    speed_max: float = 0.0  # max_j |q̇_j| / q̇_max,j at the env steps' ends
    human_after: int = 0  # physics steps with a human sphere violated
    limit_after: int = 0  # physics steps with a joint or table limit violated
    speed_after: float = 0.0  # max_j |q̇_j| / q̇_max,j at the env steps' ends


@dataclass
class _CensusTotals:
    """The census's counts over all episodes, and its cases."""

    cases: list[InfeasibleCase] = field(default_factory=list)
    episodes: Counter[str] = field(default_factory=Counter)
    infeasible: Counter[str] = field(default_factory=Counter)
    preferring: Counter[str] = field(default_factory=Counter)
    preference_steps: int = 0
    preference_speed: float = 0.0  # max_j |q̇_j| / q̇_max,j
    preference_violations: int = 0

    def add(self, name: str, tally: _EpisodeTally, case: InfeasibleCase | None) -> None:
        """Count one episode of controller ``name`` (``case``: its first infeasible step)."""
        self.episodes[name] += 1
        if tally.preference_steps:
            self.preferring[name] += 1
            self.preference_steps += tally.preference_steps
            if case is None:  # what the true rows kept, in episodes P4 held throughout
                self.preference_speed = max(self.preference_speed, tally.speed_max)
                self.preference_violations += tally.violations
        if case is not None:
            self.infeasible[name] += 1
            self.cases.append(case)

    def report(
        self, scenario: Mapping[str, Any], episode_seconds: float, names: Sequence[str]
    ) -> dict[str, Any]:
        """The JSON-ready report of :func:`run_census`."""
        return {
            "scenario": dict(scenario),
            "episode_seconds": episode_seconds,
            "episodes": dict(self.episodes),
            "infeasible_episodes": {name: self.infeasible[name] for name in names},
            "preference_episodes": {name: self.preferring[name] for name in names},
            "preference_steps": self.preference_steps,
            "preference_speed_ratio": self.preference_speed,
            "preference_violations": self.preference_violations,
            "causes": dict(Counter(case.cause for case in self.cases).most_common()),
            "kinds": dict(Counter(case.kind for case in self.cases).most_common()),
            "cases": [asdict(case) for case in self.cases],
        }


def _census_env(
    scenario: Mapping[str, Any],
    shield_options: Mapping[str, Any] | None,
    controllers: Sequence[str] | None,
    env_id: str,
) -> tuple[gym.Env, InvarianceShield, dict[str, Controller], list[str]]:
    """The shielded env, its shield, the study's controllers and the names of those to run
    (all of them when ``controllers`` is None)."""
    from safe_invariance_env.envs.factory import find_wrapper, make_env
    from safe_invariance_env.evaluation.study import study_controllers

    os.environ.setdefault("MUJOCO_GL", "egl")
    env = make_env(scenario, {"enabled": True, **(shield_options or {})}, env_id=env_id)
    shield: InvarianceShield = find_wrapper(env, InvarianceShield)
    available = study_controllers(env)
    names = list(available) if controllers is None else list(controllers)
    unknown = sorted(set(names) - set(available))
    if unknown:
        raise ConfigError(f"controllers: unknown {unknown}; valid: {list(available)}")
    return env, shield, available, names


def _run_episode(
    env: gym.Env,
    base: PandaHumanEnv,
    controller: Controller,
    seed: int,
    episode_env_steps: int,
    observer: _FirstInfeasible,
) -> _EpisodeTally:
    """Episode ``seed`` of ``controller`` on ``env`` (``base``: its PandaHumanEnv);
    ``observer`` holds its first infeasible step."""
    speed_limits = base.limits.velocity
    observer.clear()
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    tally = _EpisodeTally()
    for _ in range(episode_env_steps):
        obs, _, _, _, info = env.step(controller(base, obs, rng))
        tally.preference_steps += info["preference_steps"]
        tally.violations += int(info["violations"]) + int(info["limit_violations"])
        speed = float((np.abs(base.data.qvel[:7]) / speed_limits).max())
        tally.speed_max = max(tally.speed_max, speed)
        if observer.first is not None:
            tally.human_after += int(info["violations"])
            tally.limit_after += int(info["limit_violations"])
            tally.speed_after = max(tally.speed_after, speed)
    return tally


def _infeasible_case(
    torque_shield: TorqueShield,
    base: PandaHumanEnv,
    name: str,
    seed: int,
    first: _Snapshot,
    tally: _EpisodeTally,
) -> InfeasibleCase:
    """The case of episode ``seed`` of controller ``name`` whose first infeasible physics
    step is ``first``: an irreducible infeasible subset of its rows, with the preference
    rows at their guarantee, and the torque box share they needed."""
    labels, priorities = torque_shield.constraints.labels, torque_shield.constraints.priorities
    controller = torque_shield.controller
    # the torque box, N·m: float64 arrays already (the wrapper's), asarray states the type
    lower = np.asarray(controller.tau_min, dtype=np.float64)
    upper = np.asarray(controller.tau_max, dtype=np.float64)
    joint_names, speed_limits = base.limits.names, base.limits.velocity
    step = first.step
    rows, control = step.rows, step.control
    guaranteed = controller.guarantee_bound(
        rows.y, rows.ydot, control.z_nominal, control.z_max
    )  # the preference rows at their guarantee, as the fallback relaxes them
    problem = assemble_unchecked(
        rows.a,
        rows.b,
        control.z_max if guaranteed is None else guaranteed,
        step.tau_nominal,
        lower,
        upper,
    )
    conflicting = [int(i) for i in irreducible_infeasible_rows(problem) if i >= 0]
    needed = torque_scale_needed(problem)
    push = 0.0 if first.tau_external is None else float(np.linalg.norm(first.tau_external))
    velocities = base.human_state(first.time)[1]
    return InfeasibleCase(
        controller=name,
        seed=seed,
        time=round(first.time, 6),
        conflicting=tuple(labels[i] for i in conflicting),
        given_up=tuple(labels[i] for i in control.solution.unmet_rows if i >= 0),
        saturated=tuple(
            joint_names[j]
            for j in np.flatnonzero(np.abs(step.tau) >= (1.0 - TORQUE_FRACTION) * np.abs(upper))
        ),
        at_speed_limit=tuple(
            joint_names[j]
            for j in np.flatnonzero(np.abs(first.qdot) >= SPEED_FRACTION * speed_limits)
        ),
        push=push,
        human_speed=float(np.linalg.norm(velocities, axis=1).max()),
        cause=cause_of([PRIORITY_LEVELS[priorities[i]] for i in conflicting], push),
        kind=kind_of(needed, bool(conflicting)),
        torque_needed=needed,
        gravity_load=float(np.max(np.abs(first.gravity) / upper)),
        human_steps_after=tally.human_after,
        limit_steps_after=tally.limit_after,
        speed_ratio_after=tally.speed_after,
    )


def run_census(
    scenario: Mapping[str, Any],
    seeds: int,
    episode_env_steps: int = EPISODE_ENV_STEPS,
    shield_options: Mapping[str, Any] | None = None,
    controllers: Sequence[str] | None = None,
    progress: bool = True,
    first_seed: int = 0,
    env_id: str = ENV_ID,
) -> dict[str, Any]:
    """Episodes ``seed = first_seed … first_seed + seeds − 1`` of every controller in
    ``scenario`` (options of ``env_id``, default PandaHuman-v1); the JSON-ready report:
    ``env_id``, ``episodes`` and
    ``infeasible_episodes`` per controller, ``causes`` and ``kinds`` (episodes by cause and
    by kind), ``cases`` (one :class:`InfeasibleCase` per episode that had an infeasible
    step), ``preference_episodes`` per controller (episodes with a step whose fallback
    relaxed preference rows) and their ``preference_steps``; over those of them
    with no infeasible step, the largest joint speed, ``preference_speed_ratio`` (of the
    true limit), and the physics steps with a violation, ``preference_violations``."""
    from tqdm import tqdm

    if not isinstance(seeds, int) or seeds < 1:
        raise ConfigError(f"seeds: expected an integer >= 1, got {seeds!r}")
    if not isinstance(first_seed, int) or first_seed < 0:
        raise ConfigError(f"first_seed: expected an integer >= 0, got {first_seed!r}")
    env, shield, available, names = _census_env(scenario, shield_options, controllers, env_id)
    base = env.unwrapped
    assert isinstance(base, PandaHumanEnv)
    torque_shield = shield.shield
    observer = _FirstInfeasible(base)
    shield.on_infeasible = observer
    totals = _CensusTotals()
    bar = tqdm(total=seeds * len(names), desc="census episodes", disable=not progress)
    for name in names:
        for seed in range(first_seed, first_seed + seeds):
            tally = _run_episode(env, base, available[name], seed, episode_env_steps, observer)
            bar.update()
            first = observer.first
            case = (
                None
                if first is None
                else _infeasible_case(torque_shield, base, name, seed, first, tally)
            )
            totals.add(name, tally, case)
    bar.close()
    env.close()
    return {"env_id": base.env_id, **totals.report(scenario, episode_env_steps * base.dt, names)}


def census_markdown(report: Mapping[str, Any]) -> str:
    """The report's cases as a Markdown table, then the counts by controller and cause."""
    lines = [
        "| controller/seed | t (s) | conflicting rows | saturated | at speed limit | push (N·m) "
        "| human (m/s) | cause | kind | box needed | gravity load | after: human steps "
        "| limit steps | max speed / limit |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for case in report["cases"]:
        lines.append(
            f"| {case['controller']}/{case['seed']} | {case['time']:.3f} "
            f"| {', '.join(case['conflicting']) or '—'} | {', '.join(case['saturated']) or '—'} "
            f"| {', '.join(case['at_speed_limit']) or '—'} | {case['push']:.1f} "
            f"| {case['human_speed']:.2f} | {case['cause']} | {case['kind']} "
            f"| {case['torque_needed']:.3f} | {case['gravity_load']:.2f} "
            f"| {case['human_steps_after']} | {case['limit_steps_after']} "
            f"| {case['speed_ratio_after']:.2f} |"
        )
    total = sum(report["episodes"].values())
    infeasible = report["infeasible_episodes"]
    per_controller = ", ".join(f"{name} {count}" for name, count in infeasible.items())
    causes = ", ".join(f"{cause}: {count}" for cause, count in report["causes"].items())
    kinds = ", ".join(f"{kind}: {count}" for kind, count in report["kinds"].items())
    lines += [
        "",
        f"Episodes with an infeasible step: {sum(infeasible.values())} of {total} "
        f"({per_controller}).",
        f"By cause: {causes or 'none'}.",
        f"By kind: {kinds or 'none'}.",
    ]
    preferring = report.get("preference_episodes", {})
    if sum(preferring.values()):
        lines.append(
            f"Episodes whose fallback relaxed preference rows: "
            f"{sum(preferring.values())} "
            f"({', '.join(f'{name} {count}' for name, count in preferring.items())}), "
            f"{report['preference_steps']} physics steps; in those without an infeasible "
            f"step joint speed up to {report['preference_speed_ratio']:.2f} × its limit and "
            f"{report['preference_violations']} physics steps violating a human sphere, "
            f"joint or table limit."
        )
    if report["cases"]:
        cases = report["cases"]
        lines.append(
            f"After the first infeasible step: {sum(c['human_steps_after'] for c in cases)} "
            f"physics steps inside a human sphere, {sum(c['limit_steps_after'] for c in cases)}"
            f" past a joint or table limit; joint speed up to "
            f"{max(c['speed_ratio_after'] for c in cases):.2f} × its limit."
        )
    return "\n".join(lines)
