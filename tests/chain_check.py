"""Lemma 2's invariant on the exact discrete chain of every shield row (test helper)."""

from __future__ import annotations

from collections import Counter

import numpy as np

from safe_invariance_env.shield.torque_shield import TorqueShield


class ExactChainCheck:
    """Wraps ``shield.from_data``: after each feasible physics step, the exact chain velocity
    w_{k+1} = (y_{k+1} − y_k)/Δt of every row and Φ(y_{k+1}, w_{k+1}) (Φ = y for degree 1).

    ``counts``: ``steps`` checked, ``phi > 0`` and ``y > 0`` (steps where some row's Φ or y
    exceeded ``tolerance``); ``worst``: the largest Φ and y seen. Call :meth:`episode` at
    every reset (the chain has no previous sample then).
    """

    def __init__(self, shield: TorqueShield, tolerance: float = 1e-9) -> None:
        self.g = np.abs(shield.gamma)
        self.second_order = shield.controller.relative_degree == 2
        self.dt, self.tolerance = shield.dt, tolerance
        self.counts: Counter[str] = Counter()
        self.worst = {"phi": -np.inf, "y": -np.inf}
        self._previous: tuple[float, np.ndarray, bool] | None = None
        solve = shield.from_data

        def checked(data, tau_nominal, tau_external=None):
            step = solve(data, tau_nominal, tau_external)
            self._check(float(data.time), step.rows.y.copy(), step.feasible)
            return step

        shield.from_data = checked

    def episode(self) -> None:
        self._previous = None

    def _check(self, t: float, y: np.ndarray, feasible: bool) -> None:
        previous = self._previous
        self._previous = (t, y, feasible)
        if previous is None or abs(t - self.dt - previous[0]) > 1e-9 or not previous[2]:
            return
        w = (y - previous[1]) / self.dt
        phi = np.where(self.second_order & (w > 0), y + w * w / (2 * self.g), y)
        self.counts["steps"] += 1
        self.counts["phi > 0"] += bool((phi > self.tolerance).any())
        self.counts["y > 0"] += bool((y > self.tolerance).any())
        self.worst["phi"] = max(self.worst["phi"], float(phi.max()))
        self.worst["y"] = max(self.worst["y"], float(y.max()))
