"""Timing helpers shared by the benchmark sections: one clock, one way to summarise."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

clock = time.perf_counter


def summary_us(seconds: Sequence[float] | np.ndarray) -> dict[str, float]:
    """Median and 99th percentile of per-call times, in µs, and the sample count."""
    samples = 1e6 * np.asarray(seconds, dtype=float)
    return {
        "median_us": float(np.median(samples)),
        "p99_us": float(np.percentile(samples, 99)),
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
