"""The guarantee on a plant that is not the model (docs/guarantee.md P1′), measured.

Three parts, one report (``python -m safe_invariance_env.cli.model_error``):

* **bounded**: the Remark 6 study (``evaluation.study``, its six nominal controllers and
  its hardest scenario) on PandaHuman-v1 with a ``plant_perturbation`` drawn per episode,
  the shield told the perturbation's bounds (``model_error``), once with the env's
  nominal MuJoCo model and once with Pinocchio's from the shipped MJCF: violations with no
  earlier premise break (the guarantee says 0) over the counted physics steps;
* **unbounded**: the same episodes' first seeds with the shield told there is no model
  error (``model_error={}``), run whole: the violations the robust term prevents, and
  the premise the residual monitor names for them;
* **cost**: the impedance controller (the paper's nominal, eq. (7)) on held-out seeds,
  shielded with the bound and without it: success and shield activity.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from typing import Any

from safe_invariance_env.envs.panda_human import PandaHumanConfig
from safe_invariance_env.envs.plant import PlantPerturbation
from safe_invariance_env.evaluation.episodes import evaluate
from safe_invariance_env.evaluation.study import (
    CONTROLLERS,
    EPISODE_ENV_STEPS,
    STUDY_ROBOTS,
    StudyJob,
    describe_study_job,
    run_study,
    run_study_job,
)
from safe_invariance_env.execution import Backend, run_jobs

#: The default perturbation: ±10 % mass and inertia per rigid body, ±5 % motor constant,
#: Coulomb friction up to 0.5 N·m and viscous friction up to 0.2 N·m·s/rad per joint.
PLANT_PERTURBATION: dict[str, float] = {
    "mass": 0.1,
    "inertia": 0.1,
    "motor_constant": 0.05,
    "coulomb": 0.5,
    "viscous": 0.2,
}
#: Seeds of the cost comparison, disjoint from the study's (which start at 0).
COST_SEED = 10_000


def run_model_error_study(
    physics_steps: int,
    perturbation: Mapping[str, float] = PLANT_PERTURBATION,
    robots: Sequence[str] = STUDY_ROBOTS,
    unbounded_episodes: int = 12,
    cost_episodes: int = 10,
    backend: Backend | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """The JSON-ready report of the module docstring (``physics_steps`` per robot)."""
    backend = backend or Backend()
    start = time.perf_counter()
    PlantPerturbation(**perturbation)  # bad ranges fail here, naming the field
    env_options = {"plant_perturbation": dict(perturbation)}
    bounded = {
        robot: run_study(
            physics_steps,
            "sampled",
            backend,
            progress=progress,
            env_options=env_options,
            robot=robot,
        )
        for robot in robots
    }
    unbounded = {
        robot: _unbounded(env_options, robot, unbounded_episodes, backend, progress)
        for robot in robots
    }
    cost = _cost(env_options, cost_episodes, backend, progress)
    return {
        "plant_perturbation": dict(perturbation),
        "bounded": bounded,
        "unbounded": unbounded,
        "cost": cost,
        "run_dependent": {"backend": backend.name, "seconds": time.perf_counter() - start},
    }


def _unbounded(
    env_options: Mapping[str, Any],
    robot: str,
    episodes: int,
    backend: Backend,
    progress: bool,
) -> dict[str, Any]:
    """Whole episodes 0 … ``episodes`` − 1 with ``model_error={}``: every violation and
    every premise break."""
    jobs = [
        StudyJob("sampled", (seed,), env_options, {"model_error": {}}, robot, whole_episodes=True)
        for seed in range(episodes)
    ]
    done = [
        e
        for part in run_jobs(
            run_study_job, jobs, backend, describe_study_job, progress, f"unbounded ({robot})"
        )
        for e in part
    ]
    breaks = Counter(reason for e in done for reason in e.premise_broken)
    return {
        "episodes": len(done),
        "controllers": [*CONTROLLERS, "untrained PPO"],
        "physics_steps": len(done) * EPISODE_ENV_STEPS * PandaHumanConfig().frame_skip,
        "violations": sum(e.violations for e in done),
        "episodes_with_violation": sum(e.violations > 0 for e in done),
        "violations_without_premise_break": sum(e.violations_before_premise_break for e in done),
        "premise_breaks": dict(sorted(breaks.items())),
        "episode_records": [asdict(e) for e in done],
    }


def _cost(
    env_options: Mapping[str, Any], episodes: int, backend: Backend, progress: bool
) -> dict[str, Any]:
    """The impedance controller shielded with the bound and told none, same seeds."""
    rows = {}
    settings: tuple[tuple[str, dict[str, Any]], ...] = (
        ("with_bound", {}),
        ("without_bound", {"model_error": {}}),
    )
    for name, shield_options in settings:
        found, _ = evaluate(
            ["impedance"],
            env_options,
            shield_options,
            episodes,
            seed=COST_SEED,
            settings=(True,),
            workers=backend.workers,
            trace=False,
            progress=progress,
            backend=backend.name,
            address=backend.address,
        )
        (row,) = found
        rows[name] = {
            key: row[key]
            for key in (
                "episodes",
                "success_rate",
                "mean_shield_active",
                "mean_tracking_error",
                "violations",
                "limit_violations",
                "violations_without_premise_break",
            )
        }
    return rows
