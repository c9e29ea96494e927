"""``InvarianceShield``: a Gymnasium wrapper that corrects the nominal torque at every physics step.

On ``SafeInvariance/PandaHuman-v0`` the shield plugs into the env's per-physics-step torque
hook and takes everything from the env: robot model, human spheres (c, ċ, c̈), joint and
velocity limits, the table, torque limits and the measured push torque::

    env = InvarianceShield(gym.make("SafeInvariance/PandaHuman-v0"))

On any other Gymnasium ``MujocoEnv`` whose actions drive joint motors, it takes over the
env's ``do_simulation``: every physics step becomes ``mj_step1`` → shield → ``mj_step2``
(then ``mj_rnePostConstraint`` as Gymnasium does). Give it the joints and constraints::

    base = gym.make("Pusher-v5")
    model = MujocoRobotModel(base.unwrapped.model, joints=PUSHER_ARM_JOINTS)
    env = InvarianceShield(base, model=model, constraints=[...])

The agent keeps seeing and learning from its own (nominal) action — the question of SB3
issue #607 is settled this way: the executed torque is reported in ``info`` (``tau_applied``,
``tau_nominal``, ``correction_norm``), never substituted for the action.

Telemetry added to ``info`` for the env step (over its physics steps): ``shield_active``
(fraction of physics steps with a correction), ``correction_norm`` (largest ‖τ_c − τ_no‖),
``phi_max`` (largest Φ), ``active_rows`` (labels of rows binding at any physics step),
``feasible`` (False if any physics step needed the slack fallback), ``infeasible_steps``
(how many physics steps did), ``first_infeasible_substep`` (index of the first, −1 if
none), ``solve_time_us``
(mean shield time per physics step), ``tau_nominal`` and ``tau_applied``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from numpy.typing import ArrayLike, NDArray

from safe_invariance_env.constraints.base import Constraint
from safe_invariance_env.core.invariance import Mode, Plant
from safe_invariance_env.core.solvers import DEFAULT_SOLVER
from safe_invariance_env.core.validation import InvalidInputError
from safe_invariance_env.envs.panda_human import PandaHumanEnv
from safe_invariance_env.robots.mujoco_model import MujocoRobotModel
from safe_invariance_env.shield.torque_shield import (
    GammaOverride,
    LyapunovRow,
    ShieldStep,
    TorqueShield,
)

FloatArray = NDArray[np.float64]


def plant_of(model: mujoco.MjModel) -> Plant:
    """The discretisation a MuJoCo model integrates with: RK4 ≈ continuous, else Euler-like."""
    if model.opt.integrator == int(mujoco.mjtIntegrator.mjINT_RK4):
        return "continuous"
    return "semi_implicit_euler"


class InvarianceShield(gym.Wrapper):
    """Wrap a torque-controlled MuJoCo env so that every physics step is shielded.

    Args:
        env: ``SafeInvariance/PandaHuman-v0`` (all defaults from the env) or a Gymnasium
            ``MujocoEnv`` whose actuators are motors on the joints of ``model``.
        constraints: replaces the env's default constraints.
        extra_constraints: added to the defaults (e.g. your own FunctionConstraint).
        gamma: override of the constraints' own γ: one γ < 0 for all rows, or a mapping
            constraint kind → γ (numpy scalars accepted).
        mode: ``"sampled"`` (default) or ``"paper"``.
        solver: torque-problem solver name.
        margin: m added to every human sphere radius and to the table height (the true
            constraints in ``info`` stay without margin).
        disturbance_bound: bound δ on unmeasured external joint torque (N·m).
        drift: bound ρ on the pseudo inputs' change within a physics step.
        torque_limits: symmetric torque bounds (N·m); default: the env's actuator limits.
        lyapunov: Theorem 3 row from a nominal controller with a Lyapunov function.
        model: robot model for generic MuJoCo envs (PandaHuman supplies its own).
        plant: override the discretisation taken from the model's integrator.
    """

    def __init__(
        self,
        env: gym.Env,
        *,
        constraints: Sequence[Constraint] | None = None,
        extra_constraints: Sequence[Constraint] = (),
        gamma: GammaOverride = None,
        mode: Mode = "sampled",
        solver: str = DEFAULT_SOLVER,
        margin: float = 1e-3,
        disturbance_bound: float = 0.0,
        drift: float = 0.0,
        torque_limits: ArrayLike | None = None,
        lyapunov: LyapunovRow | None = None,
        model: MujocoRobotModel | None = None,
        plant: Plant | None = None,
    ) -> None:
        super().__init__(env)
        base = env.unwrapped
        if not isinstance(base, MujocoEnv):
            raise TypeError(
                f"InvarianceShield needs a Gymnasium MujocoEnv with torque actuators, "
                f"got {type(base).__name__}"
            )
        if not (isinstance(margin, int | float) and np.isfinite(margin) and margin >= 0):
            raise InvalidInputError(f"margin: expected a distance >= 0 m, got {margin!r}")
        self._base = base
        self._panda = isinstance(base, PandaHumanEnv)
        if self._panda:
            model = model or base.robot_model()
            defaults = base.shield_constraints(margin)
        elif model is None or constraints is None:
            raise InvalidInputError(
                f"{type(base).__name__}: pass model=MujocoRobotModel(...) and constraints=[...]"
                " (only PandaHuman-v0 supplies its own)"
            )
        else:
            defaults = []
        chosen = list(constraints if constraints is not None else defaults) + list(
            extra_constraints
        )
        self._actuators, self._gear, limits = self._actuator_map(model)
        tau_max = np.asarray(torque_limits if torque_limits is not None else limits, dtype=float)
        if tau_max.shape != (len(model.joint_names),) or not (tau_max > 0).all():
            raise InvalidInputError(
                f"torque_limits: expected {len(model.joint_names)} limits > 0 N·m, got {tau_max!r}"
            )
        self.model = model
        self.shield = TorqueShield(
            model,
            chosen,
            tau_min=-tau_max,
            tau_max=tau_max,
            gamma=gamma,
            mode=mode,
            dt=float(base.model.opt.timestep),
            solver=solver,
            disturbance_bound=disturbance_bound,
            drift=drift,
            lyapunov=lyapunov,
            plant=plant or plant_of(base.model),
        )
        self._reset_telemetry()
        if self._panda:
            base.torque_hook = self._panda_hook
        else:
            base.do_simulation = self._shielded_simulation  # type: ignore[method-assign]

    # -- the hot path ----------------------------------------------------------------------

    def _record(self, step: ShieldStep) -> None:
        correction = float(np.linalg.norm(step.tau - step.tau_nominal))
        self._steps += 1
        self._active += correction > 1e-9
        self._correction = max(self._correction, correction)
        if step.phi.size:
            self._phi_max = max(self._phi_max, float(step.phi.max()))
        self._feasible &= step.feasible
        if not step.feasible:
            if not self._infeasible:
                self._first_infeasible = self._steps - 1
            self._infeasible += 1
        self._time += step.solve_time
        if step.control.solution.active_rows.size:
            self._binding.update(step.control.solution.active_rows.tolist())
        self._tau_nominal, self._tau = step.tau_nominal, step.tau
        self.last_step = step

    def _panda_hook(self, env: PandaHumanEnv, tau_nominal: FloatArray, tau_ext: FloatArray):
        state = self.model.evaluate_data(env.data, self.shield.points)
        step = self.shield.from_state(state, env.time, tau_nominal, tau_ext)
        self._record(step)
        return step.tau

    def _shielded_simulation(self, ctrl: ArrayLike, n_frames: int) -> None:
        base = self._base
        m, d = base.model, base.data
        ctrl = np.asarray(ctrl, dtype=np.float64)
        if ctrl.shape != (m.nu,):
            raise ValueError(f"Action dimension mismatch. Expected {(m.nu,)}, found {ctrl.shape}")
        applied = ctrl.copy()
        for _ in range(n_frames):
            mujoco.mj_step1(m, d)
            tau_nominal = ctrl[self._actuators] * self._gear
            state = self.model.evaluate_data(d, self.shield.points)
            step = self.shield.from_state(state, float(d.time), tau_nominal)
            self._record(step)
            applied[self._actuators] = step.tau / self._gear
            d.ctrl[:] = applied
            mujoco.mj_step2(m, d)
        mujoco.mj_rnePostConstraint(m, d)

    def _actuator_map(
        self, model: MujocoRobotModel
    ) -> tuple[NDArray[np.int64], FloatArray, FloatArray]:
        """Actuator driving each model joint, its gear and torque limit (gear · ctrlrange)."""
        m = self._base.model
        actuators, gears, limits = [], [], []
        for name in model.joint_names:
            jid = m.joint(name).id
            found = [
                i
                for i in range(m.nu)
                if m.actuator_trntype[i] == int(mujoco.mjtTrn.mjTRN_JOINT)
                and m.actuator_trnid[i, 0] == jid
            ]
            if len(found) != 1:
                raise InvalidInputError(
                    f"joint {name!r}: expected exactly one joint actuator, found {len(found)}"
                )
            i = found[0]
            if m.actuator_biastype[i] != 0 or m.actuator_gaintype[i] != 0:
                raise InvalidInputError(
                    f"actuator {m.actuator(i).name or i}: expected a motor (force = gear · ctrl)"
                )
            gear = float(m.actuator_gear[i, 0])
            actuators.append(i)
            gears.append(gear)
            limited = bool(m.actuator_ctrllimited[i])
            limits.append(
                abs(gear) * float(np.abs(m.actuator_ctrlrange[i]).min()) if limited else np.inf
            )
        return np.array(actuators), np.array(gears), np.array(limits)

    # -- gym API --------------------------------------------------------------------------

    def _reset_telemetry(self) -> None:
        self._steps = self._active = self._infeasible = 0
        self._first_infeasible = -1
        self._correction, self._phi_max, self._time = 0.0, -np.inf, 0.0
        self._feasible = True
        self._binding: set[int] = set()
        n = len(self.model.joint_names)
        self._tau_nominal = self._tau = np.zeros(n)
        self.last_step: ShieldStep | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._reset_telemetry()
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        self._reset_telemetry()
        observation, reward, terminated, truncated, info = self.env.step(action)
        labels = self.shield.constraints.labels
        info = {
            **info,
            "shield_active": self._active / max(self._steps, 1),
            "correction_norm": self._correction,
            "phi_max": self._phi_max,
            "active_rows": sorted(labels[i] for i in self._binding if i >= 0),
            "feasible": self._feasible,
            "infeasible_steps": self._infeasible,
            "first_infeasible_substep": self._first_infeasible,
            "solve_time_us": 1e6 * self._time / max(self._steps, 1),
            "tau_nominal": self._tau_nominal,
        }
        if not self._panda:
            info["tau_applied"] = self._tau
        return observation, reward, terminated, truncated, info

    def close(self) -> None:
        if self._panda:
            self._base.torque_hook = None
        super().close()
