"""Human motion: sphere centres on minimum-jerk segments (Flash & Hogan 1985), or a replay.

A segment from A to B over T seconds follows, with s = (t − t₀)/T ∈ [0, 1],

    c(t) = A + (B − A)(10s³ − 15s⁴ + 6s⁵),
    ċ(t) = (B − A)/T · (30s² − 60s³ + 30s⁴),         peak 1.875 ‖B − A‖/T at s = ½,
    c̈(t) = (B − A)/T² · (60s − 180s² + 120s³),

so c, ċ, c̈ are exact (the shield needs ċ and c̈, eq. (46)). c̈ peaks at (10/√3)‖B − A‖/T².
Segment durations are the shortest that keep both peaks within the configured
``peak_speed`` and ``max_acceleration``; between segments the hand rests for a random pause.

Waypoints keep a vertical cylinder of radius ``keep_out_radius`` around the robot's base
axis free: every segment (not only its ends) stays at least ``keep_out_radius + radius``
from the axis, so the robot can always retreat there (Assumption 3(iv)).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env.core.validation import FieldCheck
from safe_invariance_env.errors import InvalidInputError, MissingFileError
from safe_invariance_env.shield.backends import kernels_of, use_compiled
from safe_invariance_env.type_aliases import FloatArray

_PANDA_KERNELS = ("safe_invariance_env.envs.panda_kernels", "env_substeps")
"""The compiled kernels this module runs (``compiled_module``)."""

#: max over s ∈ [0, 1] of |60s − 180s² + 120s³|, at s = (3 ± √3)/6: c̈ peaks at this · d/T².
_PEAK_ACCELERATION = 10.0 / np.sqrt(3.0)


@dataclass(frozen=True)
class HumanConfig:
    """Parameters of the moving human (units: m, m/s, s).

    Attributes:
        radii: radius of each sphere; the first is the hand (the paper's c_r = 0.4 m).
        offsets: fixed offset of each sphere centre from the hand centre, (S, 3).
        peak_speed: largest hand speed (ISO/TS 15066 uses 1.6 m/s for hand approach); a
            replayed recording must stay within it.
        max_acceleration: largest hand acceleration (m/s²): minimum-jerk segments are slowed
            to keep within it, a replayed recording must, and its run-in and run-out
            decelerate at it (see :class:`ReplayHuman`).
        min_speed_fraction: each segment's peak speed is drawn in [fraction, 1]·peak_speed.
        pause: (min, max) rest between segments.
        workspace_low, workspace_high: box the hand centre's waypoints are drawn from.
        keep_out_radius: free cylinder around the base axis (x = y = 0).
    """

    radii: tuple[float, ...] = (0.4,)
    offsets: tuple[tuple[float, float, float], ...] = ((0.0, 0.0, 0.0),)
    peak_speed: float = 1.0
    max_acceleration: float = 10.0
    min_speed_fraction: float = 0.5
    pause: tuple[float, float] = (0.0, 1.0)
    workspace_low: tuple[float, float, float] = (-0.9, -0.9, 0.0)
    workspace_high: tuple[float, float, float] = (1.3, 0.9, 1.2)
    keep_out_radius: float = 0.25

    def __post_init__(self) -> None:
        check = FieldCheck(self, "human.")
        radii = check.vector("radii", low=0.0, low_open=True, unit="m")
        check.rows("offsets", (len(radii), 3), unit="m")
        check.real("peak_speed", low=0.0, low_open=True, unit="m/s")
        check.real("max_acceleration", low=0.0, low_open=True, unit="m/s²")
        check.real("min_speed_fraction", low=0.0, high=1.0, low_open=True)
        check.interval("pause", low=0.0, unit="s")
        low = check.vector("workspace_low", 3, unit="m")
        high = check.vector("workspace_high", 3, unit="m")
        if not (np.asarray(low) < np.asarray(high)).all():
            raise InvalidInputError(
                f"human.workspace_low/workspace_high: expected low < high, got {low}, {high}"
            )
        check.real("keep_out_radius", low=0.0, unit="m")


class MinimumJerkHuman:
    """Sphere centres c(t), ċ(t), c̈(t) on random minimum-jerk segments (times in s)."""

    def __init__(
        self, config: HumanConfig, rng: np.random.Generator, start: ArrayLike | None = None
    ):
        self.config = config
        self.radii = np.asarray(config.radii, dtype=float)
        self.offsets = np.asarray(config.offsets, dtype=float)
        self._rng = rng
        self._low = np.asarray(config.workspace_low, dtype=float)
        self._high = np.asarray(config.workspace_high, dtype=float)
        # Every sphere, not only the hand, must stay clear of the cylinder.
        reach = self.radii + np.hypot(self.offsets[:, 0], self.offsets[:, 1])
        self._clearance = config.keep_out_radius + float(reach.max())
        first = self._waypoint() if start is None else np.asarray(start, dtype=float)
        # Segments: (t_start, duration, A, B); a pause is a segment with A == B.
        self._segments: list[tuple[float, float, FloatArray, FloatArray]] = []
        self._end_time = 0.0
        self._end_point = first
        self._last = 0
        self._cached_time = np.nan
        self._cached: tuple[FloatArray, FloatArray, FloatArray] = (first, first, first)
        self._compiled = use_compiled()
        self._table = np.zeros((0, 8))

    def segment_table(self) -> FloatArray:
        """The segments so far as rows (t₀ s, T s, A m (3), B m (3)); a new array whenever
        segments were added (the compiled env step reads it; do not modify)."""
        if self._table.shape[0] != len(self._segments):
            table = np.array([(t0, duration, *a, *b) for t0, duration, a, b in self._segments])
            self._table = table.reshape(-1, 8)
        return self._table

    def head_for(self, target: ArrayLike) -> None:
        """Make the next segment go to ``target`` (clipped to the allowed waypoints)."""
        point = np.clip(np.asarray(target, dtype=float), self._low, self._high)
        point = self._push_out(point)
        if self._segment_clear(self._end_point, point):
            self._append_move(point)

    def __call__(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(c, ċ, c̈) of every sphere at time t: arrays of shape (S, 3) (read-only)."""
        if t == self._cached_time:  # the shield and the telemetry ask for the same instant
            return self._cached
        self._cached_time = t
        self._cached = self._evaluate(t)
        return self._cached

    def _evaluate(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        while self._end_time <= t:
            self._extend()
        k = self._last if self._segments[self._last][0] <= t else 0
        while self._segments[k][0] + self._segments[k][1] <= t:
            k += 1
        self._last = k
        t0, duration, a, b = self._segments[k]
        if self._compiled:
            out = tuple(np.empty((3, *self.offsets.shape)))
            kernels_of(*_PANDA_KERNELS).minimum_jerk(t, t0, duration, a, b, self.offsets, *out)
        else:
            out = self._segment_numpy(t, t0, duration, a, b)
        for array in out:
            array.flags.writeable = False
        return out

    def _segment_numpy(
        self, t: float, t0: float, duration: float, a: FloatArray, b: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(c, ċ, c̈) of every sphere at time t on the segment a → b (module docstring)."""
        s = (t - t0) / duration
        delta = b - a
        hand = a + delta * (s**3 * (10 - 15 * s + 6 * s * s))
        speed = delta * (s * s * (30 - 60 * s + 30 * s * s) / duration)
        accel = delta * (s * (60 - 180 * s + 120 * s * s) / duration**2)
        count = self.radii.size
        return (
            hand + self.offsets,
            np.repeat(speed[None], count, axis=0),
            np.repeat(accel[None], count, axis=0),
        )

    def _extend(self) -> None:
        pause = self._rng.uniform(*self.config.pause)
        if pause > 0:
            self._segments.append((self._end_time, pause, self._end_point, self._end_point))
            self._end_time += pause
        for _ in range(100):
            point = self._waypoint()
            if self._segment_clear(self._end_point, point):
                break
        else:  # no clear straight segment found: stay (still a valid motion)
            point = self._end_point
        self._append_move(point)

    def _append_move(self, point: FloatArray) -> None:
        distance = float(np.linalg.norm(point - self._end_point))
        peak = self.config.peak_speed * self._rng.uniform(self.config.min_speed_fraction, 1.0)
        # Peak speed 1.875 d/T and peak acceleration (10/√3) d/T² both within the bounds.
        reach = _PEAK_ACCELERATION * distance / self.config.max_acceleration
        duration = max(1.875 * distance / peak, float(np.sqrt(reach)), 0.05)
        self._segments.append((self._end_time, duration, self._end_point, point))
        self._end_time += duration
        self._end_point = point

    def _waypoint(self) -> FloatArray:
        for _ in range(1000):
            point = self._rng.uniform(self._low, self._high)
            if np.hypot(point[0], point[1]) >= self._clearance:
                return point
        raise InvalidInputError(
            "human workspace: no waypoint lies outside the base keep-out cylinder "
            f"(radius {self._clearance:.2f} m incl. the sphere radius); enlarge the workspace"
        )

    def _push_out(self, point: FloatArray) -> FloatArray:
        radial = np.hypot(point[0], point[1])
        if radial >= self._clearance:
            return point
        direction = point[:2] / radial if radial > 1e-9 else np.array([1.0, 0.0])
        return np.array([*(direction * self._clearance), point[2]])

    def _segment_clear(self, a: FloatArray, b: FloatArray) -> bool:
        """The horizontal projection of segment a→b stays outside the keep-out cylinder."""
        d = b[:2] - a[:2]
        length2 = float(d @ d)
        s = 0.0 if length2 < 1e-12 else float(np.clip(-(a[:2] @ d) / length2, 0.0, 1.0))
        return bool(np.linalg.norm(a[:2] + s * d) >= self._clearance - 1e-9)


class ReplayHuman:
    """Replay a recorded hand trajectory from a CSV with columns time, x, y, z (s, m).

    c, ċ and c̈ come from one natural cubic spline through the samples (scipy), so the
    derivatives are exactly those of the replayed c. A recording may start and end in
    motion: before the first sample the hand runs in from rest, and after the last it runs
    out to rest, each at the constant deceleration ``max_acceleration`` along its velocity
    there (c continuous with ċ; c̈ bounded by ``max_acceleration``), so c, ċ, c̈ stay
    consistent with each other at every time. A recording whose spline moves faster than
    ``max_speed`` or accelerates more than ``max_acceleration`` (as noisy motion capture
    does between samples) is refused: smooth or resample it first.
    """

    def __init__(
        self,
        path: str | Path,
        radii: ArrayLike,
        offsets: ArrayLike | None = None,
        *,
        max_speed: float = HumanConfig.peak_speed,
        max_acceleration: float = HumanConfig.max_acceleration,
    ):
        from scipy.interpolate import CubicSpline

        file = Path(path)
        if not file.is_file():
            raise MissingFileError(f"human trajectory CSV not found: {file}")
        with file.open() as handle:
            rows = [row for row in csv.reader(handle) if row and not row[0].startswith("#")]
        if rows and not _is_number(rows[0][0]):
            rows = rows[1:]
        data = np.array(rows, dtype=float)
        if data.ndim != 2 or data.shape[1] != 4 or data.shape[0] < 4:
            raise InvalidInputError(
                f"{file.name}: expected >= 4 rows of time, x, y, z; got shape {data.shape}"
            )
        if not np.isfinite(data).all():
            raise InvalidInputError(f"{file.name}: expected finite numbers, got NaN or inf")
        if not (np.diff(data[:, 0]) > 0).all():
            raise InvalidInputError(f"{file.name}: expected strictly increasing times")
        self.radii = np.atleast_1d(np.asarray(radii, dtype=float))
        self.offsets = (
            np.zeros((self.radii.size, 3)) if offsets is None else np.asarray(offsets, dtype=float)
        )
        self._spline = CubicSpline(data[:, 0], data[:, 1:], bc_type="natural", extrapolate=False)
        self._t0, self._t1 = data[0, 0], data[-1, 0]
        self.max_speed, self.max_acceleration = float(max_speed), float(max_acceleration)
        speed, accel = self._recorded_extremes(data[:, 0])
        # 1e-9 relative: the spline of a motion at exactly the bound may round above it.
        if speed > self.max_speed * (1 + 1e-9) or accel > self.max_acceleration * (1 + 1e-9):
            raise InvalidInputError(
                f"{file.name}: the recording reaches {speed:.4g} m/s and {accel:.4g} m/s², "
                f"expected at most max_speed = {self.max_speed:g} m/s and max_acceleration = "
                f"{self.max_acceleration:g} m/s² (human.peak_speed, human.max_acceleration); "
                "smooth or resample the recording, or declare larger bounds"
            )
        self._start, self._end = self._edge(self._t0), self._edge(self._t1)

    def _recorded_extremes(self, times: FloatArray) -> tuple[float, float]:
        """Largest ‖ċ‖ and ‖c̈‖ of the spline between the first and last sample.

        c̈ is linear between samples, so ‖c̈‖ peaks at a sample; ‖ċ‖ (quadratic per axis)
        is taken at the samples and 16 points inside every interval.
        """
        inside = np.linspace(0.0, 1.0, 18)[1:-1]
        dense = np.concatenate(
            [times, (times[:-1, None] + np.diff(times)[:, None] * inside).ravel()]
        )
        speed = float(np.linalg.norm(self._spline(dense, 1), axis=1).max())
        accel = float(np.linalg.norm(self._spline(times, 2), axis=1).max())
        return speed, accel

    def _edge(self, t_edge: float) -> tuple[float, FloatArray, FloatArray]:
        """(run duration s, c, ċ) at the first or last sample."""
        velocity = self._spline(t_edge, 1)
        duration = float(np.linalg.norm(velocity)) / self.max_acceleration
        return duration, self._spline(t_edge), velocity

    def __call__(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(c, ċ, c̈) of every sphere at time t (s): arrays of shape (S, 3)."""
        if self._t0 <= t <= self._t1:
            hand, speed, accel = self._spline(t), self._spline(t, 1), self._spline(t, 2)
        else:
            (duration, edge, velocity), tau = (
                (self._start, self._t0 - t) if t < self._t0 else (self._end, t - self._t1)
            )
            # Along ±τ from the edge: ċ falls linearly from the edge velocity to 0 in duration.
            tau = min(tau, duration)
            sign = 1.0 if t > self._t1 else -1.0
            rate = velocity / duration if duration > 0 else np.zeros(3)
            hand = edge + sign * (velocity * tau - 0.5 * rate * tau * tau)
            speed = velocity - rate * tau
            moving = tau < duration
            accel = -sign * rate if moving else np.zeros(3)
        count = self.radii.size
        return hand + self.offsets, np.tile(speed, (count, 1)), np.tile(accel, (count, 1))


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
