"""Exact simulation of the linearised row y^(r) = z under a zero-order hold (test helper)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from safe_invariance_env.core.invariance import corrective_pseudo_input, invariance_function


def held_step(
    y: float, ydot: float, z: float, dt: float, degree: int
) -> tuple[float, float, float]:
    """Advance one hold interval exactly; also return the largest y inside the interval."""
    if degree == 1:
        y_next = y + z * dt
        return y_next, 0.0, max(y, y_next)
    y_next = y + ydot * dt + 0.5 * z * dt * dt
    ydot_next = ydot + z * dt
    peak = max(y, y_next)
    if z < 0.0 < ydot and -ydot / z < dt:  # turning point inside the interval
        peak = max(peak, y - ydot * ydot / (2.0 * z))
    return y_next, ydot_next, peak


def simulate_chain(
    y0: float,
    ydot0: float,
    gamma: float,
    degree: int,
    mode: str,
    dt: float,
    steps: int,
    choose: Callable[[float, int], float],
) -> dict[str, np.ndarray]:
    """Run the law for ``steps`` samples; ``choose(z_c, k)`` picks the applied z ≤ z_c.

    In paper mode rows outside the active set have z_c = +inf; ``choose`` then receives
    +inf and must return a finite nominal input.
    """
    y, ydot = y0, ydot0
    ys, ydots, peaks, phis, zs = [], [], [], [], []
    for k in range(steps):
        z_nominal = choose(np.inf, k)
        bound = corrective_pseudo_input(
            [y], [ydot], [gamma], [degree], mode=mode, dt=dt, z_nominal=[z_nominal]
        )
        z_c = float(bound.z_max[0])
        z = choose(z_c, k) if np.isfinite(z_c) else z_nominal
        assert z <= z_c
        phis.append(float(bound.phi[0]))
        ys.append(y)
        ydots.append(ydot)
        zs.append(z)
        y, ydot, peak = held_step(y, ydot, z, dt, degree)
        peaks.append(peak)
    phis.append(float(invariance_function([y], [ydot], [gamma], [degree])[0]))
    ys.append(y)
    ydots.append(ydot)
    return {
        "y": np.array(ys),
        "ydot": np.array(ydots),
        "phi": np.array(phis),
        "peak": np.array(peaks),
        "z": np.array(zs),
    }
