"""One physics-step path: every env steps through ``physics_step``, with or without a filter."""

from __future__ import annotations

import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from safe_invariance_env import InvarianceShield
from safe_invariance_env.constraints import MovingSpheres
from safe_invariance_env.constraints.sphere import static_centers
from safe_invariance_env.core import InvalidInputError
from safe_invariance_env.envs.pusher import PUSHER_ARM_JOINTS, make_shielded_pusher
from safe_invariance_env.errors import SafeInvarianceError
from safe_invariance_env.robots.mujoco_model import MujocoRobotModel
from safe_invariance_env.wrappers.invariance_shield import ClosedShieldError
from safe_invariance_env.wrappers.shieldable import MujocoArm
from safe_invariance_env.wrappers.stepping import JointMotors

ENV_ID = "SafeInvariance/PandaHuman-v0"
REACHER_JOINTS = ("joint0", "joint1")


def far_sphere(point: str) -> list[MovingSpheres]:
    """A keep-out sphere 8 m away: never binding, so the shield corrects nothing."""
    return [MovingSpheres([point], static_centers(np.array([[5.0, 5.0, 5.0]])), [0.1])]


def idle_shield(env_id: str, joints, point: str) -> InvarianceShield:
    base = gym.make(env_id)
    model = MujocoRobotModel(base.unwrapped.model, joints=joints)
    return InvarianceShield(base, model=model, constraints=far_sphere(point))


def trajectory(env: gym.Env, steps: int, scale: float = 1.0, seed: int = 0):
    """qpos, qvel after each of ``steps`` random actions, and the last info."""
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    low, high = env.action_space.low, env.action_space.high
    states, info = [], {}
    for _ in range(steps):
        _, _, _, _, info = env.step(scale * rng.uniform(low, high))
        data = env.unwrapped.data
        states.append(np.concatenate([data.qpos, data.qvel]))
    return np.array(states), info


def test_panda_shielded_without_correction_steps_exactly_like_unshielded() -> None:
    shielded = InvarianceShield(gym.make(ENV_ID), constraints=far_sphere("ee"))
    raw = gym.make(ENV_ID)
    with_shield, info = trajectory(shielded, 10, scale=0.3)
    without, raw_info = trajectory(raw, 10, scale=0.3)
    assert info["correction_norm"] == 0.0 and info["feasible"]
    assert np.array_equal(with_shield, without)
    for key, value in raw_info.items():
        np.testing.assert_array_equal(info[key], value, err_msg=key)


@pytest.mark.parametrize(("env_id", "frame_skip"), [(ENV_ID, 20), ("Pusher-v5", 5)])
def test_an_installed_filter_runs_once_per_physics_step(env_id: str, frame_skip: int) -> None:
    base = gym.make(env_id)
    times: list[float] = []

    def count(model, data, tau_nominal, tau_external):
        times.append(float(data.time))
        return tau_nominal

    if env_id == "Pusher-v5":
        model = MujocoRobotModel(base.unwrapped.model, joints=PUSHER_ARM_JOINTS)
        target = MujocoArm(base.unwrapped, model, [])
    else:
        target = base.unwrapped  # PandaHuman-v0 is Shieldable itself
    target.torque_filter = count
    base.reset(seed=0)
    start = float(base.unwrapped.data.time)
    for _ in range(3):
        base.step(base.action_space.sample())
    dt = float(base.unwrapped.model.opt.timestep)
    assert len(times) == 3 * frame_skip
    np.testing.assert_allclose(np.array(times) - start, dt * np.arange(3 * frame_skip), atol=1e-12)


def test_close_removes_the_filter_and_the_env_steps_unshielded_again() -> None:
    shielded, _ = make_shielded_pusher(radius=0.12)
    base = shielded.unwrapped
    rng = np.random.default_rng(0)
    active = [shielded.step(rng.uniform(-2.0, 2.0, 7))[4]["shield_active"] for _ in range(100)]
    assert max(active) > 0  # the shield did correct before close
    shielded.close()
    assert getattr(base, "torque_filter", None) is None  # Gymnasium's own stepping again
    raw = gym.make("Pusher-v5").unwrapped
    raw.reset(seed=0)
    raw.set_state(base.data.qpos.copy(), base.data.qvel.copy())
    rng = np.random.default_rng(1)
    for _ in range(20):
        action = rng.uniform(-2.0, 2.0, 7)
        base.step(action)
        raw.step(action)
    assert np.array_equal(base.data.qpos, raw.data.qpos)
    assert np.array_equal(base.data.qvel, raw.data.qvel)


def test_panda_after_close_steps_like_a_raw_env() -> None:
    shielded = InvarianceShield(gym.make(ENV_ID))
    shielded.close()
    assert shielded.unwrapped.torque_filter is None
    after_close, _ = trajectory(shielded.unwrapped, 5)
    raw, _ = trajectory(gym.make(ENV_ID).unwrapped, 5)
    assert np.array_equal(after_close, raw)


