"""The shield's part of an env's compiled env step (a
:class:`~safe_invariance_env.wrappers.stepping.ShieldLoop`).

When the env's env step has a compiled twin (``Shieldable.compiled_step_for``) and every
piece of the shield step is compiled, :class:`CompiledShieldLoop` hands the env the
arrays its compiled loop runs the shield on — the compiled shield's workspace, the premise
monitor's state and the telemetry arrays — and finishes in Python the physics steps the
kernels leave to it (the slack-QP fallback, a Python solver, the reference).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from safe_invariance_env.shield.backends import compiled_module
from safe_invariance_env.shield.compiled.layout import STATUS
from safe_invariance_env.shield.step import ShieldStep
from safe_invariance_env.wrappers.loop_layout import (
    BREAK_REASONS,
    SAFETY_INTS,
    SAFETY_REALS,
    SI,
    SR,
    ShieldArrays,
    no_safety_arrays,
)
from safe_invariance_env.wrappers.shieldable import Shieldable
from safe_invariance_env.wrappers.stepping import JointMotors, checked_torque
from safe_invariance_env.wrappers.telemetry import EnvStepTelemetry

if TYPE_CHECKING:
    from safe_invariance_env.wrappers.invariance_shield import InvarianceShield

_LOOP_KERNELS = ("safe_invariance_env.wrappers.shield_loop_kernels", "humans_within_bounds")
"""The compiled kernels this module runs (``compiled_module``)."""


class CompiledShieldLoop:
    """The shield's part of PandaHuman-v0's compiled env step (a
    :class:`~safe_invariance_env.wrappers.stepping.ShieldLoop`): the compiled shield's
    workspace, the premise monitor's state and the telemetry the loop accumulates for
    :meth:`InvarianceShield.step`."""

    def __init__(self, wrapper: InvarianceShield, target: Shieldable, human: int) -> None:
        compiled, premises = wrapper.shield._compiled, wrapper.premises
        assert compiled is not None
        self.compiled, self.torque_filter = compiled, wrapper._filter
        self.wrapper = wrapper
        self.motors: JointMotors = target.joint_motors
        nv = target.model.nv
        self.ints = np.zeros(len(SI), dtype=np.int64)
        self.reals = np.zeros(len(SR))
        # The telemetry an env step starts from, copied in by ``begin``.
        self._ints_start, self._reals_start = self.ints.copy(), self.reals.copy()
        self._ints_start[SI.first_infeasible] = self._ints_start[SI.first_break] = -1
        self._ints_start[SI.clock] = time.CLOCK_MONOTONIC
        self._reals_start[SR.phi_max] = -np.inf
        self._reals_start[SR.disturbance] = premises.disturbance_bound
        self._reals_start[SR.force_bound] = premises.force_bound
        self.binding_mask = np.zeros(compiled.ws.rows, dtype=np.int64)
        spheres = np.array([span.start for _, span, _ in compiled._sphere_blocks], dtype=np.int64)
        self._arrays = {
            "spec": compiled.spec,
            "consts": compiled.consts,
            "work": compiled.work,
            "iwork": compiled.iwork,
            "sphere_first": spheres,
            "binding": self.binding_mask,
            "dofs": premises.dofs.astype(np.int64),
            "friction": premises.friction,
            "external_budget": premises.external_budget,
            "mass": premises.mass,
            "momentum": premises.momentum,
            "position": premises.position,
            "qpos_index": premises.qpos_index.astype(np.int64),
            "bounds": premises.bounds,
            "previous_time": premises.previous_time,
            "previous": premises.previous,
            "timespec": np.zeros(2, dtype=np.int64),
            "jac": np.zeros((3, nv)),
            "jac_rotation": np.zeros((3, nv)),
            "ints": self.ints,
            "reals": self.reals,
        }
        self._arrays.update(self._safety_arrays(wrapper))
        self.latency = wrapper.telemetry.latency  # the kernels count into its arrays
        self._arrays["latency"] = self.latency.counts
        self._arrays["latency_max"] = self.latency.largest
        self._arrays["exact"] = np.array([compiled.checks_exact_chain], dtype=np.int64)
        self._arrays["human_next"] = np.zeros((3, human, 3))
        self.ran = False
        self._fallback: tuple[int, ShieldStep] | None = None
        self._shield_arrays: ShieldArrays | None = None

    def _safety_arrays(self, wrapper: InvarianceShield) -> dict[str, np.ndarray]:
        """The shield's safety accounting of an env that reports none of its own."""
        safety = wrapper.telemetry.safety
        if safety is None:
            return no_safety_arrays()
        return {
            "safety_room": safety.room,
            "safety_keep_out": safety.keep_out.astype(np.int64),
            "safety_spheres": safety.spheres.astype(np.int64),
            "safety_ints": np.zeros(len(SAFETY_INTS), dtype=np.int64),
            "safety_reals": np.zeros(len(SAFETY_REALS)),
        }

    @classmethod
    def of(cls, wrapper: InvarianceShield, target: Shieldable) -> CompiledShieldLoop | None:
        """The loop part for ``wrapper`` on ``target``, or None if its physics steps must run
        in Python: an env whose env step has no compiled twin for these spheres
        (``Shieldable.compiled_step_for``), the numpy backend, rows computed in Python
        (``FunctionConstraint``) or a Theorem 3 row, ``exact_chain`` where the compiled
        backend checks it in Python (or with a Δt not the env's), or no POSIX clock for
        the solve time."""
        compiled = wrapper.shield._compiled
        if (
            compiled_module(*_LOOP_KERNELS) is None
            or compiled is None
            or not compiled._one_call
            or compiled._mujoco is None
            or compiled._mujoco.model is not target.model
            or not hasattr(time, "clock_gettime")
        ):
            return None
        if wrapper.shield.exact_chain and not (
            compiled.checks_exact_chain and compiled._dt == target.model.opt.timestep
        ):
            return None
        spheres = [constraint for constraint, _, _ in compiled._sphere_blocks]
        human = target.compiled_step_for(spheres, wrapper.premises.spheres)
        return None if human is None else cls(wrapper, target, human)

    def report(self, telemetry: EnvStepTelemetry) -> None:
        """The env step's telemetry from the loop's arrays (what the Python loop records)."""
        bits = int(self.ints[SI.broken])
        broken = {reason for bit, reason in BREAK_REASONS if bits & bit} if bits else set()
        telemetry.take_loop(
            self.ints.tolist(), self.reals.tolist(), self.binding_mask, broken,
            self.compiled._tau_no.copy(), self.compiled._tau.copy(),
        )  # fmt: skip
        if telemetry.safety is not None:
            ints, reals = self._arrays["safety_ints"], self._arrays["safety_reals"]
            telemetry.safety.take(
                int(ints[SAFETY_INTS.violations]),
                int(ints[SAFETY_INTS.limit_violations]),
                int(ints[SAFETY_INTS.first_violation]),
                float(reals[SAFETY_REALS.min_distance]),
                float(reals[SAFETY_REALS.h_max]),
            )

    def begin(self) -> ShieldArrays:
        """The arrays for the env's compiled env step, telemetry zeroed (an env step starts)."""
        self.ints[:] = self._ints_start
        self.reals[:] = self._reals_start
        self.binding_mask[:] = 0
        safety_ints, safety_reals = self._arrays["safety_ints"], self._arrays["safety_reals"]
        safety_ints[:] = (0, 0, -1)
        safety_reals[:] = (np.inf, -np.inf)
        self._fallback = None
        self.ran = True
        compiled = self.compiled
        handles, (qpos, site_xpos, xpos) = compiled.chain_scratch()  # anew for a copied shield
        arrays = self._shield_arrays
        if arrays is None or arrays.scratch_qpos is not qpos:
            live = compiled._mujoco.live_data if compiled._mujoco is not None else None
            arrays = self._shield_arrays = ShieldArrays(
                **self._arrays, scratch_handles=handles, scratch_qpos=qpos,
                scratch_site_xpos=site_xpos, scratch_xpos=xpos,
                scratch_live_qpos=np.zeros(0) if live is None else live.qpos,
            )  # fmt: skip
        return arrays

    def fallback(self, substep: int, t: float) -> None:
        """The shield step the kernel left to Python (``CompiledShield._finish``: slack-QP
        fallback, a Python solver or the reference), written back where the loop reads
        τ_c, ‖τ_c − τ_no‖, max Φ, the binding rows and the feasibility."""
        compiled = self.compiled
        status = int(self.ints[SI.status])
        start = time.perf_counter()
        step = compiled._finish(
            status, None, t, compiled._tau_no.copy(), compiled._tau_ext.copy(), None, start
        )
        compiled._tau[:] = checked_torque(step.tau, self.motors)
        compiled._y[:] = step.y  # the safety accounting reads this step's rows, as in Python
        compiled._telemetry[:] = (step.correction_norm, step.phi_max)
        rows = step.active_rows
        compiled._active_rows[: rows.size] = rows
        compiled._status[STATUS.binding] = rows.size
        self.ints[SI.feasible] = step.feasible
        if not step.feasible:
            self.wrapper.telemetry.record_given_up(step.control.solution.unmet_rows)
            if self.wrapper.on_infeasible is not None:
                self.wrapper.on_infeasible(t, step, compiled._tau_ext.copy())
        if step.preferences_relaxed.size:
            self.wrapper.telemetry.record_preferences(step.preferences_relaxed)
        elapsed = time.clock_gettime(time.CLOCK_MONOTONIC) - self.reals[SR.step_start]
        self.reals[SR.solve_time] += elapsed
        self.reals[SR.last_time] = elapsed
        self.latency.record(elapsed)
        self._fallback = (substep, step)
        if step.python_reason is not None:
            self.wrapper.telemetry.note_python(step.python_reason)

    def last_step(self) -> ShieldStep:
        """The ShieldStep of the env step's last physics step."""
        compiled = self.compiled
        frames = int(self.ints[SI.steps])
        if self._fallback is not None and self._fallback[0] == frames - 1:
            return self._fallback[1]
        status = int(self.ints[SI.status])
        tau_no, tau_ext = compiled._tau_no.copy(), compiled._tau_ext.copy()
        step = compiled._finish(status, None, np.nan, tau_no, tau_ext, None, 0.0)
        step.solve_time = float(self.reals[SR.last_time])
        return step
