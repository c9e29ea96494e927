"""Runtime monitors for the premises of the shield's guarantee, checked every physics step.

The guarantee (``docs/guarantee.md``) holds while these premises hold; each reason below
names one that can be checked against the running simulation. The shield reports a
break, it never hides one:

``"infeasible"``
    The torque problem (36) had no solution within the torque box (Assumption 6).
``"human_acceleration"``
    A monitored sphere centre (``MovingSpheres`` with declared ``max_speed`` /
    ``max_acceleration``) moved faster or accelerated more than declared, or jumped
    between physics steps: ‖ċ(t) − ċ(t − Δt)‖ > a_max Δt or
    ‖c(t) − c(t − Δt) − Δt ċ(t − Δt)‖ > ½ a_max Δt² (what a bounded c̈ allows).
``"human_in_cylinder"``
    A sphere of a ``MovingSpheres`` that declares a ``free_cylinder`` = (x, y, R) came
    nearer the cylinder's axis than R + its radius: the points an ``InsideCylinder``
    keeps inside it are no longer clear of it (docs/guarantee.md §5).
``"human_prediction"``
    A sphere centre one physics step ahead, as the exact-chain check took it
    (``MovingSpheres(..., prediction="model")`` asks ``centers(t + Δt)``), was not where
    ``centers`` put it when that time came — P5′ broken, e.g. a sensor that returns the
    present whatever time it is asked for (use ``prediction="measured"`` for one).
    Reported at the physics step whose check trusted it.
``"external_torque"``
    External joint torque the shield was not told about — the simulator's applied forces
    (``qfrc_applied`` and ``xfrc_applied`` mapped by Jᵀ) minus the measured τ_ext — larger
    than the declared bound δ (``disturbance_bound``, ‖·‖₂ in N·m).
``"external_torque_budget"``
    A measured external joint torque above what the torque box is certified to carry
    beside the rows, |τ_ext,j| > T_j for some controlled joint j (``external_torque_budget``,
    N·m; P4's push budget, ``evaluation.braking_budget.certified_push``): a push harder
    than the design holds, reported before P4 itself may break.
``"contact"``
    MuJoCo's constraint solver put force on a controlled joint during the physics step
    (``qfrc_constraint``: contacts, joint-range and tendon-limit stops, equality
    constraints switched on at run time) beyond the friction-loss bound b_j the shield
    allows for (``wrappers.model_audit.friction_bound``; 0 without friction loss): forces
    the robot model does not predict.
``"unmodelled_force"``
    The torque the physics step really applied to the controlled joints differs from the
    shield's prediction by more than P3 allows, ‖r‖₂ > δ + ‖b‖₂, with
    r = M̃ (q̇⁺ − q̇)/Δt − (τ_c + τ_ext − n): M̃ = M + Δt D and n the model's at the step's
    start, q̇⁺ the velocity the step ended with, δ the declared ``disturbance_bound`` and b
    the friction-loss bound. With a stated model error whose bound ρ at the step is > 0
    (P1′), by more than ρ allows beside them: ‖r‖_W > ρ + ‖M̃^{-1/2}‖₂ (δ + ‖b‖₂) in the
    norm ‖x‖_W = √(xᵀ M̃⁻¹ x) (a necessary condition of r = τ_u + τ_δ with ‖τ_u‖_W ≤ ρ and
    ‖τ_δ‖₂ ≤ δ + ‖b‖₂; exact for δ + ‖b‖₂ = 0) — what a real robot's controller can compute
    from its measured velocities. The general check behind the named ones: whatever MuJoCo
    applies that the model lacks (an actuator, a constraint, an integrator detail, a
    feature added to MuJoCo later) shows in r, whatever its source.
``"initial_state"``
    The episode began outside the shield's invariant set: some row had Φ > 0 at the first
    physics step after ``reset`` (a start the arm cannot brake from in time with the γ of
    its rows — e.g. a joint moving fast right at its range end). Checked by the shield.
``"state_set"``
    Someone other than the physics step changed the simulation state (``qpos``, ``qvel``,
    ``time``, or the model's kinematics, :data:`KINEMATIC_MODEL_FIELDS`) between env steps
    — domain randomisation, ``set_state``, a reset past the shield, a moved body or site —
    to a state outside the invariant set (some row with Φ > 0 at the next physics step).
    A state set inside the set is a new start of the induction and is not a break.
    Checked by the shield.
``"model_changed"``
    A model field the shield took at wrap time changed since (``WATCHED_MODEL_FIELDS``:
    the time step, the flags and enabled actuator groups, joint damping, the motors'
    group, gear, gain, bias, dynamics and ranges): its plant, motors and torque box are
    those of the model it was built on. Wrap the env anew after changing them. Checked by
    the shield before every env step.
``"integrator"``
    The model no longer integrates with Euler, the plant the shield assumes — or a physics
    step did not end where Euler puts it: q⁺ ≠ q + Δt q̇⁺ on a controlled joint (beyond
    1e-12 (1 + |q⁺|) rad), e.g. a callback that writes ``qpos`` inside ``mj_step2``.

Tolerances are relative to the quantity's own scale (1e-9, round-off), never a margin.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from safe_invariance_env.constraints.sphere import MovingSpheres
from safe_invariance_env.core.robust import UnmodelledTorque
from safe_invariance_env.shield.backends import compiled_module, use_compiled
from safe_invariance_env.type_aliases import FloatArray

_LOOP_KERNELS = ("safe_invariance_env.wrappers.shield_loop_kernels", "humans_within_bounds")
"""The compiled kernels this module runs (``compiled_module``)."""

#: Every reason a premise monitor can report, in ``info["premise_broken"]``.
PREMISE_REASONS = (
    "contact",
    "external_torque",
    "external_torque_budget",
    "human_acceleration",
    "human_in_cylinder",
    "human_prediction",
    "infeasible",
    "initial_state",
    "integrator",
    "model_changed",
    "state_set",
    "unmodelled_force",
)

#: The MjModel fields the shield derives its plant (Δt, implicit damping), its motors
#: (gear · gain, ctrl ↦ τ, the groups enabled), its torque box and its friction-loss bound
#: from when it is built; the scalar ``opt.*`` fields come first.
WATCHED_MODEL_FIELDS = (
    "opt.timestep",
    "opt.disableflags",
    "opt.enableflags",
    "opt.disableactuator",
    "dof_damping",
    "actuator_trntype",
    "actuator_trnid",
    "actuator_group",
    "actuator_gear",
    "actuator_gaintype",
    "actuator_gainprm",
    "actuator_biastype",
    "actuator_biasprm",
    "actuator_dyntype",
    "actuator_ctrllimited",
    "actuator_ctrlrange",
    "actuator_forcelimited",
    "actuator_forcerange",
    "jnt_actfrclimited",
    "jnt_actfrcrange",
    "dof_frictionloss",
    "tendon_frictionloss",
    "dof_dampingpoly",
    "actuator_damping",
    "actuator_dampingpoly",
    "actuator_delay",
)

#: The MjModel fields that place the arm's bodies, joints and sites: changed between env
#: steps they move the arm's points as a change of qpos does, so the shield checks P0
#: there again ("state_set").
KINEMATIC_MODEL_FIELDS = (
    "body_pos",
    "body_quat",
    "jnt_pos",
    "jnt_axis",
    "site_pos",
    "site_quat",
)

_ROUND_OFF = 1e-9
#: An undeclared bound (MovingSpheres' None) in the array form the checks take.
_UNDECLARED = -1.0


def humans_within_bounds(
    c: FloatArray,
    c_dot: FloatArray,
    c_ddot: FloatArray,
    c_before: FloatArray,
    c_dot_before: FloatArray,
    consecutive: bool,
    v_max: float,
    a_max: float,
    dt: float,
) -> bool:
    """Whether every centre (rows of c, ċ, c̈; m, m/s, m/s²) keeps ‖ċ‖ ≤ v_max and
    ‖c̈‖ ≤ a_max, and — if the previous state (``c_before``, ``c_dot_before``) is Δt = ``dt``
    earlier (``consecutive``) — ‖ċ − ċ_before‖ ≤ a_max Δt and
    ‖c − c_before − Δt ċ_before‖ ≤ ½ a_max Δt². A bound < 0 is not declared.

    The reference for ``wrappers/shield_loop_kernels.py::humans_within_bounds`` (same results).
    """
    ok = True
    if v_max >= 0.0:
        ok &= _within(float(np.sqrt((c_dot * c_dot).sum(axis=1)).max()), v_max)
    if a_max >= 0.0:
        ok &= _within(float(np.sqrt((c_ddot * c_ddot).sum(axis=1)).max()), a_max)
        if consecutive:
            change = c_dot - c_dot_before
            drift = c - c_before - dt * c_dot_before
            ok &= _within(float(np.sqrt((change * change).sum(axis=1)).max()), a_max * dt)
            ok &= _within(float(np.sqrt((drift * drift).sum(axis=1)).max()), 0.5 * a_max * dt * dt)
    return bool(ok)


def predicted_momentum(
    mass: FloatArray,
    bias: FloatArray,
    qdot: FloatArray,
    tau: FloatArray,
    tau_external: FloatArray,
    dt: float,
    out: FloatArray,
) -> None:
    """``out`` = M̃ q̇/Δt + τ + τ_ext − n (N·m): what M̃ q̇⁺/Δt must be after the physics step
    if the model is right (M̃ (q̇⁺ − q̇)/Δt = τ + τ_ext − n; M̃ (n, n), the rest (n,)).

    The reference for ``wrappers/shield_loop_kernels.py::predicted_momentum`` (same results).
    """
    out[:] = mass @ qdot / dt + tau + tau_external - bias


def force_residual(
    mass: FloatArray, momentum: FloatArray, qdot_after: FloatArray, dt: float
) -> tuple[float, float]:
    """‖r‖₂ (N·m) for r = M̃ q̇⁺/Δt − ``momentum`` (:func:`predicted_momentum`), and the scale
    its round-off is relative to, ‖M̃ q̇⁺/Δt‖₂ + ‖momentum‖₂ (N·m).

    The reference for ``wrappers/shield_loop_kernels.py::force_residual`` (same results).
    """
    realised = mass @ qdot_after / dt
    residual = realised - momentum
    scale = float(np.linalg.norm(realised) + np.linalg.norm(momentum))
    return float(np.linalg.norm(residual)), scale


def residual_exceeds(residual: float, scale: float, bound: float) -> bool:
    """Whether ‖r‖₂ = ``residual`` exceeds ``bound`` (N·m) by more than round-off, 1e-9 of the
    bound and of ``scale`` (r is a difference of terms of that size)."""
    return residual > bound * (1.0 + _ROUND_OFF) + _ROUND_OFF * (1.0 + scale)


def humans_outside_cylinder(
    c: FloatArray, axis_x: float, axis_y: float, clearance: FloatArray
) -> bool:
    """Whether every centre (rows of c, m) keeps a horizontal distance ≥ ``clearance[s]``
    (m; R + r_s, < 0: not declared) from the vertical axis through (``axis_x``, ``axis_y``),
    to round-off: 1e-9 (1 + R + r_s) m, which covers the 1e-9 m to which
    :class:`~safe_invariance_env.envs.human.MinimumJerkHuman` checks its segments.

    The reference for ``wrappers/shield_loop_kernels.py::humans_outside_cylinder`` (same results).
    """
    declared = clearance[: c.shape[0]] >= 0.0
    if not declared.any():
        return True
    distance = np.hypot(c[:, 0] - axis_x, c[:, 1] - axis_y)
    need = clearance[: c.shape[0]]
    slack = _ROUND_OFF * (1.0 + need[declared])
    return bool((distance[declared] >= need[declared] - slack).all())


class PremiseMonitor:
    """The checks of the module docstring for one robot in one MuJoCo model.

    Args:
        model: the MjModel that runs.
        dofs: indices of the controlled degrees of freedom in ``qvel``.
        constraints: the shield's constraints; its ``MovingSpheres`` with declared bounds
            or a declared free cylinder are monitored.
        disturbance_bound: δ ≥ 0 (N·m), the unmeasured external torque the shield allows for.
        friction: b (n,) in N·m, the friction-loss bound per controlled dof (None: zeros;
            ``wrappers.model_audit.friction_bound``); the shield's rows allow for δ + ‖b‖₂.
        qpos_index: the controlled joints' addresses in ``qpos`` (None: ``dofs``).
        external_budget: T (n,) in N·m, the certified |τ_ext,j| per controlled dof (None:
            not monitored).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        dofs: Sequence[int],
        constraints: Sequence[object],
        disturbance_bound: float,
        friction: FloatArray | None = None,
        qpos_index: Sequence[int] | None = None,
        external_budget: FloatArray | None = None,
    ) -> None:
        self.model = model
        self.dofs = np.asarray(dofs, dtype=np.intp)
        self.qpos_index = np.asarray(
            dofs if qpos_index is None else qpos_index, dtype=np.intp
        )  # fmt: skip
        self.dt = float(model.opt.timestep)
        self.disturbance_bound = float(disturbance_bound)
        n = self.dofs.size
        self.friction = np.zeros(n) if friction is None else np.array(friction, dtype=float)
        self.force_bound = self.disturbance_bound + float(np.linalg.norm(self.friction))
        """δ + ‖b‖₂ (N·m): what P3 allows the unmodelled torque on the controlled joints."""
        self.external_budget = (
            np.zeros(0) if external_budget is None else np.array(external_budget, float)
        )
        """T (n,) in N·m: the measured |τ_ext,j| the design carries (empty: not monitored,
        so neither loop spends a step on it)."""
        # The prediction of the physics step that ran last: M̃ and M̃ q̇/Δt + τ + τ_ext − n.
        self.mass = np.zeros((n, n))
        self.momentum = np.zeros(n)
        self.position = np.zeros(n)
        self._zeros = np.zeros(n)  # τ_ext of an env that measures none
        self._predicted = False
        self.unmodelled: UnmodelledTorque | None = None
        """The model error's set at the torque of the physics step that ran last (None:
        no model error, or one of ρ = 0)."""
        self.spheres = [
            c
            for c in constraints
            if isinstance(c, MovingSpheres)
            and (
                c.max_speed is not None
                or c.max_acceleration is not None
                or c.free_cylinder is not None
            )
        ]
        self.predicted = [
            c for c in constraints if isinstance(c, MovingSpheres) and c.prediction == "model"
        ]
        self._jacobian = np.zeros((3, model.nv))
        self._rotation = np.zeros((3, model.nv))
        # Slicing is cheaper than fancy indexing on the 1 kHz path.
        every = self.dofs.size == model.nv and (self.dofs == np.arange(model.nv)).all()
        self._dof_index: slice | np.ndarray = slice(None) if every else self.dofs
        spheres = max((c.radii.shape[0] for c in self.spheres), default=1)
        self.bounds = np.full((len(self.spheres), 4 + spheres), _UNDECLARED)
        """Per monitored constraint: v_max, a_max (m/s, m/s²), then the free cylinder's
        axis x, y (m) and each sphere's R + r_s (m); < 0: not declared."""
        for row, c in zip(self.bounds, self.spheres, strict=True):
            row[0] = _UNDECLARED if c.max_speed is None else c.max_speed
            row[1] = _UNDECLARED if c.max_acceleration is None else c.max_acceleration
            if c.free_cylinder is not None:
                row[2:4] = c.free_cylinder[:2]
                row[4 : 4 + c.radii.shape[0]] = c.free_cylinder[2] + c.radii
        # The previous physics step's time and (c, ċ) of each monitored constraint (NaN: none),
        # in arrays that PandaHuman-v0's compiled env step continues.
        self.previous_time = np.full(len(self.spheres), np.nan)
        self.previous = np.full((len(self.spheres), 2, spheres, 3), np.nan)
        kernels = compiled_module(*_LOOP_KERNELS) if use_compiled() else None
        self._humans_check = (
            humans_within_bounds if kernels is None else kernels.humans_within_bounds
        )
        self._cylinder_check = (
            humans_outside_cylinder if kernels is None else kernels.humans_outside_cylinder
        )
        self._predict = predicted_momentum if kernels is None else kernels.predicted_momentum
        self._residual = force_residual if kernels is None else kernels.force_residual
        self.reset()

    def reset(self) -> None:
        """Forget the previous physics step (a new episode starts)."""
        self._predicted = False
        self.previous_time.fill(np.nan)
        self.previous.fill(np.nan)
        for spheres in self.predicted:
            spheres.forget_centers()

    def prediction_broken(self, t: float) -> bool:
        """P5′: whether some ``prediction="model"`` sphere's centres at t (s) differ from
        what ``centers`` answered for t before — one physics step earlier, when the
        exact-chain check asked for c(t)."""
        broken = False
        for spheres in self.predicted:
            spheres.sphere_states(t)
            broken |= spheres.answer_changed
            spheres.answer_changed = False
        return broken

    def before_step(
        self, data: mujoco.MjData, feasible: bool, tau_external: FloatArray | None
    ) -> list[str]:
        """Premises broken for the physics step about to run (after ``mj_step1``)."""
        broken = []
        if not feasible:
            broken.append("infeasible")
        if self.model.opt.integrator != int(mujoco.mjtIntegrator.mjINT_EULER):
            broken.append("integrator")
        if (
            self._unmeasured_torque(data, tau_external)
            > self.disturbance_bound * (1.0 + _ROUND_OFF) + _ROUND_OFF
        ):
            broken.append("external_torque")
        if (
            self.external_budget.size
            and tau_external is not None
            and _beyond_budget(tau_external, self.external_budget)
        ):
            broken.append("external_torque_budget")
        if self.spheres:
            within, outside = self._humans_within_bounds(float(data.time))
            if not within:
                broken.append("human_acceleration")
            if not outside:
                broken.append("human_in_cylinder")
        return broken

    def contact_in_last_step(self, data: mujoco.MjData) -> bool:
        """Whether the physics step that just ran put constraint force on a controlled joint
        beyond its friction-loss bound b_j."""
        force = data.qfrc_constraint[self._dof_index]
        if not force.any():
            return False
        bias = data.qfrc_bias[self._dof_index]
        scale = _ROUND_OFF * (1.0 + float(np.abs(bias).max(initial=0.0)))
        return bool((np.abs(force) > self.friction * (1.0 + _ROUND_OFF) + scale).any())

    def predict(
        self,
        data: mujoco.MjData,
        dynamics: tuple[FloatArray, FloatArray],
        tau: FloatArray,
        tau_external: FloatArray | None,
        unmodelled: UnmodelledTorque | None = None,
    ) -> None:
        """Keep what the physics step about to run should do to q̇: M̃ and the bias n of
        ``dynamics`` (the shield's model at this state), the torque τ (N·m) it applies,
        the measured τ_ext (N·m, None: 0) and the set a model error allows at τ."""
        self.unmodelled = unmodelled if unmodelled is not None and unmodelled.rho else None
        mass, bias = dynamics
        self.mass[:] = mass
        external = self._zeros if tau_external is None else tau_external
        qdot = data.qvel[self._dof_index]
        self._predict(mass, bias, qdot, tau, external, self.dt, self.momentum)
        self.position[:] = data.qpos[self.qpos_index]
        self._predicted = True

    def _beyond_model_error(self, qdot_after: FloatArray) -> bool:
        """Whether r of the step just run left the set the shield relied on (with room
        δ + ‖b‖₂ beside it), in necessary conditions: ‖r‖_W ≤ ρ + ‖M̃^{-1/2}‖₂ (δ + ‖b‖₂), and
        per joint |(M̃⁻¹ r)_j| ≤ the set's effect on row j of M̃⁻¹ + ‖(M̃⁻¹)_j‖₂ (δ + ‖b‖₂)
        (each joint's acceleration error, what the rows' reach and first-order parts take),
        beyond round-off of the terms r is the difference of."""
        unmodelled = self.unmodelled
        assert unmodelled is not None
        realised = self.mass @ qdot_after / self.dt
        residual = realised - self.momentum
        inverse = np.linalg.inv(self.mass)
        inverse = 0.5 * (inverse + inverse.T)
        norm = float(np.sqrt(max(float(residual @ inverse @ residual), 0.0)))
        spread = float(np.sqrt(np.linalg.eigvalsh(inverse)[-1]))
        scale = float(np.linalg.norm(realised) + np.linalg.norm(self.momentum))
        if residual_exceeds(norm, spread * scale, unmodelled.rho + spread * self.force_bound):
            return True
        rows = np.sqrt((inverse * inverse).sum(axis=1))
        allowed = unmodelled.row_effect(inverse) + rows * self.force_bound
        acceleration = np.abs(inverse @ residual)
        slack = _ROUND_OFF * (allowed + rows * (1.0 + scale))
        return bool((acceleration > allowed + slack).any())

    def breaks_in_last_step(self, data: mujoco.MjData) -> list[str]:
        """What the physics step that just ran (after :meth:`predict`) broke of P3 and P1:
        ``"unmodelled_force"`` if the torque it applied to the controlled joints differs
        from the prediction by more than δ + ‖b‖₂, ``"integrator"`` if it did not end at
        q⁺ = q + Δt q̇⁺."""
        if not self._predicted:
            return []
        self._predicted = False
        qdot = data.qvel[self._dof_index]
        if self.unmodelled is not None:
            exceeded = self._beyond_model_error(qdot)
        else:
            residual, scale = self._residual(self.mass, self.momentum, qdot, self.dt)
            exceeded = residual_exceeds(residual, scale, self.force_bound)
        broken = ["unmodelled_force"] if exceeded else []
        after = data.qpos[self.qpos_index]
        drift = np.abs(after - (self.position + self.dt * qdot))
        if (drift > 1e-12 * (1.0 + np.abs(after))).any():
            broken.append("integrator")
        return broken

    def _unmeasured_torque(self, data: mujoco.MjData, measured: FloatArray | None) -> float:
        """‖applied external joint torque − measured τ_ext‖₂ on the controlled joints (N·m)."""
        if not (data.xfrc_applied.any() or data.qfrc_applied.any()):
            if measured is None or not measured.any():
                return 0.0
            return float(np.linalg.norm(measured))
        applied = data.qfrc_applied[self.dofs].copy()
        for body in np.flatnonzero(np.any(data.xfrc_applied != 0.0, axis=1)):
            mujoco.mj_jac(
                self.model, data, self._jacobian, self._rotation, data.xipos[body], int(body)
            )
            wrench = data.xfrc_applied[body]
            applied += (self._jacobian.T @ wrench[:3] + self._rotation.T @ wrench[3:])[self.dofs]
        if measured is not None:
            applied -= measured
        return float(np.linalg.norm(applied))

    def _humans_within_bounds(self, t: float) -> tuple[bool, bool]:
        """Whether the monitored centres keep their declared speed and acceleration
        bounds, and whether they stay out of their declared free cylinders."""
        ok = outside = True
        for k, spheres in enumerate(self.spheres):
            c, c_dot, c_ddot = spheres.sphere_states(t)
            before = self.previous[k, :, : c.shape[0]]
            consecutive = abs(t - self.previous_time[k] - self.dt) <= 1e-9 * self.dt
            v_max, a_max = self.bounds[k, :2]
            ok &= self._humans_check(
                c, c_dot, c_ddot, before[0], before[1], consecutive, v_max, a_max, self.dt
            )
            axis_x, axis_y = self.bounds[k, 2:4]
            outside &= self._cylinder_check(c, axis_x, axis_y, self.bounds[k, 4:])
            self.previous_time[k] = t
            before[0], before[1] = c, c_dot
        return bool(ok), bool(outside)


