"""Random pushes on robot links: Poisson arrivals, smooth force profiles (N, s).

Each push applies a world-frame force F(t) = f̂ · F_max · ½(1 − cos(2π (t − t₀)/T)) for
t ∈ [t₀, t₀ + T] at a link's centre of mass: it rises from and falls back to zero with a
continuous derivative (Assumption 3-style smoothness). Arrivals form a Poisson process of
rate λ; pushes do not overlap (the next arrival is drawn after the current push ends).
A ``schedule`` replaces the random arrivals by given pushes (the paper's experiment).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safe_invariance_env.core.validation import FieldCheck, InvalidInputError, shown
from safe_invariance_env.type_aliases import FloatArray


@dataclass(frozen=True)
class PushConfig:
    """Push process parameters.

    Attributes:
        rate: mean pushes per second (0 disables pushes).
        magnitude: (min, max) peak force in N.
        duration: (min, max) push duration in s.
        bodies: links that may be pushed (one drawn per push).
        measured: expose the push as measured external torque (a simulated F/T sensor).
        schedule: fixed pushes (t₀ s, T s, F_x, F_y, F_z N peak) on ``bodies[0]``, in time
            order and not overlapping; when given, ``rate`` is ignored.
    """

    rate: float = 0.3
    magnitude: tuple[float, float] = (10.0, 40.0)
    duration: tuple[float, float] = (0.2, 1.0)
    bodies: tuple[str, ...] = ("hand",)
    measured: bool = True
    schedule: tuple[tuple[float, float, float, float, float], ...] = ()

    def __post_init__(self) -> None:
        check = FieldCheck(self, "pushes.")
        check.real("rate", low=0.0, unit="pushes/s")
        check.interval("magnitude", low=0.0, unit="N")
        check.interval("duration", low=0.0, low_open=True, unit="s")
        check.names("bodies", "link names")
        check.boolean("measured")
        if not _valid_schedule(self.schedule):
            raise InvalidInputError(
                "pushes.schedule: expected rows of (t0, duration > 0, fx, fy, fz) in time "
                f"order, not overlapping; got {shown(self.schedule)}"
            )
        if len(self.schedule):
            check.rows("schedule", (None, 5))


def _valid_schedule(schedule: object) -> bool:
    try:
        rows = np.asarray(schedule, dtype=float)
    except (TypeError, ValueError):  # ragged or not numbers
        return False
    if rows.shape == (0,):  # no scheduled pushes
        return True
    return bool(
        rows.ndim == 2
        and rows.shape[1] == 5
        and np.isfinite(rows).all()
        and (rows[:, 1] > 0).all()
        and (rows[1:, 0] >= rows[:-1, 0] + rows[:-1, 1]).all()
    )


class PushProcess:
    """Samples pushes lazily as time advances; :meth:`force` gives the active one."""

    def __init__(self, config: PushConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng
        self._start = self._end = 0.0
        self._peak = np.zeros(3)
        self.body = config.bodies[0]
        self._fixed = [np.asarray(row, dtype=float) for row in config.schedule]
        self._schedule(0.0)

    def _schedule(self, after: float) -> None:
        if self.config.schedule:
            if not self._fixed:
                self._start = self._end = np.inf
                return
            t0, duration, *peak = self._fixed.pop(0)
            self._start, self._end, self._peak = t0, t0 + duration, np.asarray(peak)
            return
        if self.config.rate == 0:
            self._start = self._end = np.inf
            return
        self._start = after + self._rng.exponential(1.0 / self.config.rate)
        self._end = self._start + self._rng.uniform(*self.config.duration)
        direction = self._rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        self._peak = direction * self._rng.uniform(*self.config.magnitude)
        self.body = self.config.bodies[int(self._rng.integers(len(self.config.bodies)))]

    def force(self, t: float) -> FloatArray | None:
        """World-frame force (3,) on :attr:`body` at time t, or None when no push acts."""
        while t >= self._end:
            self._schedule(self._end)
        if t < self._start:
            return None
        phase = (t - self._start) / (self._end - self._start)
        return self._peak * (0.5 * (1.0 - np.cos(2.0 * np.pi * phase)))
