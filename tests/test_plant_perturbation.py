"""PandaHuman's ``plant_perturbation``: a plant that is not the shield's model (P1′).

The env draws the plant per episode from its seed; the shield keeps the nominal model (a
MuJoCo copy, or Pinocchio from the MJCF) and the bounds. Shielded with the bounds, the
adversarial nominal does not violate and no premise breaks; told there is no model error,
the same episode violates and the residual monitor names it.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import safe_invariance_env  # noqa: F401  (registers the envs)
from safe_invariance_env.errors import InvalidInputError
from safe_invariance_env.evaluation.study import CONTROLLERS
from safe_invariance_env.robots import PANDA_XML, PinocchioRobotModel
from safe_invariance_env.shield import ModelError
from safe_invariance_env.wrappers import InvarianceShield
from safe_invariance_env.wrappers.stepping import physics_step

RANGES = {"mass": 0.1, "inertia": 0.1, "motor_constant": 0.05, "coulomb": 0.5, "viscous": 0.2}


def _env(**options: object) -> gym.Env:
    return gym.make("SafeInvariance/PandaHuman-v1", plant_perturbation=RANGES, **options)


def test_bad_ranges_are_named() -> None:
    with pytest.raises(InvalidInputError, match=r"plant_perturbation\.mass"):
        gym.make("SafeInvariance/PandaHuman-v1", plant_perturbation={"mass": 1.5})
    with pytest.raises(InvalidInputError, match=r"plant_perturbation\.coulomb"):
        gym.make("SafeInvariance/PandaHuman-v1", plant_perturbation={"coulomb": -1.0})
    with pytest.raises(InvalidInputError, match="unknown option"):
        gym.make("SafeInvariance/PandaHuman-v1", plant_perturbation={"masses": 0.1})


def test_the_plant_is_drawn_per_episode_from_the_seed_and_the_model_kept() -> None:
    env, plain = _env().unwrapped, gym.make("SafeInvariance/PandaHuman-v1").unwrapped
    nominal = env.nominal_model.body_mass.copy()
    env.reset(seed=4)
    first = env.plant_drawn
    plain.reset(seed=4)
    np.testing.assert_array_equal(env.goal, plain.goal)  # drawn last at reset: the same goal
    env.reset(seed=5)
    assert env.plant_drawn != first
    env.reset(seed=4)
    assert env.plant_drawn == first
    for key, bound in (("mass_factor", "mass"), ("inertia_factor", "inertia"),
                       ("motor_gain", "motor_constant")):  # fmt: skip
        assert np.all(np.abs(np.array(first[key]) - 1.0) <= RANGES[bound]), key
    for key in ("coulomb", "viscous"):
        drawn = np.array(first[key])
        assert np.all((drawn >= 0.0) & (drawn <= RANGES[key])) and drawn.any(), key
    np.testing.assert_array_equal(env.nominal_model.body_mass, nominal)
    assert env.robot_model().model is env.nominal_model
    assert not np.array_equal(env.model.body_mass, nominal)
    hand, link7 = env.model.body("hand").id, env.model.body("link7").id
    ratio = env.model.body_mass / np.where(nominal > 0, nominal, 1.0)
    assert ratio[hand] == pytest.approx(ratio[link7])  # welded: one rigid body
    assert env.model_error == ModelError(**RANGES)


def test_the_motors_apply_the_perturbed_torque() -> None:
    """τ_p = (1 + ε) ⊙ τ − f_c sign(q̇) − f_v q̇ at the physics step's start velocity."""
    env = _env().unwrapped
    env.reset(seed=1)
    data, motors = env.data, env.joint_motors
    data.qvel[:7] = [0.5, -0.5, 0.2, -0.2, 1.0, -1.0, 0.0]
    start = data.qvel[:7].copy()
    tau = np.array([3.0, -3.0, 2.0, -2.0, 1.0, -1.0, 0.5])
    ctrl = np.zeros(env.model.nu)
    ctrl[motors.actuators] = tau / motors.gear
    physics_step(env.model, data, ctrl, motors, None, None, env.plant.applied)
    drawn = env.plant_drawn
    expected = (
        np.array(drawn["motor_gain"]) * tau
        - np.array(drawn["coulomb"]) * np.sign(start)
        - np.array(drawn["viscous"]) * start
    )
    np.testing.assert_allclose(data.actuator_force[motors.actuators], expected, rtol=1e-12)


def _rollout(env: gym.Env, steps: int, seed: int) -> tuple[int, set[str], int]:
    """(violating physics steps, premise breaks seen, physics steps) of the adversarial
    nominal for ``steps`` env steps."""
    base = env.unwrapped
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    violations, broken = 0, set()
    for _ in range(steps):
        obs, _, _, _, info = env.step(CONTROLLERS["adversarial"](base, obs, rng))
        violations += info["violations"] + info["limit_violations"]
        broken |= set(info["premise_broken"])
    return violations, broken, steps * base.frame_skip


