"""A measured human (``MovingSpheres(prediction="measured")``): the exact-chain check never
asks the sensor for the future and bounds the next output from ‖c̈‖ ≤ a instead
(docs/guarantee.md §4, P5′ for a measured human)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from chain_check import ExactChainCheck
from controllers import CONTROLLERS

from safe_invariance_env import InvarianceShield
from safe_invariance_env.constraints import MovingSpheres
from safe_invariance_env.errors import InvalidInputError
from safe_invariance_env.robots.model import RobotState
from safe_invariance_env.wrappers.safety_monitor import SafetyMonitor

ENV_ID = "SafeInvariance/PandaHuman-v0"
SCENARIO = {"conflict_probability": 1.0, "pushes": {"rate": 1.0}}


class FutureAsked(AssertionError):
    """A sensor was asked where the human will be."""


def _sensor(base):
    """The env's human as a sensor sees it: at the current simulation time only."""

    def measured(t: float):
        if t > base.data.time + 1e-12:
            raise FutureAsked(f"asked for t = {t} at time {base.data.time}")
        return base.human_state(t)

    return measured


def _shield(prediction: str, backend: str) -> InvarianceShield:
    base = gym.make(ENV_ID, **SCENARIO)
    human, *others = base.unwrapped.shield_constraints()
    sensed = MovingSpheres(
        human.points,
        _sensor(base.unwrapped),
        human.radii,
        max_speed=human.max_speed,
        max_acceleration=human.max_acceleration,
        prediction=prediction,
    )
    return InvarianceShield(base, constraints=[sensed, *others], backend=backend)


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_a_measured_human_keeps_lemma_2s_invariant_without_asking_for_the_future(backend):
    """The adversarial controller drives into a measured human, with pushes: the shield
    never asks the sensor for a time ahead, every accepted step keeps the exact chain's
    invariant (Φ(y_{k+1}, w_{k+1}) ≤ 0 with the true next centres), and no true constraint
    is violated before a premise break. The same sensor behind ``prediction="model"`` is
    asked for t + Δt."""
    env = _shield("measured", backend)
    assert env.unwrapped.shield_loop is None  # a sensor is not the env's own human
    monitor, check = SafetyMonitor(env), ExactChainCheck(env.shield)
    for seed in (0, 1):
        rng = np.random.default_rng(seed)
        obs, _ = monitor.reset(seed=seed)
        check.episode()
        for _ in range(60):
            obs, *_ = monitor.step(CONTROLLERS["adversarial"](env.unwrapped, obs, rng))
        assert monitor.episode_totals.violations_before_premise_break == 0
    assert check.counts["steps"] > 2000
    assert check.counts["phi > 0"] == 0 and check.counts["y > 0"] == 0, check.worst
    modelled = _shield("model", backend)
    modelled.reset(seed=0)
    with pytest.raises(FutureAsked):
        modelled.step(np.zeros(7))


def test_the_measured_bound_covers_every_motion_within_the_acceleration_bound() -> None:
    """y(t + Δt) ≤ r − ‖p⁺ − (c + Δt ċ)‖ + ½ a Δt² for every c̈ with ‖c̈‖ ≤ a, and the bound
    is reached when c̈ points from p⁺ through the centre at full a."""
    rng = np.random.default_rng(0)
    a, dt, radius = 10.0, 1e-3, 0.4
    for _ in range(200):
        c, c_dot = rng.normal(0.0, 0.5, 3), rng.normal(0.0, 1.0, 3)
        p_next = c + rng.normal(0.0, 0.3, 3) + 0.45 * rng.choice([-1.0, 1.0], 3)
        state = _point_state(p_next)
        constraint = MovingSpheres(
            ["p"],
            lambda t, c=c, c_dot=c_dot: (c[None], c_dot[None], np.zeros((1, 3))),
            [radius],
            max_acceleration=a,
            prediction="measured",
        )
        bound = constraint.next_values(state, 0.0, dt)[0]
        for acceleration in rng.normal(0.0, 1.0, (20, 3)):
            acceleration *= a * rng.uniform() / np.linalg.norm(acceleration)
            c_next = c + dt * c_dot + 0.5 * dt * dt * acceleration
            assert radius - np.linalg.norm(p_next - c_next) <= bound + 1e-15
        away = p_next - (c + dt * c_dot)
        worst = c + dt * c_dot + 0.5 * dt * dt * a * away / np.linalg.norm(away)
        assert radius - np.linalg.norm(p_next - worst) == pytest.approx(bound, abs=1e-15)


def _point_state(p: np.ndarray) -> RobotState:
    """A one-joint RobotState whose only point ``p`` is at ``p`` (m)."""
    return RobotState(
        q=np.zeros(1),
        qdot=np.zeros(1),
        mass_matrix=np.eye(1),
        bias=np.zeros(1),
        point_index={"p": 0},
        positions=p[None],
        jacobians=np.zeros((1, 3, 1)),
        jdot_qdot=np.zeros((1, 3)),
        jacobian_dots=np.zeros((1, 3, 1)),
    )


def test_prediction_is_checked() -> None:
    centers = lambda t: (np.zeros((1, 3)),) * 3  # noqa: E731
    with pytest.raises(InvalidInputError, match="prediction: expected one of"):
        MovingSpheres(["ee"], centers, [0.4], prediction="guess")
    with pytest.raises(InvalidInputError, match="needs max_acceleration"):
        MovingSpheres(["ee"], centers, [0.4], prediction="measured")
