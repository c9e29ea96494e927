"""The shield on envs we did not write: a user's MJCF arm and Gymnasium's Reacher-v5.

Which path ran is reported (``info["shield_backend"]``), leaving the compiled path warns
once with the reason, and the safety telemetry a safe-RL user reads (``cost``,
``violations``, ...) is there on every env, so that ``SafetyMonitor`` works.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from arms import JOINTS, arm_env

import safe_invariance_env  # noqa: F401  (registers the env)
from safe_invariance_env import InvarianceShield
from safe_invariance_env.constraints import (
    FunctionConstraint,
    HalfSpaces,
    JointPositionLimits,
    JointVelocityLimits,
    MovingSpheres,
    static_centers,
)
from safe_invariance_env.robots import MujocoRobotModel
from safe_invariance_env.wrappers import SafetyMonitor
from safe_invariance_env.wrappers.constraint_safety import SAFETY_KEYS

pytest.importorskip("numba")

OBSTACLE = np.array([0.35, 0.2, 0.1])


def _arm_constraints(model: MujocoRobotModel) -> list:
    lower, upper = model.joint_limits()
    return [
        MovingSpheres(["tip", "hand"], static_centers(OBSTACLE), 0.12),
        JointPositionLimits(lower + 0.05, upper - 0.05, JOINTS),
        JointVelocityLimits(np.full(3, 4.0), JOINTS),
        HalfSpaces(["tip"], [0.0, 0.0, -1.0], 0.0),
    ]


def _shielded_arm(tmp_path: Path, extra: tuple = ()) -> InvarianceShield:
    base = arm_env(tmp_path)
    model = MujocoRobotModel(base.model, joints=JOINTS)
    return InvarianceShield(
        base, model=model, constraints=_arm_constraints(model), extra_constraints=extra
    )


def _above_the_floor(state, t):
    """z of the tip ≥ −0.05 m as a user's own row (relative degree 2)."""
    index = state.point_rows(["tip"])
    z_jacobian = state.jacobians[index][0, 2]
    return (
        np.array([-0.05 - state.positions[index][0, 2]]),
        -(z_jacobian @ state.qdot)[None],
        -z_jacobian[None],
        -state.jdot_qdot[index][0, 2][None],
    )


def test_a_users_arm_with_built_in_types_runs_compiled_on_every_env_step(tmp_path) -> None:
    env = _shielded_arm(tmp_path)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # no fall off the compiled path
        backends = [env.step(rng.uniform(-1, 1, 3))[4]["shield_backend"] for _ in range(60)]
    assert set(backends) == {"compiled"}
    assert env.python_reasons == ()


def test_a_function_constraint_turns_it_numpy_with_one_warning_naming_why(tmp_path) -> None:
    row = FunctionConstraint(_above_the_floor, relative_degree=2, points=["tip"])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = _shielded_arm(tmp_path, extra=(row,))
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        backends = {env.step(rng.uniform(-1, 1, 3))[4]["shield_backend"] for _ in range(20)}
    assert backends == {"numpy"}
    told = [str(w.message) for w in caught if "run in Python" in str(w.message)]
    named = [message for message in told if "FunctionConstraint" in message]
    assert len(named) == 1, told  # once, however many steps
    assert any("FunctionConstraint" in reason for reason in env.python_reasons)


def test_an_infeasible_step_is_reported_as_a_numpy_step(tmp_path) -> None:
    """A step that leaves the compiled path on its own (the slack-QP fallback) is reported
    for its env step, not hidden behind the shield's compiled backend."""
    base = arm_env(tmp_path)
    model = MujocoRobotModel(base.model, joints=JOINTS)
    env = InvarianceShield(
        base, model=model, constraints=_arm_constraints(model), torque_limits=[0.05] * 3
    )
    env.reset(seed=1)
    base.data.qvel[:] = [6.0, -6.0, 6.0]  # far too fast for torques this small
    with pytest.warns(RuntimeWarning, match="infeasible"):
        infos = [env.step(np.ones(3))[4] for _ in range(10)]
    assert any(not info["feasible"] for info in infos)
    for info in infos:
        assert info["shield_backend"] == ("compiled" if info["feasible"] else "numpy")


REACHER_JOINTS = ("joint0", "joint1")


def _shielded_reacher(center: np.ndarray, radius: float) -> InvarianceShield:
    base = gym.make("Reacher-v5")
    model = MujocoRobotModel(base.unwrapped.model, joints=REACHER_JOINTS)
    sphere = MovingSpheres(["fingertip"], static_centers(center), radius)
    with pytest.warns(UserWarning, match="mjINT_RK4 switched"):
        return InvarianceShield(base, model=model, constraints=[sphere])


def test_shielded_reacher_reports_cost_and_violations_and_the_monitor_takes_it() -> None:
    env = SafetyMonitor(_shielded_reacher(np.array([0.1, 0.1, 0.01]), 0.05))
    env.reset(seed=0)
    rng = np.random.default_rng(3)
    infos = [env.step(rng.uniform(-1, 1, 2))[4] for _ in range(60)]
    for key in SAFETY_KEYS:
        assert key in infos[-1], key
    assert infos[-1]["shield_backend"] == "compiled"
    # the clearance is the fingertip's distance to the sphere, as computed here
    data = env.unwrapped.data
    tip = data.body("fingertip").xpos
    clearance = float(np.linalg.norm(tip - [0.1, 0.1, 0.01])) - 0.05
    assert infos[-1]["min_distance"] <= clearance + 1e-9
    assert min(info["min_distance"] for info in infos) > 0.0
    assert sum(info["violations"] for info in infos) == 0
    env.close()


def test_reacher_telemetry_counts_a_violation_it_did_not_prevent() -> None:
    """A sphere the fingertip starts inside: the telemetry counts what it sees, and the
    violation comes with the premise break that explains it (a start outside the set)."""
    probe = gym.make("Reacher-v5")
    probe.reset(seed=0)
    tip = probe.unwrapped.data.body("fingertip").xpos.copy()
    env = SafetyMonitor(_shielded_reacher(tip, 0.05))
    env.reset(seed=0)
    infos = [env.step(np.zeros(2))[4] for _ in range(3)]
    assert infos[0]["violations"] > 0 and infos[0]["cost"] == 1.0
    assert infos[0]["min_distance"] < 0.0
    assert "initial_state" in infos[0]["premise_broken"]
    assert infos[0]["first_violation_substep"] >= infos[0]["first_premise_break_substep"]


def test_check_env_passes_on_the_shielded_panda_and_sb3_accepts_it() -> None:
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the checkers' advice on inf bounds
        check_env(
            InvarianceShield(gym.make("SafeInvariance/PandaHuman-v0")), skip_render_check=True
        )
        sb3_check_env(InvarianceShield(gym.make("SafeInvariance/PandaHuman-v0")), warn=False)


def test_a_model_of_another_mjmodel_is_refused(tmp_path) -> None:
    other = arm_env(tmp_path)
    model = MujocoRobotModel(other.model, joints=JOINTS)
    with pytest.raises(ValueError, match="another MjModel"):
        InvarianceShield(arm_env(tmp_path), model=model, constraints=_arm_constraints(model))
