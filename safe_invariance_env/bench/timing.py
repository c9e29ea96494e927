"""Timing helpers shared by the benchmark sections: one clock, one way to summarise."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

clock = time.perf_counter


def summary_us(seconds: Sequence[float] | np.ndarray) -> dict[str, float]:
    """Median, 99th percentile and maximum of per-call times, in µs, and the sample count."""
    samples = 1e6 * np.asarray(seconds, dtype=float)
    return {
        "median_us": float(np.median(samples)),
        "p99_us": float(np.percentile(samples, 99)),
        "max_us": float(samples.max()),
        "samples": int(samples.size),
    }


def time_calls(function: Callable[[int], object], repeats: int, warmup: int = 20) -> np.ndarray:
    """Wall time of ``function(i)`` for i = 0 … repeats−1, in s, after ``warmup`` calls."""
    for i in range(min(warmup, repeats)):
        function(i)
    times = np.empty(repeats)
    for i in range(repeats):
        start = clock()
        function(i)
        times[i] = clock() - start
    return times


def row_growth(rows: Sequence[dict[str, Any]]) -> float | None:
    """The exponent k of total time ∝ rows^k between 10 and 400 rows (the compiled
    ``active_set`` cells of section 5, medians), None if either is missing."""
    by_rows = {r["rows"]: r["total"]["median_us"] for r in rows}
    if 10 not in by_rows or 400 not in by_rows:
        return None
    return float(np.log(by_rows[400] / by_rows[10]) / np.log(40.0))
