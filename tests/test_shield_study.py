"""Long Remark 6 study (``pytest -m slow``): ≥ 10⁶ shielded physics steps per mode.

The same library function as ``python -m safe_invariance_env.study``
(:func:`~safe_invariance_env.evaluation.study.run_study`). Prints, per mode, the report's
line (the numbers of the README's Remark 6 table) and asserts what they show: while every
premise holds (SafetyMonitor's accounting) the sampled law keeps every true h ≤ 0, while
the paper's continuous-time law, which switches only once Φ ≥ 0 has happened, lets h go
above 0 and breaches. 10⁶ physics steps per mode by default (~2 min per mode on the
compiled backend, 2 local workers); ``STUDY_PHYSICS_STEPS`` sets another target.
"""

from __future__ import annotations

import os

import pytest

from safe_invariance_env.evaluation.study import run_study
from safe_invariance_env.study import summary_line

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
