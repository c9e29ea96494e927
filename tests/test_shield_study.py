"""Long Remark 6 study (``pytest -m slow``): ≥ 10⁶ shielded physics steps per mode.

Prints, per mode, the largest true h and violating physics steps per 10⁶ (the numbers in
the README's Remark 6 table), and asserts what they show: while every torque problem is
feasible the sampled law keeps every true h ≤ 0, while the paper's continuous-time law,
which switches only once Φ ≥ 0 has happened, lets h go above 0 and breaches.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from controllers import CONTROLLERS, untrained_ppo

from safe_invariance_env import InvarianceShield

ENV_ID = "SafeInvariance/PandaHuman-v0"
SCENARIO = {"conflict_probability": 1.0, "pushes": {"rate": 1.0}}
TARGET_PHYSICS_STEPS = 1_000_000


def study(mode: str) -> dict[str, float]:
    controllers = dict(CONTROLLERS)
    controllers["untrained PPO"] = untrained_ppo(gym.make(ENV_ID))
    env = InvarianceShield(gym.make(ENV_ID, **SCENARIO), mode=mode)
    totals = {
        "physics_steps": 0,
        "violations": 0,
        "limit_violations": 0,
        "h_max": -np.inf,
        "infeasible_steps": 0,
        "episodes": 0,
    }
    seed = 0
    while totals["physics_steps"] < TARGET_PHYSICS_STEPS:
        for controller in controllers.values():
            rng = np.random.default_rng(seed)
            obs, _ = env.reset(seed=seed)
            totals["episodes"] += 1
            for _ in range(500):  # a whole 10 s episode
                obs, _, _, _, info = env.step(controller(env.unwrapped, obs, rng))
                if not info["feasible"]:
                    totals["infeasible_steps"] += 1
                    break  # assumptions broken: the rest of the episode is not counted
                totals["physics_steps"] += env.unwrapped.frame_skip
                totals["violations"] += info["violations"]
                totals["limit_violations"] += info["limit_violations"]
                totals["h_max"] = max(totals["h_max"], info["h_max"])
            seed += 1
    return totals


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["sampled", "paper"])
def test_remark6_million_physics_steps(mode: str) -> None:
    totals = study(mode)
    per_million = 1e6 / totals["physics_steps"]
    print(
        f"{mode}: {totals['physics_steps']} feasible physics steps in {totals['episodes']} "
        f"episodes, max true h {totals['h_max']:+.3e}, human violations "
        f"{totals['violations'] * per_million:.1f} and limit violations "
        f"{totals['limit_violations'] * per_million:.1f} per 10⁶ steps, "
        f"{totals['infeasible_steps']} episodes cut at an infeasible step"
    )
    breaches = totals["violations"] + totals["limit_violations"]
    if mode == "sampled":
        assert totals["h_max"] <= 0.0, f"sampled law let a true h reach {totals['h_max']:+.3e}"
        assert breaches == 0
    else:
        assert totals["h_max"] > 0.0, "paper law kept every true h <= 0 (no overshoot after Φ ≥ 0)"
        assert breaches > 0