def test_a_closed_shield_refuses_step_and_reset() -> None:
    env = InvarianceShield(gym.make(ENV_ID))
    env.reset(seed=0)
    env.close()
    env.close()  # idempotent
    message = "the shield is closed and no longer filters the torque"
    with pytest.raises(ClosedShieldError, match=r"InvarianceShield\.step\(\): " + message):
        env.step(np.zeros(7))
    with pytest.raises(ClosedShieldError, match=r"InvarianceShield\.reset\(\): " + message):
        env.reset(seed=0)


def test_wrapping_a_shielded_env_again_is_refused_and_the_inner_shield_stays() -> None:
    inner = InvarianceShield(gym.make(ENV_ID))
    with pytest.raises(
        InvalidInputError,
        match=r"PandaHuman-v0: a torque filter is already installed \(InvarianceShield\); "
        r"one InvarianceShield per env: pass all constraints to that one shield",
    ):
        InvarianceShield(inner)
    assert inner.unwrapped.torque_filter == inner._filter
    inner.reset(seed=0)
    _, _, _, _, info = inner.step(np.zeros(7))
    assert "shield_active" in info


def test_a_filter_returning_the_wrong_torques_is_an_error() -> None:
    env = gym.make(ENV_ID).unwrapped
    env.torque_filter = lambda model, data, tau_nominal, tau_external: tau_nominal[:3]
    env.reset(seed=0)
    with pytest.raises(InvalidInputError, match=r"torque filter: expected 7 finite torques"):
        env.step(np.zeros(7))


def test_rk4_reacher_is_switched_to_euler_once_and_steps_like_euler_reacher() -> None:
    assert gym.make("Reacher-v5").unwrapped.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        shielded = idle_shield("Reacher-v5", REACHER_JOINTS, "fingertip")
        with_shield, info = trajectory(shielded, 50)
    messages = [str(w.message) for w in caught if "integrator" in str(w.message)]
    assert len(messages) == 1
    assert messages[0].startswith("Reacher-v5: integrator mjINT_RK4 switched to mjINT_EULER")
    assert shielded.unwrapped.model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert shielded.shield.controller.plant == "semi_implicit_euler"
    assert info["correction_norm"] == 0.0

    euler = gym.make("Reacher-v5")
    euler.unwrapped.model.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    assert np.array_equal(with_shield, trajectory(euler, 50)[0])
    rk4, _ = trajectory(gym.make("Reacher-v5"), 50)
    assert np.abs(with_shield - rk4).max() > 1e-3  # the switch does change the physics


def test_a_robot_model_built_before_the_switch_is_rebuilt_with_euler_damping() -> None:
    base = gym.make("Reacher-v5")
    before = MujocoRobotModel(base.unwrapped.model, joints=REACHER_JOINTS)
    with pytest.warns(UserWarning, match="mjINT_RK4 switched"):
        env = InvarianceShield(base, model=before, constraints=far_sphere("fingertip"))
    q, qdot = np.array([0.3, -0.2]), np.array([0.1, 0.4])
    m = base.unwrapped.model
    damping = m.opt.timestep * m.dof_damping[:2]
    added = env.model.evaluate(q, qdot).mass_matrix - before.evaluate(q, qdot).mass_matrix
    np.testing.assert_allclose(added, np.diag(damping), atol=1e-12)


def test_a_refused_wrap_leaves_the_integrator_as_it_was() -> None:
    base = gym.make("Reacher-v5")
    model = MujocoRobotModel(base.unwrapped.model, joints=REACHER_JOINTS)
    refused = pytest.raises(SafeInvarianceError, match="torque_limits: expected 2 finite numbers")
    with pytest.warns(UserWarning, match="mjINT_RK4 switched"), refused:
        InvarianceShield(  # three limits for two joints: refused after the switch
            base, model=model, constraints=far_sphere("fingertip"), torque_limits=[1.0] * 3
        )
    assert base.unwrapped.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert getattr(base.unwrapped, "torque_filter", None) is None  # and its stepping too


def test_implicitfast_is_switched_to_euler_too() -> None:
    base = gym.make("Pusher-v5")
    base.unwrapped.model.opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    model = MujocoRobotModel(base.unwrapped.model, joints=PUSHER_ARM_JOINTS)
    with pytest.warns(UserWarning, match="Pusher-v5: integrator mjINT_IMPLICITFAST switched"):
        InvarianceShield(base, model=model, constraints=far_sphere("tips_arm"))
    assert base.unwrapped.model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER


def test_euler_env_without_correction_equals_the_unwrapped_env_bitwise() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # Euler: nothing to switch, no warning
        shielded = idle_shield("Pusher-v5", PUSHER_ARM_JOINTS, "tips_arm")
    with_shield, info = trajectory(shielded, 50)
    assert info["correction_norm"] == 0.0
    assert np.array_equal(with_shield, trajectory(gym.make("Pusher-v5"), 50)[0])


