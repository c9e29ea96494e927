"""What an :class:`~safe_invariance_env.wrappers.InvarianceShield` reports for one env step.

:class:`EnvStepTelemetry` accumulates, over the physics steps of an env step, what the
shield did (corrections, Φ, binding rows, infeasible steps and what their fallback kept),
the premise breaks the monitors saw, which path ran (compiled or Python, and why), and —
for an env that reports none of its own — the safety of the true constraints
(:class:`~safe_invariance_env.wrappers.constraint_safety.ConstraintSafety`). Both physics
loops feed it: the Python one physics step by physics step (:meth:`record`), the compiled
one from its telemetry arrays at the end (:meth:`take_loop`).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from safe_invariance_env.constraints.base import (
    EXTRA_ROW_PRIORITY,
    PRIORITY_LEVELS,
    ConstraintSet,
)
from safe_invariance_env.shield.step import ShieldStep
from safe_invariance_env.type_aliases import FloatArray, IntArray
from safe_invariance_env.wrappers.constraint_safety import ConstraintSafety
from safe_invariance_env.wrappers.latency import LatencyHistogram
from safe_invariance_env.wrappers.loop_layout import SI, SR

#: ‖τ_c − τ_no‖ (N·m) above which a physics step counts as corrected.
CORRECTED = 1e-9


class EnvStepTelemetry:
    """The telemetry of one env step (see the module docstring).

    Args:
        constraints: the shield's stacked constraints (labels, priorities).
        joints: the number of controlled joints.
        numpy_backend: the shield runs the numpy backend (every env step reports "numpy").
        safety: the true-constraint accounting, for an env that reports none; else None.
        warn_python: warn once per reason when a physics step runs in Python.
    """

    def __init__(
        self,
        constraints: ConstraintSet,
        joints: int,
        *,
        numpy_backend: bool,
        safety: ConstraintSafety | None,
        warn_python: bool,
    ) -> None:
        self.constraints = constraints
        self.joints = joints
        self.numpy_backend = numpy_backend
        self.safety = safety
        self.warn_python = warn_python
        self._python_told: set[str] = set()
        self.latency = LatencyHistogram()  # over the env's life, not one env step
        self.begin()

    def begin(self) -> None:
        """An env step starts: everything but the reasons already told is zero."""
        self.steps = self.active = self.infeasible = 0
        self.first_infeasible = -1
        self.correction, self.phi_max, self.time = 0.0, -np.inf, 0.0
        self.feasible = True
        self.broken: set[str] = set()
        self.first_break = -1
        self.binding: set[int] = set()
        self.given_up: set[int] = set()
        self.preference_steps = 0
        self.preferences: set[int] = set()
        self.ran_python = self.numpy_backend
        self.first_given_up_level = len(PRIORITY_LEVELS) + 1
        self.tau_nominal = self.tau = np.zeros(self.joints)
        self.last_step: ShieldStep | None = None
        if self.safety is not None:
            self.safety.begin()

    # -- per physics step ----------------------------------------------------------------

    def record(self, step: ShieldStep) -> None:
        """One physics step of the Python loop."""
        correction = step.correction_norm
        self.steps += 1
        self.active += correction > CORRECTED
        self.correction = max(self.correction, correction)
        self.phi_max = max(self.phi_max, step.phi_max)
        self.feasible &= step.feasible
        if not step.feasible:
            if not self.infeasible:
                self.first_infeasible = self.steps - 1
            self.infeasible += 1
            self.record_given_up(step.control.solution.unmet_rows)
        if step.preferences_relaxed.size:
            self.record_preferences(step.preferences_relaxed)
        self.time += step.solve_time
        self.latency.record(step.solve_time)
        if step.active_rows.size:
            self.binding.update(step.active_rows.tolist())
        self.tau_nominal, self.tau = step.tau_nominal, step.tau
        self.last_step = step
        if step.python_reason is not None:
            self.note_python(step.python_reason)
        if self.safety is not None and self.steps > 1:  # the state the previous step ended in
            self.safety.record(self.steps - 2, step.y)

    def record_given_up(self, unmet_rows: IntArray) -> None:
        """The rows a prioritised fallback gave up, and the most important level among them."""
        rows = unmet_rows[unmet_rows >= 0]
        self.given_up.update(rows.tolist())
        level = EXTRA_ROW_PRIORITY if rows.size < unmet_rows.size else len(PRIORITY_LEVELS) + 1
        if rows.size:
            level = min(level, int(self.constraints.priorities[rows].min()))
        self.first_given_up_level = min(self.first_given_up_level, level)

    def record_preferences(self, rows: IntArray) -> None:
        """A step whose fallback relaxed the preference rows ``rows``."""
        self.preference_steps += 1
        self.preferences.update(rows.tolist())

    def record_breaks(self, substep: int, reasons: Sequence[str]) -> None:
        """Premises ``reasons`` broke at physics step ``substep``."""
        if reasons:
            self.broken.update(reasons)
            if self.first_break < 0:
                self.first_break = substep

    def note_python(self, reason: str) -> None:
        """A physics step ran (partly) in Python for ``reason``: the env step reports
        ``shield_backend == "numpy"``, and a new reason is warned about once."""
        self.ran_python = True
        if reason in self._python_told:
            return
        self._python_told.add(reason)
        if self.warn_python:
            warnings.warn(
                f"InvarianceShield: physics steps run in Python, not compiled: {reason} "
                "(info['shield_backend'] says which path each env step took)",
                RuntimeWarning,
                stacklevel=4,
            )

    @property
    def python_reasons(self) -> tuple[str, ...]:
        """Every reason a physics step ran in Python, so far (sorted)."""
        return tuple(sorted(self._python_told))

    def take_loop(self, ints: Sequence[int], reals: Sequence[float], binding: IntArray,
                  broken: set[str], tau_nominal: FloatArray, tau: FloatArray) -> None:  # fmt: skip
        """What :meth:`record` and :meth:`record_breaks` would have kept, from a compiled env
        step's integer and real telemetry (fields ``loop_layout.SI``, ``SR``), binding-row
        mask and premise breaks."""
        self.steps, self.active = ints[SI.steps], ints[SI.active]
        self.infeasible = ints[SI.infeasible]
        self.first_infeasible = ints[SI.first_infeasible]
        self.feasible = self.infeasible == 0
        self.correction, self.phi_max = reals[SR.correction], reals[SR.phi_max]
        self.time = reals[SR.solve_time]
        self.binding = set(np.flatnonzero(binding).tolist())
        self.broken = broken
        self.first_break = ints[SI.first_break]
        self.tau_nominal, self.tau = tau_nominal, tau

    # -- the env step's info ----------------------------------------------------------------

    def fallback_level(self) -> str | None:
        """The least important level every fallback of the env step kept entirely."""
        if not self.infeasible:
            return None
        held = min(self.first_given_up_level, len(PRIORITY_LEVELS))
        return PRIORITY_LEVELS[held - 1] if held else "none"

    def info(self, timing: bool) -> dict[str, Any]:
        """The env step's ``info`` keys (the wrapper's module docstring lists them)."""
        labels = self.constraints.labels
        info: dict[str, Any] = {
            "shield_active": self.active / max(self.steps, 1),
            "correction_norm": self.correction,
            "phi_max": self.phi_max,
            "active_rows": sorted(labels[i] for i in self.binding if i >= 0),
            "feasible": self.feasible,
            "infeasible_steps": self.infeasible,
            "first_infeasible_substep": self.first_infeasible,
            "fallback_level": self.fallback_level(),
            "rows_given_up": sorted(labels[i] for i in self.given_up),
            "preference_steps": self.preference_steps,
            "preferences_relaxed": sorted(labels[i] for i in self.preferences),
            "tau_nominal": self.tau_nominal,
            "shield_backend": "numpy" if self.ran_python else "compiled",
            "premise_ok": not self.broken,
            "premise_broken": sorted(self.broken),
            "first_premise_break_substep": self.first_break,
        }
        if timing:
            info["solve_time_us"] = 1e6 * self.time / max(self.steps, 1)
        return info
