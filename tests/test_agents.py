"""Nominal controllers: the impedance controller holds p_des, interfaces, bad inputs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import safe_invariance_env  # noqa: F401
from safe_invariance_env.controllers import (
    AdversarialController,
    ImpedanceController,
    RandomController,
    ZeroController,
    make_controller,
)
from safe_invariance_env.core.validation import InvalidInputError

ENV_ID = "SafeInvariance/PandaHuman-v0"
#: No pushes, the human far above the arm (its waypoints at z >= 1.6 m).
QUIET = {
    "pushes": {"rate": 0.0},
    "conflict_probability": 0.0,
    "human": {"workspace_low": [-0.9, -0.9, 1.6], "workspace_high": [1.3, 0.9, 2.2]},
}


def hold_error(controller, p_des, frame_skip: int = 1, seconds: float = 4.0) -> np.ndarray:
    env = gym.make(ENV_ID, frame_skip=frame_skip, episode_seconds=seconds, **QUIET)
    obs, _ = env.reset(seed=3)
    errors, done = [], False
    while not done:
        obs, _, _, done, info = env.step(controller(obs))
        errors.append(np.linalg.norm(obs[14:17] - p_des))
        assert info["min_distance"] > 0.5  # the human really is out of the way
    env.close()
    return np.array(errors)


def test_impedance_controller_holds_p_des_within_a_millimetre() -> None:
    p_des = np.array([0.40, 0.10, 0.42])  # ~0.14 m from the start pose
    errors = hold_error(ImpedanceController(p_des=p_des), p_des)
    assert errors[0] > 0.05
    assert errors[len(errors) // 2 :].max() < 1e-3  # last 2 s at 1 kHz
    # the same check fails for a controller that does not track
    assert hold_error(ZeroController(), p_des)[-1] > 0.05


def test_impedance_controller_without_p_des_tracks_the_goal() -> None:
    env = gym.make(ENV_ID, frame_skip=1, episode_seconds=3.0, **QUIET)
    obs, _ = env.reset(seed=5)
    controller, done = ImpedanceController(), False
    while not done:
        obs, _, _, done, info = env.step(controller(obs))
    assert info["goal_distance"] < 5e-3


def test_adversarial_controller_drives_the_end_effector_toward_the_human() -> None:
    env = gym.make(ENV_ID, pushes={"rate": 0.0})
    obs, _ = env.reset(seed=0)
    toward = obs[20:23] / np.linalg.norm(obs[20:23])
    before = obs[14:17].copy()
    obs, *_ = env.step(AdversarialController()(obs))
    assert (obs[14:17] - before) @ toward > 0.0


@pytest.mark.parametrize(
    "controller", [ImpedanceController(), ZeroController(), RandomController(0)], ids=repr
)
def test_controllers_are_callables_and_sb3_style_policies(controller) -> None:
    env = gym.make(ENV_ID)
    obs, _ = env.reset(seed=1)
    action = controller(obs)
    assert action.shape == (7,)
    assert np.abs(action).max() <= 1.0
    controller.reset(4)
    predicted, state = controller.predict(obs, deterministic=True)
    assert predicted.shape == (7,)
    assert state is None
    assert controller(np.stack([obs, obs])).shape == (2, 7)
    assert env.action_space.contains(predicted)


def test_random_controller_is_reproducible_from_its_seed() -> None:
    obs = gym.make(ENV_ID).reset(seed=0)[0]
    first, second = RandomController(7), RandomController(7)
    assert np.array_equal(first(obs), second(obs))


def test_bad_observations_and_names_give_clear_errors() -> None:
    with pytest.raises(InvalidInputError, match=r"23 \+ 6·S.*got shape \(5,\)"):
        ImpedanceController()(np.zeros(5))
    obs = gym.make(ENV_ID).reset(seed=0)[0].astype(float)
    obs[3] = np.nan
    with pytest.raises(InvalidInputError, match="NaN"):
        ZeroController()(obs)
    with pytest.raises(InvalidInputError, match=r"unknown policy 'pid'.*adversarial"):
        make_controller("pid")
    with pytest.raises(InvalidInputError, match="p_des: expected 3 finite numbers"):
        ImpedanceController(p_des=[0.1, 0.2])
    with pytest.raises(InvalidInputError, match="damping: expected a gain >= 0"):
        ImpedanceController(damping=-1.0)
    with pytest.raises(FileNotFoundError, match="trained model not found"):
        make_controller("ppo:/nonexistent/model.zip")


def test_a_model_trained_on_another_env_is_refused(tmp_path) -> None:
    from stable_baselines3 import PPO

    other = PPO("MlpPolicy", gym.make("Pendulum-v1"), n_steps=64, batch_size=64, device="cpu")
    other.save(tmp_path / "pendulum.zip")
    with pytest.raises(InvalidInputError, match="model was trained for observation_space"):
        make_controller(str(tmp_path / "pendulum.zip"), gym.make(ENV_ID))