MOTORS_XML = """
<mujoco>
  <worldbody>
    <body><joint name="a" type="hinge"/><geom size=".1" mass="1"/></body>
    <body pos="1 0 0"><joint name="b" type="hinge"/><geom size=".1" mass="1"/></body>
    <body pos="2 0 0"><joint name="c" type="hinge" actuatorfrcrange="-4 4"/>
      <geom size=".1" mass="1"/></body>
  </worldbody>
  <actuator>
    <motor joint="a" gear="2" ctrlrange="-5 6"/>
    <motor joint="b" gear="2" ctrllimited="false" forcerange="-3 3"/>
    <motor joint="c" gear="-2" ctrlrange="-5 5"/>
  </actuator>
</mujoco>
"""


def test_motor_limits_are_the_torques_mujoco_applies() -> None:
    """ctrlrange (× |gear|), forcerange (× |gear|) and the joint's actuatorfrcrange each cut
    the torque; JointMotors' limit is what reaches the joint at a saturating ctrl."""
    model = mujoco.MjModel.from_xml_string(MOTORS_XML)
    motors = JointMotors.of(model, ("a", "b", "c"))
    np.testing.assert_array_equal(motors.torque_limits, [10.0, 6.0, 4.0])
    data = mujoco.MjData(model)
    for sign in (1.0, -1.0):
        data.ctrl[:] = sign * 1e3 * np.sign(motors.gear)
        mujoco.mj_forward(model, data)
        upward = 12.0 if sign > 0 else 10.0  # a's ctrlrange is -5…6: the box keeps 5 · 2
        np.testing.assert_allclose(np.abs(data.qfrc_actuator), [upward, 6, 4])


def test_torque_limits_above_the_motors_are_refused() -> None:
    """MuJoCo would cut a torque above the motors' limits after the shield checked it."""
    above = np.array([87.0, 87.0, 87.0, 87.0, 36.0, 12.0, 12.0])
    message = r"torque_limits: expected at most the motors' limits \[12.0\] N·m on \['joint5'\]"
    with pytest.raises(InvalidInputError, match=message):
        InvarianceShield(gym.make(ENV_ID), torque_limits=above)
    InvarianceShield(gym.make(ENV_ID), torque_limits=np.minimum(above, 12.0))  # smaller: fine


def test_a_general_actuator_with_a_fixed_gain_is_a_motor_of_gear_times_gain() -> None:
    """gainprm[0] = 2.5 on a ⟨general⟩ actuator: τ = gear · gain · ctrl, the ctrl range cut
    at gear · gain · ctrl, the force range (on gain · ctrl) at gear · force."""
    model = mujoco.MjModel.from_xml_string(
        """
        <mujoco><worldbody>
          <body><joint name="a" type="hinge"/><geom size=".1" mass="1"/></body>
          <body pos="1 0 0"><joint name="b" type="hinge"/><geom size=".1" mass="1"/></body>
        </worldbody><actuator>
          <general joint="a" gear="2" gainprm="2.5" ctrlrange="-4 4"/>
          <general joint="b" gear="2" gainprm="2.5" ctrllimited="false" forcerange="-3 3"/>
        </actuator></mujoco>"""
    )
    motors = JointMotors.of(model, ("a", "b"))
    np.testing.assert_array_equal(motors.gear, [5.0, 5.0])
    np.testing.assert_array_equal(motors.torque_limits, [20.0, 6.0])
    data = mujoco.MjData(model)
    data.ctrl[:] = [0.3, 0.1]
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.qfrc_actuator, motors.gear * data.ctrl)
    data.ctrl[:] = 1e3
    mujoco.mj_forward(model, data)
    np.testing.assert_allclose(data.qfrc_actuator, motors.torque_limits)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda m: m.opt.__setattr__("disableflags", int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)),
         "actuation is disabled"),
        (lambda m: m.actuator_dyntype.__setitem__(0, int(mujoco.mjtDyn.mjDYN_FILTER)),
         "expected no activation dynamics"),
        (lambda m: m.opt.__setattr__("disableactuator", 1), "its group 0 is disabled"),
        (lambda m: m.actuator_gainprm.__setitem__((1, 0), 2.0),
         "the model's actuators have changed since"),
    ],
)  # fmt: skip
def test_motors_that_do_not_apply_the_shields_torque_are_refused(change, match) -> None:
    """No torque (actuation off), a lagging one (activation dynamics), or one the env's own
    stepping scales by a gear it read before the gain changed."""
    raw = gym.make(ENV_ID)
    change(raw.unwrapped.model)
    with pytest.raises(InvalidInputError, match=match):
        InvarianceShield(raw)
