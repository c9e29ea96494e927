"""Learning-curve quantities of training episodes (``episodes.jsonl`` records of
:mod:`agents.training`): per episode, and averaged over a window of them."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from safe_invariance_env.errors import InvalidInputError

#: What :func:`episode_means` averages over episodes (and ``curves.png`` plots).
CURVES = {
    "return": "return",
    "success_rate": "success rate",
    "shield_active": "shield activity",
    "violations": "violating physics steps",
    "violations_without_premise_break": "violations w/o premise break",
    "premise_breaks": "episodes with a premise break",
}


def episode_values(record: Mapping[str, Any]) -> dict[str, float]:
    """The :data:`CURVES` quantities of one finished episode's ``episodes.jsonl`` record."""
    safety = record["safety"]
    return {
        "return": float(record["return"]),
        "success_rate": float(record.get("success", False)),
        "shield_active": float(safety["shield_active"]),
        "violations": float(safety["violations"] + safety["limit_violations"]),
        "violations_without_premise_break": float(safety["violations_before_premise_break"]),
        "premise_breaks": float(safety["first_premise_break_step"] >= 0),
    }


def trailing_means(values: Sequence[float], window: int) -> np.ndarray:
    """Mean of each value with the up to ``window - 1`` values before it: a moving mean
    that starts at the first episode (its first points average fewer episodes), so a curve
    shows what the policy did before the first updates."""
    if window < 1:
        raise InvalidInputError(f"window: expected an integer >= 1, got {window}")
    sums = np.concatenate([[0.0], np.cumsum(np.asarray(values, dtype=float))])
    end = np.arange(1, len(sums))
    start = np.maximum(end - window, 0)
    return (sums[end] - sums[start]) / (end - start)


def episode_means(records: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """Means of the :data:`CURVES` quantities over the finished episodes in ``records``
    (empty if none finished)."""
    values = [episode_values(r) for r in records if "safety" in r and "return" in r]
    if not values:
        return {}
    return {key: float(np.mean([v[key] for v in values])) for key in CURVES}
