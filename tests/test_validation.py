"""Bad input of every kind gets one line naming the field, what was expected and what was got.

The probes of issue 15 (env options, shield options, actions, the order of calls) each
check the error class and the exact message start; valid values of every numeric type
(int, float, numpy scalars) still work, and out-of-range actions are clipped and counted.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded

from safe_invariance_env import InvarianceShield
from safe_invariance_env.constraints import (
    JointPositionLimits,
    JointVelocityLimits,
    MovingSpheres,
    static_centers,
)
from safe_invariance_env.core.validation import (
    FieldCheck,
    require_array,
    require_bool,
    require_integer,
    require_interval,
    require_names,
    require_real,
    require_vector,
)
from safe_invariance_env.envs import HumanConfig, PandaHumanConfig, PandaHumanEnv, PushConfig
from safe_invariance_env.errors import InvalidInputError, InvalidTypeError, SafeInvarianceError
from safe_invariance_env.robots.panda import panda_limits

ENV_ID = "SafeInvariance/PandaHuman-v0"


@contextmanager
def raises_one_line(kind: type[Exception], message: str) -> Iterator[None]:
    """The block raises a package error of ``kind``, one line starting with ``message``."""
    with pytest.raises(kind) as caught:
        yield
    text = str(caught.value)
    assert isinstance(caught.value, SafeInvarianceError)
    assert "\n" not in text, text
    assert text.startswith(message), text


# -- the helpers ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "value", [2, 2.0, np.int64(2), np.int32(2), np.float32(2.0), np.float64(2.0), np.array(2.0)]
)
def test_every_numeric_type_is_a_real_number(value) -> None:
    result = require_real(value, "x", low=0.0, low_open=True)
    assert result == 2.0 and type(result) is float


@pytest.mark.parametrize(
    ("value", "got"),
    [
        (True, "bool True"),
        (np.bool_(False), "bool np.False_"),
        ("2", "str '2'"),
        (None, "NoneType"),
    ],
)
def test_booleans_strings_and_none_are_not_real_numbers(value, got: str) -> None:
    with raises_one_line(InvalidTypeError, f"x: expected a finite number > 0 s, got {got}"):
        require_real(value, "x", low=0.0, low_open=True, unit="s")


@pytest.mark.parametrize(
    ("bounds", "value", "message"),
    [
        ({}, np.nan, "x: expected a finite number, got nan"),
        ({}, np.inf, "x: expected a finite number, got inf"),
        ({"low": 0.0}, -1, "x: expected a finite number >= 0, got -1"),
        ({"low": 0.0, "low_open": True}, 0, "x: expected a finite number > 0, got 0"),
        ({"high": 0.0, "high_open": True}, 0.0, "x: expected a finite number < 0, got 0.0"),
        ({"low": 0.0, "high": 1.0}, 1.5, "x: expected a finite number in [0, 1], got 1.5"),
        ({"low": 0.0, "high": 1.0, "low_open": True}, 0, "x: expected a finite number in (0, 1]"),
        ({"unit": "m"}, np.nan, "x: expected a finite number, in m, got nan"),
    ],
)
def test_real_number_bounds(bounds: dict, value, message: str) -> None:
    with raises_one_line(InvalidInputError, message):
        require_real(value, "x", **bounds)


def test_integers() -> None:
    assert require_integer(np.int64(3), "n", low=1) == 3
    assert type(require_integer(np.int64(3), "n")) is int
    for bad, got in ((True, "bool True"), (3.0, "float 3.0"), ("3", "str '3'")):
        with raises_one_line(InvalidTypeError, f"n: expected an integer >= 1, got {got}"):
            require_integer(bad, "n", low=1)
    with raises_one_line(InvalidInputError, "n: expected an integer >= 1, got 0"):
        require_integer(0, "n", low=1)


@pytest.mark.parametrize(
    ("kind", "value", "message"),
    [
        (InvalidInputError, [0.1, 0.2], "v: expected 3 finite numbers, in m, got [0.1, 0.2]"),
        (InvalidInputError, 0.1, "v: expected 3 finite numbers, in m, got 0.1"),  # no broadcast
        (InvalidInputError, [0, np.nan, 0], "v: expected 3 finite numbers, in m, got [0, nan, 0]"),
        (InvalidInputError, [[1, 2], [3]], "v: expected 3 finite numbers, in m, got [[1, 2], [3]]"),
        (InvalidTypeError, "abc", "v: expected 3 finite numbers, in m, got str 'abc'"),
        (InvalidTypeError, [True, False, True], "v: expected 3 finite numbers, in m, got list"),
        (InvalidTypeError, {"a": 1}, "v: expected 3 finite numbers, in m, got dict {'a': 1}"),
    ],
)
def test_bad_vectors(kind: type[Exception], value, message: str) -> None:
    with raises_one_line(kind, message):
        require_vector(value, "v", 3, unit="m")


def test_good_arrays_and_an_empty_one() -> None:
    assert require_vector([1, np.float32(2.5), 3], "v", 3).tolist() == [1.0, 2.5, 3.0]
    assert require_array([[0, 0, 1]], "rows", (None, 3)).shape == (1, 3)
    with raises_one_line(InvalidInputError, "r: expected one or more finite numbers > 0, got []"):
        require_vector([], "r", low=0.0, low_open=True)


def test_a_large_bad_array_is_shown_on_one_shortened_line() -> None:
    with pytest.raises(InvalidInputError) as caught:
        require_vector(np.zeros((40, 40)), "v", 3)
    text = str(caught.value)
    assert text.startswith("v: expected 3 finite numbers, got array([[0., 0., 0., ..., 0.")
    assert "\n" not in text and text.endswith("…") and len(text) < 150


def test_intervals() -> None:
    assert require_interval([np.int64(1), 2.5], "p", low=0.0) == (1.0, 2.5)
    for value in ((2.0, 1.0), (-1.0, 1.0), 5, (0.0, np.inf)):
        with raises_one_line(InvalidInputError, "p: expected (min, max) with 0 <= min <= max s"):
            require_interval(value, "p", low=0.0, unit="s")
    with raises_one_line(InvalidInputError, "p: expected (min, max) with 0 < min <= max s, got"):
        require_interval((0, 1), "p", low=0.0, low_open=True, unit="s")


def test_bools_and_names() -> None:
    assert require_bool(np.bool_(True), "b") is True
    for value, got in ((1, "int 1"), ("yes", "str 'yes'"), (None, "NoneType None")):
        with raises_one_line(InvalidTypeError, f"b: expected True or False, got {got}"):
            require_bool(value, "b")
    assert require_names(["hand", "ee"], "n") == ("hand", "ee")
    expected = "n: expected a non-empty list of names (str), got"
    for kind, value, got in (
        (InvalidTypeError, "hand", "str 'hand'"),
        (InvalidTypeError, [1], "[1]"),
        (InvalidInputError, [], "[]"),
    ):
        with raises_one_line(kind, f"{expected} {got}"):
            require_names(value, "n")


def test_field_check_stores_normalised_values_under_the_prefixed_name() -> None:
    fields = SimpleNamespace(speed=np.float32(1.5), box=[1, 2, 3])
    check = FieldCheck(fields, "human.")
    assert check.real("speed", low=0.0) == 1.5 and type(fields.speed) is float
    assert check.vector("box", 3) == (1.0, 2.0, 3.0) and fields.box == (1.0, 2.0, 3.0)
    fields.box = [1, 2]
    with raises_one_line(InvalidInputError, "human.box: expected 3 finite numbers, got [1, 2]"):
        check.vector("box", 3)


# -- PandaHuman-v0 options -----------------------------------------------------------------

#: (gym.make options, error class, message start). gym.make appends its own "was raised
#: from the environment creator …" to a TypeError; the message still starts with ours.
ENV_PROBES = [
    (
        {"episode_seconds": "abc"},
        InvalidTypeError,
        "episode_seconds: expected a finite number > 0 s, got str 'abc'",
    ),
    (
        {"episode_seconds": 0},
        InvalidInputError,
        "episode_seconds: expected a finite number > 0 s, got 0",
    ),
    (
        {"human": {"radii": "big"}},
        InvalidTypeError,
        "human.radii: expected one or more finite numbers > 0, in m, got str 'big'",
    ),
    (
        {"human": {"radii": [0.4, -0.1]}},
        InvalidInputError,
        "human.radii: expected one or more finite numbers > 0, in m, got [0.4, -0.1]",
    ),
    (
        {"goal_low": [0.1, 0.2]},
        InvalidInputError,
        "goal_low: expected 3 finite numbers, in m, got [0.1, 0.2]",
    ),
    (
        {"weight_distance": float("nan")},
        InvalidInputError,
        "weight_distance: expected a finite number, got nan",
    ),
    (
        {"weight_success": float("inf")},
        InvalidInputError,
        "weight_success: expected a finite number, got inf",
    ),
    ({"frame_skip": True}, InvalidTypeError, "frame_skip: expected an integer >= 1, got bool True"),
    ({"frame_skip": 2.5}, InvalidTypeError, "frame_skip: expected an integer >= 1, got float 2.5"),
    ({"frame_skip": 0}, InvalidInputError, "frame_skip: expected an integer >= 1, got 0"),
    (
        {"gravity_compensation": "no"},
        InvalidTypeError,
        "gravity_compensation: expected True or False, got str 'no'",
    ),
    (
        {"conflict_probability": 2},
        InvalidInputError,
        "conflict_probability: expected a finite number in [0, 1], got 2",
    ),
    (
        {"goal_tolerance": -0.1},
        InvalidInputError,
        "goal_tolerance: expected a finite number >= 0 m, got -0.1",
    ),
    (
        {"table_height": float("nan")},
        InvalidInputError,
        "table_height: expected a finite number, in m, got nan",
    ),
    (
        {"protected_points": "ee"},
        InvalidTypeError,
        "protected_points: expected a non-empty list of robot points (str), got str 'ee'",
    ),
    ({"human_csv": 3}, InvalidTypeError, "human_csv: expected a CSV path or None, got int 3"),
    (
        {"human": "abc"},
        InvalidTypeError,
        "human: expected a dict of HumanConfig fields, got str 'abc'",
    ),
    (
        {"human": {"peak_speed": "1"}},
        InvalidTypeError,
        "human.peak_speed: expected a finite number > 0 m/s, got str '1'",
    ),
    (
        {"human": {"peak_speed": -1}},
        InvalidInputError,
        "human.peak_speed: expected a finite number > 0 m/s, got -1",
    ),
    (
        {"human": {"max_acceleration": 0}},
        InvalidInputError,
        "human.max_acceleration: expected a finite number > 0 m/s², got 0",
    ),
    (
        {"human": {"min_speed_fraction": 0}},
        InvalidInputError,
        "human.min_speed_fraction: expected a finite number in (0, 1], got 0",
    ),
    (
        {"human": {"pause": 1}},
        InvalidInputError,
        "human.pause: expected (min, max) with 0 <= min <= max s, got 1",
    ),
    (
        {"human": {"offsets": "a"}},
        InvalidTypeError,
        "human.offsets: expected an array of shape (1, 3) of finite numbers, in m, got str 'a'",
    ),
    (
        {"human": {"radii": [0.4, 0.1]}},
        InvalidInputError,
        "human.offsets: expected an array of shape (2, 3) of finite numbers, in m, got",
    ),
    (
        {"human": {"workspace_high": [1, 1]}},
        InvalidInputError,
        "human.workspace_high: expected 3 finite numbers, in m, got [1, 1]",
    ),
    (
        {"human": {"keep_out_radius": -1}},
        InvalidInputError,
        "human.keep_out_radius: expected a finite number >= 0 m, got -1",
    ),
    ({"pushes": 3}, InvalidTypeError, "pushes: expected a dict of PushConfig fields, got int 3"),
    (
        {"pushes": {"rate": "x"}},
        InvalidTypeError,
        "pushes.rate: expected a finite number >= 0 pushes/s, got str 'x'",
    ),
    (
        {"pushes": {"rate": -1}},
        InvalidInputError,
        "pushes.rate: expected a finite number >= 0 pushes/s, got -1",
    ),
    (
        {"pushes": {"magnitude": 5}},
        InvalidInputError,
        "pushes.magnitude: expected (min, max) with 0 <= min <= max N, got 5",
    ),
    (
        {"pushes": {"magnitude": ["a", "b"]}},
        InvalidTypeError,
        "pushes.magnitude: expected (min, max) with 0 <= min <= max N, got list ['a', 'b']",
    ),
    (
        {"pushes": {"duration": (0, 1)}},
        InvalidInputError,
        "pushes.duration: expected (min, max) with 0 < min <= max s, got (0, 1)",
    ),
    (
        {"pushes": {"bodies": "hand"}},
        InvalidTypeError,
        "pushes.bodies: expected a non-empty list of link names (str), got str 'hand'",
    ),
    (
        {"pushes": {"measured": "yes"}},
        InvalidTypeError,
        "pushes.measured: expected True or False, got str 'yes'",
    ),
    (
        {"pushes": {"schedule": "abc"}},
        InvalidInputError,
        "pushes.schedule: expected rows of (t0, duration > 0, fx, fy, fz) in time order, not "
        "overlapping; got 'abc'",
    ),
]


@pytest.mark.parametrize(("options", "kind", "message"), ENV_PROBES)
def test_bad_env_options(options: dict, kind: type[Exception], message: str) -> None:
    with raises_one_line(kind, message):
        gym.make(ENV_ID, **options)


def test_env_options_of_every_numeric_type_work_and_are_stored_as_python_numbers() -> None:
    options = {
        "frame_skip": np.int64(10),
        "episode_seconds": np.float32(0.5),
        "goal_low": np.array([0.3, -0.5, 0.15]),
        "goal_high": [np.float64(0.7), 0.5, 0.7],
        "goal_tolerance": 0,
        "conflict_probability": np.float64(0.5),
        "initial_joint_noise": np.int32(0),
        "weight_distance": 2,
        "weight_control": np.float16(0.5),
        "gravity_compensation": np.bool_(True),
        "human": {"radii": np.array([0.3]), "peak_speed": np.int64(1), "pause": [0, 1]},
        "pushes": {"rate": np.float32(1.0), "magnitude": np.array([5, 10]), "bodies": ["hand"]},
    }
    env = gym.make(ENV_ID, **options)
    config = env.unwrapped.config
    assert config.frame_skip == 10 and type(config.frame_skip) is int
    assert config.episode_seconds == 0.5 and type(config.episode_seconds) is float
    assert config.goal_low == (0.3, -0.5, 0.15)
    assert config.human.radii == (0.3,) and config.human.pause == (0.0, 1.0)
    assert config.pushes.magnitude == (5.0, 10.0) and config.pushes.bodies == ("hand",)
    assert config.gravity_compensation is True
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.zeros(7, dtype=np.float32))
    assert np.isfinite(reward) and info["time"] == pytest.approx(0.01)
    env.close()


def test_configs_built_from_lists_numpy_or_tuples_are_equal() -> None:
    assert PandaHumanConfig(goal_low=np.array([0.3, -0.5, 0.15])) == PandaHumanConfig()
    assert HumanConfig(radii=[0.4], offsets=np.zeros((1, 3)), pause=[0, 1]) == HumanConfig()
    scheduled = PushConfig(schedule=[[0.5, 0.2, 10, 0, 0]])
    assert scheduled.schedule == ((0.5, 0.2, 10.0, 0.0, 0.0),)
    assert PushConfig(magnitude=np.array([10, 40]), bodies=["hand"]) == PushConfig()


# -- InvarianceShield options --------------------------------------------------------------

SHIELD_PROBES = [
    (
        {"torque_limits": "big"},
        InvalidTypeError,
        "torque_limits: expected one or more finite numbers > 0, in N·m, got str 'big'",
    ),
    (
        {"torque_limits": np.inf},
        InvalidInputError,
        "torque_limits: expected one or more finite numbers > 0, in N·m, got inf",
    ),
    (
        {"torque_limits": [np.inf] * 7},
        InvalidInputError,
        "torque_limits: expected one or more finite numbers > 0, in N·m, got [inf,",
    ),
    (
        {"torque_limits": [1.0, 2.0, 3.0]},
        InvalidInputError,
        "torque_limits: expected 7 finite numbers > 0, in N·m, got [1.0, 2.0, 3.0]",
    ),
    ({"margin": "x"}, InvalidTypeError, "margin: expected a distance >= 0 m, got str 'x'"),
    ({"margin": -1.0}, InvalidInputError, "margin: expected a distance >= 0 m, got -1.0"),
    (
        {"disturbance_bound": -1},
        InvalidInputError,
        "disturbance_bound: expected a finite number >= 0, got -1",
    ),
    ({"drift": "a"}, InvalidTypeError, "drift: expected a finite number >= 0, got str 'a'"),
    ({"gamma": "fast"}, InvalidTypeError, "gamma: expected a finite number < 0 y/s^r, got str"),
    ({"solver": "nope"}, KeyError, "unknown solver 'nope'; available: active_set"),
    ({"mode": "fast"}, InvalidInputError, "mode: expected one of ('sampled', 'paper'), got 'fast'"),
    (
        {"plant": "rk4"},
        InvalidInputError,
        "plant: expected one of ('continuous', 'semi_implicit_euler'), got 'rk4'",
    ),
]


@pytest.mark.parametrize(("options", "kind", "message"), SHIELD_PROBES)
def test_bad_shield_options(options: dict, kind: type[Exception], message: str) -> None:
    env = gym.make(ENV_ID)
    try:
        with raises_one_line(kind, message):
            InvarianceShield(env, **options)
    finally:
        env.close()


def test_shield_options_of_every_numeric_type_work() -> None:
    limits = panda_limits().torque
    env = InvarianceShield(
        gym.make(ENV_ID),
        margin=np.float32(1e-3),
        disturbance_bound=np.int64(0),
        drift=0,
        gamma=np.float64(-18.0),
        torque_limits=[float(x) for x in limits],
    )
    assert env.shield.disturbance_bound == 0.0
    env.reset(seed=0)
    info = env.step(np.zeros(7))[4]
    assert info["feasible"]
    env.close()


# -- actions, call order, the shield's nominal torque --------------------------------------


@pytest.mark.parametrize("shielded", [False, True])
def test_bad_actions(shielded: bool) -> None:
    env = InvarianceShield(gym.make(ENV_ID)) if shielded else gym.make(ENV_ID)
    env.reset(seed=0)
    try:
        for kind, action, got in (
            (InvalidTypeError, {"a": 1}, "dict {'a': 1}"),
            (InvalidTypeError, "up", "str 'up'"),
            (InvalidInputError, np.zeros(3), "array([0., 0., 0.])"),
            (InvalidInputError, np.full(7, np.nan), "array([nan, nan, nan, nan, nan, nan, nan])"),
        ):
            with raises_one_line(kind, f"action: expected 7 finite numbers, got {got}"):
                env.step(action)
    finally:
        env.close()


@pytest.mark.parametrize("shielded", [False, True])
def test_step_before_reset(shielded: bool) -> None:
    raw = PandaHumanEnv()
    env = InvarianceShield(raw) if shielded else raw
    try:
        message = "PandaHuman-v0: step() before reset(); call reset() first"
        with raises_one_line(ResetNeeded, message):
            env.step(np.zeros(7))
    finally:
        env.close()
    made = gym.make(ENV_ID)  # gym.make's order check answers first, with its own ResetNeeded
    env = InvarianceShield(made) if shielded else made
    try:
        with pytest.raises(ResetNeeded, match=re.escape("Cannot call env.step() before")):
            env.step(np.zeros(7))
    finally:
        env.close()


def test_torque_shield_names_a_wrong_shape_tau_nominal() -> None:
    env = InvarianceShield(gym.make(ENV_ID))
    env.reset(seed=0)
    base, shield = env.unwrapped, env.shield
    q, qdot = base.data.qpos.copy(), base.data.qvel.copy()
    state = env.model.evaluate(q, qdot, shield.points)
    try:
        for tau in (np.zeros(3), np.zeros((7, 1)), 1.0):
            message = f"tau_nominal: expected shape (7,), got {np.shape(tau)}"
            with raises_one_line(InvalidInputError, message):
                shield(0.0, q, qdot, tau)
            with raises_one_line(InvalidInputError, message):
                shield.from_state(state, 0.0, tau)
    finally:
        env.close()


# -- out-of-range actions: clipped, and counted in info ------------------------------------


def _rollout(actions) -> list[tuple[np.ndarray, float, dict]]:
    env = gym.make(ENV_ID)
    env.reset(seed=3)
    steps = [env.step(action) for action in actions]
    env.close()
    return [(obs, reward, info) for obs, reward, _, _, info in steps]


def test_out_of_range_actions_are_clipped_and_reported() -> None:
    big = np.array([1e6, -1e6, 0.5, 2.0, -1.0, 1.0, 0.0])
    clipped = np.clip(big, -1.0, 1.0)
    inside = np.full(7, 0.25, dtype=np.float32)
    given = _rollout([big, inside, big])
    expected = _rollout([clipped, inside, clipped])
    for (obs, reward, info), (obs_ref, reward_ref, info_ref) in zip(given, expected, strict=True):
        np.testing.assert_array_equal(obs, obs_ref)
        assert reward == reward_ref
        assert info["reward_control"] == info_ref["reward_control"]
    assert [info["action_clipped"] for _, _, info in given] == [True, False, True]
    assert [info["action_clipped"] for _, _, info in expected] == [False, False, False]


def test_info_has_exactly_the_documented_keys() -> None:
    info = _rollout([np.zeros(7)])[0][2]
    assert set(info) == {
        "reward_distance",
        "reward_control",
        "reward_success",
        "reward_progress",
        "reward_precision",
        "cost",
        "min_distance",
        "h_max",
        "violations",
        "limit_violations",
        "first_violation_substep",
        "tau_applied",
        "tau_nominal",
        "push_force",
        "goal_distance",
        "time",
        "action_clipped",
    }
    assert info["action_clipped"] is False


# -- constraint constructors ---------------------------------------------------------------


def test_constraint_constructors_name_a_wrong_type() -> None:
    centers = static_centers([[0.5, 0.0, 0.5]])
    with raises_one_line(InvalidTypeError, "max_speed: expected None or a bound > 0 m/s, got str"):
        MovingSpheres(["ee"], centers, 0.1, max_speed="x")
    with raises_one_line(InvalidTypeError, "lower: expected one or more numbers or ±inf, got str"):
        JointPositionLimits("a", [1.0])
    with raises_one_line(
        InvalidInputError, "upper: expected one or more numbers or ±inf, got [nan]"
    ):
        JointPositionLimits([-1.0], [np.nan])
    with raises_one_line(InvalidTypeError, "limit: expected one or more numbers or ±inf, got str"):
        JointVelocityLimits("x")
    unlimited = JointPositionLimits([-np.inf, -1.0], [np.inf, 1.0])  # ±inf: no limit there
    assert unlimited.labels == ("q_max[1]", "q_min[1]")
