"""Long Remark 6 study (``pytest -m slow``): ≥ 10⁶ shielded physics steps per mode.

Prints, per mode, the largest true h and violating physics steps per 10⁶ (the numbers in
the README's Remark 6 table), and asserts what they show: while every premise holds
(SafetyMonitor's accounting) the sampled law keeps every true h ≤ 0, while the paper's
continuous-time law, which switches only once Φ ≥ 0 has happened, lets h go above 0 and
breaches. 10⁶ physics steps per mode by default (~2 min per mode on the compiled backend);
``STUDY_PHYSICS_STEPS`` sets another target.
"""

from __future__ import annotations

import os
from collections import Counter

import gymnasium as gym
import numpy as np
import pytest
from chain_check import ExactChainCheck
from controllers import CONTROLLERS, untrained_ppo

from safe_invariance_env import InvarianceShield
from safe_invariance_env.envs.safety_monitor import SafetyMonitor

ENV_ID = "SafeInvariance/PandaHuman-v0"
SCENARIO = {"conflict_probability": 1.0, "pushes": {"rate": 1.0}}
#: Physics steps per mode; ``STUDY_PHYSICS_STEPS=10000000`` runs the 10⁷-step study.
TARGET_PHYSICS_STEPS = int(os.environ.get("STUDY_PHYSICS_STEPS", 1_000_000))


def study(mode: str) -> dict[str, object]:
    """Whole 10 s episodes of every controller until ≥ TARGET_PHYSICS_STEPS physics steps
    with no premise break; each episode counts up to its first premise break
    (SafetyMonitor's totals)."""
    controllers = dict(CONTROLLERS)
    controllers["untrained PPO"] = untrained_ppo(gym.make(ENV_ID))
    env = SafetyMonitor(InvarianceShield(gym.make(ENV_ID, **SCENARIO), mode=mode))
    frame_skip = env.unwrapped.frame_skip
    totals: dict[str, object] = {
        "physics_steps": 0,
        "violations": 0,
        "h_max": -np.inf,
        "episodes": 0,
        "cut": Counter(),
    }
    seed = 0
    while totals["physics_steps"] < TARGET_PHYSICS_STEPS:
        for controller in controllers.values():
            rng = np.random.default_rng(seed)
            obs, _ = env.reset(seed=seed)
            for _ in range(500):  # a whole 10 s episode
                obs, *_ = env.step(controller(env.unwrapped, obs, rng))
                if env.episode_totals.premise_break_seen:
                    break  # premises broken: the rest of the episode is not counted
            episode = env.episode_totals
            kept = episode.first_premise_break_step if episode.premise_break_seen else 500
            totals["episodes"] += 1
            totals["physics_steps"] += kept * frame_skip
            totals["violations"] += episode.violations_before_premise_break
            totals["h_max"] = max(totals["h_max"], episode.h_max_before_premise_break)
            totals["cut"].update(episode.premise_broken)
            seed += 1
    return totals


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["sampled", "paper"])
def test_remark6_million_physics_steps(mode: str) -> None:
    totals = study(mode)
    per_million = 1e6 / totals["physics_steps"]
    print(
        f"{mode}: {totals['physics_steps']} physics steps with no premise break in "
        f"{totals['episodes']} episodes, max true h {totals['h_max']:+.3e}, violating "
        f"physics steps (human and limits) {totals['violations'] * per_million:.1f} per 10⁶, "
        f"episodes cut by premise breaks: {dict(totals['cut'])}"
    )
    if mode == "sampled":
        assert totals["h_max"] <= 0.0, f"sampled law let a true h reach {totals['h_max']:+.3e}"
        assert totals["violations"] == 0
    else:
        assert totals["h_max"] > 0.0, "paper law kept every true h <= 0 (no overshoot after Φ ≥ 0)"
        assert totals["violations"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("exact_chain", [False, True])
def test_exact_chain_invariant_along_rollouts(exact_chain: bool) -> None:
    """How often the exact chain leaves the invariant set (docs/guarantee.md §3–4).

    For every shield row the exact chain velocity w_{k+1} = (y_{k+1} − y_k)/Δt is compared
    with Lemma 2's invariant Φ(y_{k+1}, w_{k+1}) ≤ 0 after each feasible physics step.
    Prints the rates. The default shield's approximate chain leaves it (and only the margin
    keeps the true constraints); with ``exact_chain=True`` it never does.
    """
    shield = InvarianceShield(
        gym.make(ENV_ID, **SCENARIO), backend="numpy", exact_chain=exact_chain
    )
    env = SafetyMonitor(shield)
    check = ExactChainCheck(shield.shield)
    for controller in CONTROLLERS.values():
        for seed in range(2):
            rng = np.random.default_rng(seed)
            obs, _ = env.reset(seed=seed)
            check.episode()
            for _ in range(250):
                obs, *_ = env.step(controller(env.unwrapped, obs, rng))
            assert env.episode_totals.violations_before_premise_break == 0
    counts, worst = check.counts, check.worst
    print(
        f"exact chain: Φ > 0 after {counts['phi > 0']} of {counts['steps']} feasible physics "
        f"steps (max {worst['phi']:.2e}), a shield row y > 0 after {counts['y > 0']} "
        f"(max {worst['y']:.2e} m or rad), exact_chain={exact_chain}"
    )
    if exact_chain:
        assert counts["phi > 0"] == 0 and counts["y > 0"] == 0