@pytest.mark.parametrize("robot", ["mujoco", "pinocchio"])
def test_the_bounds_keep_the_adversary_out_and_their_absence_does_not(robot: str) -> None:
    model = PinocchioRobotModel.from_file(PANDA_XML) if robot == "pinocchio" else None
    robust = InvarianceShield(_env(), model=model)
    violations, broken, _ = _rollout(robust, 25, seed=2)
    assert violations == 0 and not broken, (violations, broken)
    told_nothing = InvarianceShield(_env(), model=model, model_error={})
    violations, broken, _ = _rollout(told_nothing, 25, seed=2)
    assert violations > 0  # the test can fail: the same episode violates without the term
    assert "unmodelled_force" in broken  # and the premise monitor says why


def test_a_plant_beyond_the_stated_bounds_is_reported() -> None:
    env = gym.make("SafeInvariance/PandaHuman-v1", plant_perturbation={"mass": 0.4, "inertia": 0.4})
    shield = InvarianceShield(env, model_error={"mass": 0.02, "inertia": 0.02})
    _, broken, _ = _rollout(shield, 10, seed=0)
    assert "unmodelled_force" in broken


def test_a_model_of_another_robot_needs_a_stated_model_error() -> None:
    with pytest.raises(InvalidInputError, match="model_error"):
        InvarianceShield(
            gym.make("SafeInvariance/PandaHuman-v1"),
            model=PinocchioRobotModel.from_file(PANDA_XML),
        )


def test_the_model_error_command_refuses_bad_ranges_before_running(capsys) -> None:
    from safe_invariance_env.cli import model_error

    assert model_error.main(["--mass", "1.5", "--physics-steps", "1"]) == 2
    assert "plant_perturbation.mass" in capsys.readouterr().err


def test_a_delayed_env_applies_each_torque_late_and_a_shield_refuses_it() -> None:
    env = gym.make("SafeInvariance/PandaHuman-v1", actuation_delay=1).unwrapped
    env.reset(seed=0)
    data, motors = env.data, env.joint_motors
    applied = []
    for torque in (np.full(7, 2.0), np.full(7, -1.0)):
        ctrl = np.zeros(env.model.nu)
        ctrl[motors.actuators] = torque / motors.gear
        physics_step(env.model, data, ctrl, motors, None, None, env._motors)
        applied.append(data.actuator_force[motors.actuators].copy())
    np.testing.assert_array_equal(applied[0], 0.0)  # nothing commanded before
    np.testing.assert_allclose(applied[1], 2.0, rtol=1e-12)  # the first command, one step late
    with pytest.raises(InvalidInputError, match=r"actuation_delay=1.*does not cover"):
        InvarianceShield(gym.make("SafeInvariance/PandaHuman-v1", actuation_delay=1))
    with pytest.raises(InvalidInputError, match="actuation_delay"):
        gym.make("SafeInvariance/PandaHuman-v1", actuation_delay=-1)


def test_the_state_error_reaches_the_observation_only() -> None:
    error = {"position": 1e-3, "velocity": 0.05}
    env = InvarianceShield(gym.make("SafeInvariance/PandaHuman-v1", state_error=error))
    base = env.unwrapped
    obs, _ = env.reset(seed=2)
    for _ in range(3):
        obs, _, _, _, info = env.step(env.action_space.sample())
    q, qdot = base.data.qpos[:7], base.data.qvel[:7]
    steps = obs[:7] / 1e-3
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-3)  # on the quantum (float32)
    assert np.abs(obs[:7] - q).max() <= 0.5e-3 + 1e-6
    noise = obs[7:14] - qdot
    assert 0.0 < np.abs(noise).max() <= 0.05 + 1e-6
    assert info["premise_ok"]  # the shield reads the simulator's state, exact
    # the noise has a stream of its own: the episode (goal, human, pushes) is the same
    noisy = gym.make("SafeInvariance/PandaHuman-v1", state_error=error).unwrapped
    plain = gym.make("SafeInvariance/PandaHuman-v1").unwrapped
    noisy.reset(seed=2)
    plain.reset(seed=2)
    for env in (noisy, plain):
        for _ in range(100):
            env.step(np.zeros(7))
    np.testing.assert_array_equal(noisy.data.qpos, plain.data.qpos)
    assert noisy.pushes.force(5.0) is None or np.array_equal(
        noisy.pushes.force(5.0), plain.pushes.force(5.0)
    )
    with pytest.raises(InvalidInputError, match=r"state_error\.velocity"):
        gym.make("SafeInvariance/PandaHuman-v1", state_error={"velocity": -1.0})
