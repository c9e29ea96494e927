"""SafeInvariance/PandaHuman-v0: API conformance, determinism, human motion, pushes, telemetry."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import yaml
from stable_baselines3.common.env_checker import check_env

import safe_invariance_env  # noqa: F401  (registers the env)
from safe_invariance_env import InvarianceShield
from safe_invariance_env.core import InvalidInputError
from safe_invariance_env.envs import (
    HumanConfig,
    MinimumJerkHuman,
    PandaHumanConfig,
    PandaHumanV1Env,
    PushConfig,
    PushProcess,
    ReplayHuman,
)
from safe_invariance_env.robots import PANDA_XML, MujocoRobotModel, PinocchioRobotModel

ENV_ID = "SafeInvariance/PandaHuman-v0"
#: Every reward term in info; the reward is their sum.
REWARD_TERMS = (
    "reward_distance",
    "reward_control",
    "reward_success",
    "reward_progress",
    "reward_precision",
)
CONFIG = Path(__file__).parents[1] / "configs" / "panda_human.yaml"


def rollout(env: gym.Env, seed: int, steps: int, actions: np.ndarray | None = None):
    obs, _ = env.reset(seed=seed)
    trace = [obs]
    rewards, infos = [], []
    for k in range(steps):
        action = np.zeros(7) if actions is None else actions[k]
        obs, reward, _, _, info = env.step(action)
        trace.append(obs)
        rewards.append(reward)
        infos.append(info)
    return np.array(trace), np.array(rewards), infos


def test_sb3_check_env_passes() -> None:
    env = gym.make(ENV_ID)
    check_env(env.unwrapped, warn=True)


def test_default_yaml_is_the_default_config() -> None:
    options = yaml.safe_load(CONFIG.read_text())
    v1 = PandaHumanConfig.from_options({}, PandaHumanV1Env.push_defaults)
    assert PandaHumanConfig.from_options(options) == v1
    assert dataclasses.replace(v1, pushes=PushConfig()) == PandaHumanConfig()  # v0: pushes


def test_same_seed_same_rollout_and_reward_is_sum_of_terms() -> None:
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (60, 7))
    first = rollout(gym.make(ENV_ID), 7, 60, actions)
    second = rollout(gym.make(ENV_ID), 7, 60, actions)
    np.testing.assert_array_equal(first[0], second[0])
    np.testing.assert_array_equal(first[1], second[1])
    for a, b in zip(first[2], second[2], strict=True):
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    different = rollout(gym.make(ENV_ID), 8, 5, actions)
    assert not np.array_equal(first[0][:6], different[0])
    for reward, info in zip(first[1], first[2], strict=True):
        terms = [value for key, value in info.items() if key.startswith("reward_")]
        assert len(terms) == len(REWARD_TERMS)
        assert reward == pytest.approx(sum(terms), abs=1e-12)


def test_episode_is_truncated_at_ten_seconds() -> None:
    env = gym.make(ENV_ID, pushes={"rate": 0.0})
    env.reset(seed=0)
    for step in range(500):
        _, _, terminated, truncated, info = env.step(np.zeros(7))
        assert not terminated
        assert truncated == (step == 499)
    assert info["time"] == pytest.approx(10.0)


@pytest.mark.parametrize("seed", range(5))
def test_human_derivatives_match_finite_differences_and_speed_is_capped(seed: int) -> None:
    config = HumanConfig(radii=(0.4, 0.2), offsets=((0, 0, 0), (0.3, 0, -0.2)), peak_speed=1.2)
    human = MinimumJerkHuman(config, np.random.default_rng(seed))
    times = np.linspace(0.0, 20.0, 4001)
    eps = 1e-5
    speeds = []
    for t in times:
        c, c_dot, c_ddot = human(t)
        c_plus, c_dot_plus, _ = human(t + eps)
        c_minus, c_dot_minus, _ = human(max(t - eps, 0.0))
        span = t + eps - max(t - eps, 0.0)
        np.testing.assert_allclose(c_dot, (c_plus - c_minus) / span, atol=1e-6)
        np.testing.assert_allclose(c_ddot, (c_dot_plus - c_dot_minus) / span, atol=1e-4)
        np.testing.assert_allclose(c[1] - c[0], [0.3, 0, -0.2], atol=1e-12)  # rigid offset
        speeds.append(np.linalg.norm(c_dot[0]))
        # Every sphere stays clear of the base keep-out cylinder.
        assert (
            np.hypot(c[:, 0], c[:, 1]) >= config.keep_out_radius + np.array([0.4, 0.2]) - 1e-9
        ).all()
    assert max(speeds) <= 1.2 + 1e-9
    assert max(speeds) > 0.5  # it does move


def test_replay_human_from_csv(tmp_path: Path) -> None:
    t = np.linspace(0, 2, 41)
    path = tmp_path / "hand.csv"
    rows = "\n".join(f"{ti},{0.6 + 0.1 * ti},{np.sin(ti)},{0.5}" for ti in t)
    path.write_text("time,x,y,z\n" + rows)
    human = ReplayHuman(path, [0.4], max_speed=1.6)  # it peaks at 1.005 m/s
    c, c_dot, _ = human(1.0)
    np.testing.assert_allclose(c[0], [0.7, np.sin(1.0), 0.5], atol=1e-4)
    np.testing.assert_allclose(c_dot[0], [0.1, np.cos(1.0), 0.0], atol=1e-3)
    env = gym.make(ENV_ID, human_csv=str(path), human={"peak_speed": 1.6})
    env.reset(seed=0)
    env.step(np.zeros(7))
    path.write_text("time,x\n0,1\n")
    with pytest.raises(InvalidInputError, match="expected >= 4 rows of time, x, y, z"):
        ReplayHuman(path, [0.4])


def test_zero_action_human_walks_into_the_arm_in_some_episodes() -> None:
    """Documented: without a shield, ~20-30 % of default episodes put the arm in a sphere."""
    env = gym.make(ENV_ID)
    hit = 0
    episodes = 20
    for seed in range(episodes):
        _, _, infos = rollout(env, seed, 500)
        costs = [info["cost"] for info in infos]
        hit += any(costs)
        for info in infos:  # cost and telemetry agree
            assert info["cost"] == float(info["violations"] > 0)
            assert (info["min_distance"] < 0) == (info["cost"] > 0)
            assert info["h_max"] >= -info["min_distance"]
    print(f"zero action, no shield: {hit}/{episodes} episodes with cost > 0")
    assert hit >= 3


def test_pushes_move_the_arm_and_are_measured() -> None:
    still = gym.make(ENV_ID, pushes={"rate": 0.0})
    pushed = gym.make(ENV_ID, pushes={"rate": 3.0, "magnitude": [30.0, 40.0]})
    calm, _, _ = rollout(still, 3, 100)
    moved, _, infos = rollout(pushed, 3, 100)
    ee_gap = np.abs(calm[:, 14:17] - moved[:, 14:17]).max()
    print(f"largest end-effector deviation caused by pushes: {ee_gap:.3f} m")
    assert ee_gap > 0.05
    forces = np.array([info["push_force"] for info in infos])
    assert np.linalg.norm(forces, axis=1).max() >= 20.0
    np.testing.assert_allclose(
        moved[1:, -3:], forces, rtol=1e-6, atol=1e-6
    )  # F/T reading (float32)
    hidden = gym.make(ENV_ID, pushes={"rate": 3.0, "measured": False})
    obs, _, _ = rollout(hidden, 3, 50)
    assert not obs[:, -3:].any()


def test_push_profile_is_smooth_and_bounded() -> None:
    process = PushProcess(PushConfig(rate=2.0, magnitude=(10, 20)), np.random.default_rng(0))
    times = np.arange(0, 20, 1e-3)
    forces = np.array(
        [process.force(t) if process.force(t) is not None else np.zeros(3) for t in times]
    )
    magnitude = np.linalg.norm(forces, axis=1)
    assert magnitude.max() <= 20.0 + 1e-9 and magnitude.max() > 10.0
    assert np.abs(np.diff(forces, axis=0)).max() < 20.0 * 2 * np.pi * 1e-3 / 0.2 + 1e-9


def test_torque_filter_runs_every_physics_step_and_its_torque_is_applied() -> None:
    env = gym.make(ENV_ID, pushes={"rate": 0.0}).unwrapped
    calls = []

    def beyond_limit(model, data, tau_nominal: np.ndarray, tau_ext: np.ndarray) -> np.ndarray:
        calls.append(float(data.time))
        return np.array([100.0, 0, 0, 0, 0, 0, 5.0])  # joint 1 beyond its 87 N·m limit

    env.torque_filter = beyond_limit
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(7))
    assert len(calls) == 20
    np.testing.assert_allclose(np.diff(calls), 1e-3)
    np.testing.assert_allclose(info["tau_applied"], [87.0, 0, 0, 0, 0, 0, 5.0])


def test_nominal_torque_is_scaled_action_plus_gravity() -> None:
    env = gym.make(ENV_ID, pushes={"rate": 0.0}).unwrapped
    seen = {}

    def keep(model, data, tau_nominal: np.ndarray, tau_ext: np.ndarray) -> np.ndarray:
        seen["nominal"], seen["gravity"] = tau_nominal.copy(), env.gravity_torque()
        return tau_nominal

    env.torque_filter = keep
    env.reset(seed=0)
    action = np.array([0.5, -0.5, 0, 0, 1, 0, -1])
    env.step(action)
    np.testing.assert_allclose(seen["nominal"], action * env.limits.torque + seen["gravity"])


def test_gravity_compensation_holds_the_arm() -> None:
    env = gym.make(ENV_ID, pushes={"rate": 0.0})
    obs, _, _ = rollout(env, 0, 50)
    assert np.abs(obs[:, 7:14]).max() < 1e-6  # q̇ stays 0 at rest


def test_models_agree_on_the_scene() -> None:
    env = gym.make(ENV_ID).unwrapped
    scene = MujocoRobotModel(env.model, joints=[f"joint{i}" for i in range(1, 8)])
    pin_model = PinocchioRobotModel.from_file(PANDA_XML)
    rng = np.random.default_rng(0)
    for _ in range(10):
        q, qdot = rng.uniform(-1.5, 1.5, 7), rng.normal(size=7)
        a, b = scene.evaluate(q, qdot), pin_model.evaluate(q, qdot)
        np.testing.assert_allclose(a.mass_matrix, b.mass_matrix, atol=1e-8, rtol=0)
        np.testing.assert_allclose(a.bias, b.bias, atol=1e-8, rtol=0)


def test_rgb_array_rendering_works_headless() -> None:
    env = gym.make(ENV_ID, render_mode="rgb_array", width=96, height=80)
    env.reset(seed=0)
    env.step(np.zeros(7))
    frame = env.render()
    env.close()
    assert frame.shape == (80, 96, 3) and frame.dtype == np.uint8
    assert frame.std() > 5  # not a blank image


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"frame_skip": 0}, r"frame_skip: expected an integer >= 1, got 0"),
        (
            {"human": {"radii": [-0.4]}},
            r"human\.radii: expected one or more finite numbers > 0, in m",
        ),
        ({"speed": 3}, r"unknown option\(s\) \['speed'\]; valid options: \["),
        ({"human": {"speeed": 3}}, r"human: unknown option\(s\) \['speeed'\]"),
        ({"pushes": {"rate": -1}}, r"pushes\.rate: expected a finite number >= 0 pushes/s, got -1"),
        ({"protected_points": ["elbow"]}, r"unknown point 'elbow'; valid points:"),
        ({"episode_seconds": 0}, r"episode_seconds: expected a finite number > 0 s, got 0"),
        (
            {"retreat_points": ["link2"]},
            r"retreat_points: expected protected points \['link3', .*\], got \['link2'\]",
        ),
        (
            {"protected_points": ["link3", "ee"], "retreat_points": ["ee", "link3"]},
            r"retreat_points: expected some protected point left outside them",
        ),
        (
            {"human": {"keep_out_radius": 0.0}},
            r"retreat_points: .* expected human\.keep_out_radius > 0 m, got 0\.0",
        ),
    ],
)
def test_bad_options_fail_at_make(options: dict, message: str) -> None:
    with pytest.raises(InvalidInputError, match=message):
        gym.make(ENV_ID, **options)


def test_bad_action_is_rejected() -> None:
    env = gym.make(ENV_ID).unwrapped
    env.reset(seed=0)
    with pytest.raises(InvalidInputError, match=r"action: expected 7 finite numbers"):
        env.step(np.full(7, np.nan))


def test_config_fields_are_all_documented_in_the_yaml() -> None:
    options = yaml.safe_load(CONFIG.read_text())
    assert set(options) == {f.name for f in dataclasses.fields(PandaHumanConfig)}


def test_no_contact_is_possible() -> None:
    env = gym.make(ENV_ID).unwrapped
    assert not env.model.geom_contype.any() and not env.model.geom_conaffinity.any()
    assert env.model.opt.timestep == 0.001
    assert env.model.opt.integrator == int(mujoco.mjtIntegrator.mjINT_EULER)  # shield plant


def test_scheduled_pushes_act_when_given_and_bad_schedules_are_refused() -> None:
    from safe_invariance_env.envs.pushes import PushConfig, PushProcess

    process = PushProcess(PushConfig(schedule=((0.5, 0.2, 10.0, 0.0, 0.0),)), None)
    assert process.force(0.4) is None
    assert process.force(0.6)[0] == pytest.approx(10.0)  # the peak, half-way through
    assert process.force(0.8) is None
    for bad in (
        ((0.5, 0.2, 1.0, 0.0),),
        ((0.5, -0.2, 1, 0, 0),),
        ((1, 1, 0, 0, 0), (1.5, 1, 0, 0, 0)),
    ):
        with pytest.raises(InvalidInputError, match=r"pushes\.schedule: expected rows"):
            PushConfig(schedule=bad)


def _linear_recording(path: Path, start: float, end: float, x0: float, speed: float, ee) -> Path:
    """A hand moving along −x at ``speed`` m/s from ``start`` to ``end`` s: mid-motion at both."""
    t = np.arange(start, end + 1e-9, 0.01)
    x = x0 - speed * (t - start)
    rows = np.column_stack([t, x, np.full_like(t, ee[1]), np.full_like(t, ee[2])])
    np.savetxt(path, rows, delimiter=",", header="time,x,y,z", comments="")
    return path


def test_replay_human_runs_in_and_out_of_a_recording_that_starts_and_ends_moving(
    tmp_path: Path,
) -> None:
    path = _linear_recording(tmp_path / "hand.csv", 0.3, 0.8, 1.0, 1.0, (0.0, 0.2, 0.5))
    human = ReplayHuman(path, [0.4], max_speed=1.0, max_acceleration=10.0)
    times = np.arange(0.0, 1.2, 1e-4)
    c, c_dot, c_ddot = (np.array([human(t)[k][0] for t in times]) for k in range(3))
    # ċ and c̈ are the derivatives of the replayed c everywhere, run-in and run-out included.
    np.testing.assert_allclose(np.gradient(c, times, axis=0)[1:-1], c_dot[1:-1], atol=1e-3)
    jumps = np.array([0.2, 0.3, 0.8, 0.9])  # c̈ steps where the runs meet rest and spline
    smooth = np.abs(times[:, None] - jumps).min(axis=1) > 2e-4
    smooth[[0, -1]] = False
    np.testing.assert_allclose(np.gradient(c_dot, times, axis=0)[smooth], c_ddot[smooth], atol=1e-6)
    assert np.linalg.norm(c_dot, axis=1).max() <= 1.0 + 1e-9
    assert np.linalg.norm(c_ddot, axis=1).max() <= 10.0 + 1e-9
    # At rest before the run-in (0.3 − 0.1 s) and after the run-out (0.8 + 0.1 s).
    np.testing.assert_allclose(c_dot[times < 0.19], 0.0, atol=1e-12)
    np.testing.assert_allclose(c_dot[times > 0.91], 0.0, atol=1e-12)
    np.testing.assert_allclose(c_dot[(times > 0.31) & (times < 0.79)][:, 0], -1.0, atol=1e-6)


def test_replay_human_refuses_a_recording_beyond_the_declared_bounds(tmp_path: Path) -> None:
    fast = _linear_recording(tmp_path / "fast.csv", 0.0, 1.0, 1.0, 2.0, (0.0, 0.2, 0.5))
    with pytest.raises(InvalidInputError, match=r"fast.csv: the recording reaches 2 m/s"):
        ReplayHuman(fast, [0.4], max_speed=1.6)
    noisy = tmp_path / "noisy.csv"
    t = np.arange(0.0, 1.0, 0.01)
    jitter = np.random.default_rng(0).normal(0.0, 0.002, (t.size, 3))  # 2 mm capture noise
    np.savetxt(noisy, np.column_stack([t, np.array([0.8, 0.0, 0.5]) + jitter]), delimiter=",")
    with pytest.raises(InvalidInputError, match=r"max_acceleration = 10 m/s² .*smooth or resample"):
        ReplayHuman(noisy, [0.4])
    with pytest.raises(
        InvalidInputError, match=r"human\.max_acceleration: expected a finite number > 0 m/s²"
    ):
        gym.make(ENV_ID, human={"max_acceleration": 0.0})


def test_a_recording_that_starts_mid_motion_next_to_the_arm_is_no_silent_breach(
    tmp_path: Path,
) -> None:
    """The hand appears 5 cm from the end effector already moving at 1 m/s toward it.

    Replayed with a rest before the first sample and a jump to full speed (as before the
    run-in), the shield saw neither ċ nor c̈ coming: measured 32.9 mm inside the true
    sphere with every torque problem feasible. With the run-in, c, ċ, c̈ are consistent;
    any breach must follow a flagged premise break.
    """
    from safe_invariance_env import InvarianceShield
    from safe_invariance_env.wrappers.safety_monitor import SafetyMonitor

    options = {
        "frame_skip": 1,
        "episode_seconds": 1.5,
        "initial_joint_noise": 0.0,
        "protected_points": ["ee"],
        "human": {"radii": [0.4], "offsets": [[0.0, 0.0, 0.0]]},
        "pushes": {"rate": 0.0},
    }
    ee = gym.make(ENV_ID, **options).reset(seed=0)[0][14:17].astype(float)
    path = _linear_recording(tmp_path / "hand.csv", 0.3, 0.8, ee[0] + 0.45, 1.0, ee)
    totals = {}
    for shielded in (True, False):
        env = gym.make(ENV_ID, human_csv=str(path), **options)
        env = SafetyMonitor(InvarianceShield(env) if shielded else env)
        env.reset(seed=0)
        for _ in range(1500):
            env.step(np.zeros(7))
        totals[shielded] = env.episode_totals
    assert totals[True].violations_before_premise_break == 0
    assert totals[False].violations > 100  # the replayed hand does sweep through the arm


def test_joint_velocity_action_reaches_the_commanded_speed_and_holds_still() -> None:
    from safe_invariance_env.robots.panda import panda_limits

    env = gym.make(ENV_ID, action="joint_velocity", pushes={"rate": 0.0})
    env.reset(seed=1)
    command = np.array([0.4, -0.3, 0.2, 0.3, -0.5, 0.5, 0.6])
    for _ in range(8):  # the error halves every env step
        obs, *_ = env.step(command)
    speed = 0.5 * panda_limits().velocity  # the default joint_speed_fraction
    np.testing.assert_allclose(obs[7:14], command * speed, atol=0.01 * speed.max())
    for _ in range(8):
        obs, *_ = env.step(np.zeros(7))
    np.testing.assert_allclose(obs[7:14], 0.0, atol=0.01 * speed.max())
    with pytest.raises(InvalidInputError, match="action: expected one of"):
        gym.make(ENV_ID, action="position")


def test_ee_velocity_action_moves_the_hand_toward_the_goal_and_stops_there() -> None:
    env = gym.make(ENV_ID, action="ee_velocity", pushes={"rate": 0.0}, conflict_probability=0.0)
    assert env.action_space.shape == (3,)
    obs, _ = env.reset(seed=3)
    start = float(np.linalg.norm(obs[17:20]))
    obs, *_ = env.step(np.sign(obs[17:20]))  # toward the goal
    assert np.linalg.norm(obs[17:20]) < start
    for _ in range(100):  # 2 s of a proportional command: 8 (goal - p) / ee_speed
        obs, _, _, _, info = env.step(np.clip(16.0 * obs[17:20], -1.0, 1.0))
    assert info["goal_distance"] < 0.01
    held = obs[14:17].copy()
    for _ in range(100):  # 2 s of a zero command: the posture term must not move the hand
        obs, *_ = env.step(np.zeros(3))
    np.testing.assert_allclose(obs[14:17], held, atol=1e-3)
    np.testing.assert_allclose(obs[7:14], 0.0, atol=0.05)
    with pytest.raises(InvalidInputError, match="action: expected 3"):
        env.step(np.zeros(7))


def test_progress_reward_is_the_speed_at_which_the_goal_distance_falls() -> None:
    env = gym.make(ENV_ID, action="ee_velocity", weight_progress=2.0, pushes={"rate": 0.0})
    obs, _ = env.reset(seed=3)
    base = env.unwrapped
    distances = [float(np.linalg.norm(base.data.site_xpos[base._ee_site] - base.goal))]
    terms = []
    for sign in [1.0] * 5 + [-1.0] * 5:  # toward the goal, then away
        obs, reward, _, _, info = env.step(sign * np.sign(obs[17:20]))
        distances.append(info["goal_distance"])
        terms.append(info["reward_progress"])
        assert reward == pytest.approx(sum(info[key] for key in REWARD_TERMS))
    expected = 2.0 * -np.diff(distances) / 0.02  # w_p (d_before - d_after) / Δt_env
    np.testing.assert_allclose(terms, expected, rtol=1e-6)
    assert terms[4] > 0 > terms[-1]


def test_precision_reward_follows_the_goal_distance() -> None:
    """reward_precision = w_r (1 − tanh(d / goal_tolerance)) from far to near the goal."""
    env = gym.make(
        ENV_ID, action="ee_velocity", weight_precision=2.0, goal_tolerance=0.05, pushes={"rate": 0}
    )
    obs, _ = env.reset(seed=3)
    values, distances = [], []
    for _ in range(100):  # ṗ = (goal − p) / 0.1 s, at most 0.5 m/s per axis
        obs, reward, _, _, info = env.step(np.clip(obs[17:20] / 0.05, -1.0, 1.0))
        assert reward == pytest.approx(sum(info[key] for key in REWARD_TERMS))
        values.append(info["reward_precision"])
        distances.append(info["goal_distance"])
    np.testing.assert_allclose(values, 2.0 * (1.0 - np.tanh(np.array(distances) / 0.05)))
    assert min(distances) < 0.02 < max(distances)  # the run went from far to near the goal
    with pytest.raises(InvalidInputError, match=r"weight_precision: .* goal_tolerance > 0"):
        gym.make(ENV_ID, weight_precision=1.0, goal_tolerance=0.0)


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("ee_speed", 0.0, "ee_speed: expected a finite number > 0 m/s, got 0.0"),
        ("ee_speed", "fast", "ee_speed: expected"),
        ("null_space_gain", -1.0, "null_space_gain: expected a finite number >= 0"),
        ("weight_progress", float("nan"), "weight_progress: expected a finite number"),
    ],
)
def test_ee_velocity_options_are_checked(option: str, value: object, message: str) -> None:
    with pytest.raises((InvalidInputError, TypeError), match=message):
        gym.make(ENV_ID, action="ee_velocity", **{option: value})


def test_an_unknown_render_mode_is_refused_naming_the_valid_ones() -> None:
    with pytest.raises(InvalidInputError, match=r"render_mode: expected None or one of \['human'"):
        gym.make("SafeInvariance/PandaHuman-v0", render_mode="bogus")


@pytest.mark.parametrize("field", ["qpos", "qvel"])
def test_a_non_finite_state_is_refused_naming_the_field(field: str) -> None:
    env = gym.make("SafeInvariance/PandaHuman-v0")
    env.reset(seed=0)
    base = env.unwrapped
    state = {"qpos": base.data.qpos.copy(), "qvel": base.data.qvel.copy()}
    state[field][1] = np.nan
    with pytest.raises(InvalidInputError, match=f"set_state {field}: expected .* finite numbers"):
        base.set_state(state["qpos"], state["qvel"])
    shielded = InvarianceShield(gym.make("SafeInvariance/PandaHuman-v0"), backend="numpy")
    shielded.reset(seed=0)
    getattr(shielded.unwrapped.data, field)[2] = np.inf  # set past set_state
    with pytest.raises(InvalidInputError, match=f"{field}: the simulation state holds inf at"):
        shielded.step(np.zeros(shielded.action_space.shape))


def test_v1_pushes_within_its_declared_budget_and_v0_keeps_its_range() -> None:
    """PandaHuman-v1's pushes peak within V1_PUSH_MAGNITUDE; v0 (still registered) keeps
    10–40 N and declares no budget; a v1 push dict keeps v1's range for keys left out."""
    v1 = gym.make("SafeInvariance/PandaHuman-v1").unwrapped
    assert v1.config.pushes.magnitude == (2.0, 5.5) and v1.env_id == "PandaHuman-v1"
    assert v1.external_torque_budget[1] == 5.0
    pushed = gym.make("SafeInvariance/PandaHuman-v1", pushes={"rate": 2.0}).unwrapped
    assert pushed.config.pushes.magnitude == (2.0, 5.5)
    with pytest.warns(DeprecationWarning, match="out of date"):
        v0 = gym.make("SafeInvariance/PandaHuman-v0").unwrapped
    assert v0.config.pushes.magnitude == (10.0, 40.0) and v0.external_torque_budget is None


def test_the_episode_cost_is_the_sum_of_the_env_steps_costs() -> None:
    from controllers import CONTROLLERS

    from safe_invariance_env.wrappers.safety_monitor import SafetyMonitor

    env = SafetyMonitor(gym.make("SafeInvariance/PandaHuman-v1", episode_seconds=2.0,
                                 conflict_probability=1.0))  # fmt: skip
    obs, _ = env.reset(seed=3)
    rng, total, done = np.random.default_rng(3), 0.0, False
    while not done:  # unshielded, at the human: some env steps cost
        obs, _, terminated, truncated, info = env.step(
            CONTROLLERS["adversarial"](env.unwrapped, obs, rng)
        )
        total += info["cost"]
        done = terminated or truncated
    assert total > 0
    assert info["safety_episode"]["cost"] == total
