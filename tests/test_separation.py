"""The ISO/TS 15066 view of evaluation: braking probes and the protective separation
distance (evaluation/separation.py)."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import safe_invariance_env  # noqa: F401  (registers the env)
from safe_invariance_env.errors import InvalidInputError
from safe_invariance_env.evaluation import evaluate, separation_table
from safe_invariance_env.evaluation.separation import (
    STOPPED,
    Stop,
    braking_stop,
    braking_torque,
    protective_separation,
)

ENV_ID = "SafeInvariance/PandaHuman-v1"


def test_the_braking_torque_keeps_the_box_and_the_direction() -> None:
    limits = np.array([10.0, 10.0])
    np.testing.assert_allclose(braking_torque(np.zeros(2), np.array([4.0, -2.0]), limits),
                               [-4.0, 2.0])  # fmt: skip
    tau = braking_torque(np.array([3.0, 0.0]), np.array([40.0, 20.0]), limits)
    np.testing.assert_allclose(tau, [-10.0, -6.5])  # s = 13/40 on both joints
    assert (np.abs(braking_torque(np.array([12.0, 0.0]), np.ones(2), limits)) <= limits).all()


def test_a_braking_probe_stops_the_arm_and_leaves_the_env_alone() -> None:
    base = gym.make(ENV_ID).unwrapped
    base.reset(seed=0)
    robot, points = base.robot_model(), tuple(base.config.protected_points)
    data = base.data
    at_rest = braking_stop(robot, data, points, base.limits.torque)
    assert at_rest.time == 0.0 and (at_rest.distances == 0.0).all()
    data.qvel[:7] = 1.5
    qpos, qvel = data.qpos.copy(), data.qvel.copy()
    scratch = mujoco.MjData(base.model)
    moving = braking_stop(robot, data, points, base.limits.torque, scratch)
    assert 0.0 < moving.time < 1.0 and (moving.distances > 0.0).all()
    assert np.abs(scratch.qvel[:7]).max() < STOPPED
    np.testing.assert_array_equal(data.qpos, qpos)
    np.testing.assert_array_equal(data.qvel, qvel)
    # a point cannot travel further than its top speed for the whole stop
    speed = np.linalg.norm(robot.evaluate_data(data, points).jacobians @ data.qvel[:7], axis=1)
    assert (moving.distances <= speed * moving.time + 1e-9).all()


def test_the_protective_separation_distance_is_iso_ts_15066_eq_1() -> None:
    stop = Stop(0.1, np.array([0.02, 0.05]))
    required = protective_separation(np.array([1.0, 0.5]), np.array([0.4, 0.0]), 0.001, stop,
                                     intrusion=0.1, uncertainty=0.01)  # fmt: skip
    np.testing.assert_allclose(required, [1.0 * 0.101 + 0.4 * 0.001 + 0.02 + 0.11,
                                          0.5 * 0.101 + 0.05 + 0.11])  # fmt: skip
    assert np.isinf(protective_separation(0.0, 0.0, 0.001, Stop(np.inf, np.zeros(1)))).all()


def test_evaluate_reports_the_iso_view_per_protected_point() -> None:
    rows, _ = evaluate(["zero"], {"episode_seconds": 1.0}, {}, episodes=2, settings=(True,),
                       workers=1, trace=False, progress=False, separation_period=0.2)  # fmt: skip
    view = rows[0]["iso_15066"]
    points = gym.make(ENV_ID).unwrapped.config.protected_points
    assert set(view["points"]) == set(points)
    assert view["probes"] == 2 * 5  # 50 env steps of 20 ms, a probe every 10
    assert all(np.isfinite(p["min_margin"]) for p in view["points"].values())
    assert "| zero | on |" in separation_table(rows)
    with pytest.raises(InvalidInputError, match="separation_period"):
        evaluate(["zero"], {}, {}, episodes=1, workers=1, separation_period=-1.0)
