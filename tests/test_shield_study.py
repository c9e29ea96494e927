"""Long Remark 6 study (``pytest -m slow``): ≥ 10⁶ shielded physics steps per mode.

The same library function as ``python -m safe_invariance_env.cli.study``
(:func:`~safe_invariance_env.evaluation.study.run_study`). Prints, per mode, the report's
line (the numbers of the README's Remark 6 table) and asserts what they show: while every
premise holds (SafetyMonitor's accounting) the sampled law keeps every true h ≤ 0, while
the paper's continuous-time law, which switches only once Φ ≥ 0 has happened, lets h go
above 0 and breaches. 10⁶ physics steps per mode by default (~2 min per mode on the
compiled backend, 2 local workers); ``STUDY_PHYSICS_STEPS`` sets another target.
"""

from __future__ import annotations

import os

import gymnasium as gym
import numpy as np
import pytest
from chain_check import ExactChainCheck
from controllers import CONTROLLERS

from safe_invariance_env import InvarianceShield
from safe_invariance_env.cli.study import summary_line
from safe_invariance_env.evaluation.study import run_study
from safe_invariance_env.wrappers.safety_monitor import SafetyMonitor

ENV_ID = "SafeInvariance/PandaHuman-v0"
#: The exact-chain study's scenario: the human heads into the arm, a push per second.
SCENARIO = {"conflict_probability": 1.0, "pushes": {"rate": 1.0}}
#: Physics steps per mode; ``STUDY_PHYSICS_STEPS=10000000`` runs the 10⁷-step study.
TARGET_PHYSICS_STEPS = int(os.environ.get("STUDY_PHYSICS_STEPS", 1_000_000))


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["sampled", "paper"])
def test_remark6_million_physics_steps(mode: str) -> None:
    report = run_study(TARGET_PHYSICS_STEPS, mode, progress=False)
    print(summary_line(report))
    assert report["physics_steps"] >= TARGET_PHYSICS_STEPS
    worst, violations = report["worst_h"], report["violations_without_premise_break"]
    if mode == "sampled":
        assert worst <= 0.0, f"sampled law let a true h reach {worst:+.3e}"
        assert violations == 0
    else:
        assert worst > 0.0, "paper law kept every true h <= 0 (no overshoot after Φ ≥ 0)"
        assert violations > 0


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
