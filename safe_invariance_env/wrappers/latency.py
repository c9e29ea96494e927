"""The shield's time per physics step over a run, as a histogram that merges.

A real-time user needs the tail, not the mean: :class:`LatencyHistogram` counts every
shielded physics step's shield time (the compiled kernels and the Python paths write into
the same arrays) in log-spaced bins and keeps the exact maximum, so that p50 / p99 / max
can be read for a whole run, and the histograms of many envs, workers or episodes add up
to the run's. A deep copy of a shielded env (its compiled loop and this histogram) still
shares one pair of arrays between them, so no custom pickling here. A percentile is known
to one bin: the true value lies in the bin whose upper edge is reported, at most
:data:`RESOLUTION` (4.7 %) below it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from safe_invariance_env.errors import InvalidInputError
from safe_invariance_env.wrappers.loop_layout import (
    LATENCY_BINS,
    LATENCY_FLOOR,
    LATENCY_PER_DECADE,
)

#: Bins per decade of seconds, the lower edge of the first bin (s) and the bin count: the
#: bins span 0.1 µs … 10 s; shorter times fall into the first, longer into the last.
PER_DECADE, FLOOR, BINS = LATENCY_PER_DECADE, LATENCY_FLOOR, LATENCY_BINS
#: The relative width of a bin: a reported percentile is at most this much above the value.
RESOLUTION = 10.0 ** (1.0 / PER_DECADE) - 1.0


def bin_of(seconds: float) -> int:
    """The bin of a time in s (``shield_loop_kernels.record_shield_time`` is its twin)."""
    if not seconds > FLOOR:  # also NaN
        return 0
    return min(int(PER_DECADE * math.log10(seconds / FLOOR)), BINS - 1)


def upper_edge(index: int) -> float:
    """The upper edge of bin ``index``, s."""
    return FLOOR * 10.0 ** ((index + 1) / PER_DECADE)


class LatencyHistogram:
    """Counts of shield times per physics step (:data:`BINS` log bins) and their maximum.

    ``counts`` (int64) and ``largest`` (float64, one element) are the arrays the compiled
    env step writes into (``ShieldArrays.latency``, ``.latency_max``); keep them, do not
    rebind them.
    """

    def __init__(self) -> None:
        self.counts = np.zeros(BINS, dtype=np.int64)
        self.largest = np.zeros(1)

    def record(self, seconds: float) -> None:
        """One physics step's shield time, s."""
        self.counts[bin_of(seconds)] += 1
        self.largest[0] = max(self.largest[0], seconds)

    def clear(self) -> None:
        """Forget every time recorded (in place)."""
        self.counts[:] = 0
        self.largest[0] = 0.0

    def merge(self, other: LatencyHistogram) -> None:
        """Add ``other``'s times to these."""
        self.counts += other.counts
        self.largest[0] = max(self.largest[0], other.largest[0])

    def copy(self) -> LatencyHistogram:
        """A histogram with the same times, sharing no memory."""
        twin = LatencyHistogram()
        twin.merge(self)
        return twin

    @property
    def samples(self) -> int:
        """The number of physics steps recorded."""
        return int(self.counts.sum())

    def percentile(self, q: float) -> float:
        """The q-th percentile (0 < q ≤ 100) of the times, s, by nearest rank, as the upper
        edge of its bin (no larger than the maximum); NaN when nothing was recorded."""
        if not 0.0 < q <= 100.0:
            raise InvalidInputError(f"percentile: expected 0 < q <= 100, got {q!r}")
        total = self.samples
        if total == 0:
            return float("nan")
        rank = math.ceil(q / 100.0 * total)
        index = int(np.searchsorted(np.cumsum(self.counts), rank))
        return min(upper_edge(index), float(self.largest[0]))

    def summary(self) -> dict[str, Any]:
        """p50, p99 and max in µs, the sample count and the bins' relative resolution."""
        return {
            "p50_us": 1e6 * self.percentile(50.0),
            "p99_us": 1e6 * self.percentile(99.0),
            "max_us": 1e6 * float(self.largest[0]) if self.samples else float("nan"),
            "samples": self.samples,
            "resolution": RESOLUTION,
        }


def merged(histograms: Any) -> LatencyHistogram:
    """One histogram of all of ``histograms`` (an iterable; None entries skipped)."""
    total = LatencyHistogram()
    for histogram in histograms:
        if histogram is not None:
            total.merge(histogram)
    return total