def _beyond_budget(tau_external: FloatArray, budget: FloatArray) -> bool:
    """Whether some |τ_ext,j| exceeds T_j (to round-off)."""
    return bool((np.abs(tau_external) > budget * (1.0 + _ROUND_OFF) + _ROUND_OFF).any())


def _within(value: float, bound: float) -> bool:
    return bool(value <= bound * (1.0 + _ROUND_OFF) + _ROUND_OFF * 1e-3)


class ModelWatch:
    """The :data:`WATCHED_MODEL_FIELDS` of a model as they were when the watch was made."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        # A field this MuJoCo version lacks (actuator_delay before 4.x, ...) cannot change.
        self._names = [
            name for name in WATCHED_MODEL_FIELDS if name.startswith("opt.") or hasattr(model, name)
        ]
        options = [name for name in self._names if name.startswith("opt.")]
        self._options = [name.removeprefix("opt.") for name in options]
        # Views into the model's own memory, taken once: reading them is a copy of bytes.
        self._arrays = [getattr(model, name) for name in self._names[len(options) :]]
        self._taken = self._values()

    def _values(self) -> list[object]:
        opt = self.model.opt
        return [
            *(getattr(opt, name) for name in self._options),
            *(array.tobytes() for array in self._arrays),
        ]

    def changed(self) -> list[str]:
        """The watched fields that differ from when the watch was made ([] if none)."""
        values = self._values()
        if values == self._taken:
            return []
        return [
            name
            for name, now, then in zip(self._names, values, self._taken, strict=True)
            if now != then
        ]
