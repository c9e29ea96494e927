"""Pinocchio and MuJoCo back ends on the shipped Panda: agreement and finite differences."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from safe_invariance_env.core import InvalidInputError
from safe_invariance_env.robots import (
    PANDA_HOME,
    PANDA_XML,
    MujocoRobotModel,
    PinocchioRobotModel,
    UnknownNameError,
    panda_limits,
)

POINTS = ["ee", "hand", "link4", "link6"]


@pytest.fixture(scope="module")
def mj_model() -> MujocoRobotModel:
    return MujocoRobotModel(mujoco.MjModel.from_xml_path(str(PANDA_XML)))


@pytest.fixture(scope="module")
def pin_model() -> PinocchioRobotModel:
    return PinocchioRobotModel.from_file(PANDA_XML)


def random_states(count: int, seed: int = 0):
    limits = panda_limits()
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield (
            rng.uniform(limits.position_lower, limits.position_upper),
            rng.normal(scale=1.5, size=7),
        )


def test_panda_description_facts() -> None:
    limits = panda_limits()
    np.testing.assert_array_equal(limits.torque, [87, 87, 87, 87, 12, 12, 12])
    np.testing.assert_array_equal(limits.velocity, [2.175] * 4 + [2.61] * 3)
    assert limits.position_lower[3] == -3.0718 and limits.position_upper[5] == 3.7525
    model = mujoco.MjModel.from_xml_path(str(PANDA_XML))
    assert model.opt.timestep == 0.001
    assert not model.geom_contype.any() and not model.geom_conaffinity.any()  # no contact
    assert not model.dof_armature.any() and not model.dof_damping.any()


def test_pinocchio_and_mujoco_agree_from_the_same_mjcf(mj_model, pin_model) -> None:
    assert mj_model.joint_names == pin_model.joint_names
    for q, qdot in random_states(50):
        a = mj_model.evaluate(q, qdot, POINTS)
        b = pin_model.evaluate(q, qdot, POINTS)
        np.testing.assert_allclose(a.mass_matrix, b.mass_matrix, atol=1e-8, rtol=0)
        np.testing.assert_allclose(a.bias, b.bias, atol=1e-8, rtol=0)
        for name in POINTS:
            pa, pb = a.point(name), b.point(name)
            np.testing.assert_allclose(pa.position, pb.position, atol=1e-8, rtol=0)
            np.testing.assert_allclose(pa.jacobian, pb.jacobian, atol=1e-8, rtol=0)
            np.testing.assert_allclose(pa.jdot_qdot, pb.jdot_qdot, atol=1e-8, rtol=0)


@pytest.mark.parametrize("backend", ["mj_model", "pin_model"])
def test_jacobians_match_finite_differences(backend: str, request: pytest.FixtureRequest) -> None:
    model = request.getfixturevalue(backend)
    eps = 1e-6
    for q, qdot in random_states(10, seed=1):
        state = model.evaluate(q, qdot, POINTS)
        for name in POINTS:
            J = state.point(name).jacobian
            numeric = np.column_stack(
                [
                    (
                        model.evaluate(q + eps * e, qdot, [name]).point(name).position
                        - model.evaluate(q - eps * e, qdot, [name]).point(name).position
                    )
                    / (2 * eps)
                    for e in np.eye(7)
                ]
            )
            np.testing.assert_allclose(J, numeric, atol=1e-8)
            # J̇q̇ = d/dt J(q(t)) q̇ along q(t) = q + t q̇.
            J_plus = model.evaluate(q + eps * qdot, qdot, [name]).point(name).jacobian
            J_minus = model.evaluate(q - eps * qdot, qdot, [name]).point(name).jacobian
            np.testing.assert_allclose(
                state.point(name).jdot_qdot, (J_plus - J_minus) @ qdot / (2 * eps), atol=1e-6
            )


def test_bias_and_mass_match_mujoco_forward_dynamics(mj_model) -> None:
    """q̈ from M q̈ = τ − (C q̇ + g) equals mj_forward's qacc."""
    model = mj_model.model
    data = mujoco.MjData(model)
    rng = np.random.default_rng(2)
    for q, qdot in random_states(10, seed=2):
        tau = rng.normal(scale=20.0, size=7)
        data.qpos[:], data.qvel[:], data.qfrc_applied[:] = q, qdot, tau
        mujoco.mj_forward(model, data)
        state = mj_model.evaluate(q, qdot)
        np.testing.assert_allclose(
            state.solve_mass(tau - state.bias), data.qacc, rtol=1e-9, atol=1e-9
        )


def test_mujoco_subset_of_joints_on_a_model_with_objects() -> None:
    """Only the chosen joints form the state, as for Gymnasium's Pusher (arm + object)."""
    xml = PANDA_XML.read_text().replace(
        "<worldbody>",
        '<worldbody><body name="puck" pos="0.5 0 0.05"><joint name="puck_x" type="slide" '
        'axis="1 0 0"/><inertial pos="0 0 0" mass="0.2" diaginertia="1e-3 1e-3 1e-3"/></body>',
    )
    model = mujoco.MjModel.from_xml_string(xml)
    arm = MujocoRobotModel(model, joints=[f"joint{i}" for i in range(1, 8)])
    full = MujocoRobotModel(mujoco.MjModel.from_xml_path(str(PANDA_XML)))
    assert model.nv == 8 and arm.joint_names == full.joint_names
    a = arm.evaluate(PANDA_HOME, np.ones(7), ["ee"])
    b = full.evaluate(PANDA_HOME, np.ones(7), ["ee"])
    np.testing.assert_allclose(a.mass_matrix, b.mass_matrix, atol=1e-12)
    np.testing.assert_allclose(a.point("ee").jacobian, b.point("ee").jacobian, atol=1e-12)


def test_unknown_names_list_the_valid_ones(mj_model, pin_model) -> None:
    with pytest.raises(
        UnknownNameError, match=r"unknown point 'gripper'; valid points: ee, world, link0"
    ):
        mj_model.evaluate(PANDA_HOME, np.zeros(7), ["gripper"])
    with pytest.raises(UnknownNameError, match=r"unknown point 'gripper'; valid points: universe"):
        pin_model.evaluate(PANDA_HOME, np.zeros(7), ["gripper"])
    with pytest.raises(
        UnknownNameError, match=r"unknown joint 'elbow'; valid joints: joint1, joint2"
    ):
        MujocoRobotModel(mj_model.model, joints=["joint1", "elbow"])


def test_bad_states_and_files(mj_model, tmp_path) -> None:
    with pytest.raises(InvalidInputError, match=r"q: expected shape \(7,\), got \(6,\)"):
        mj_model.evaluate(np.zeros(6), np.zeros(7))
    with pytest.raises(InvalidInputError, match=r"qdot: expected finite values, got NaN/inf"):
        mj_model.evaluate(PANDA_HOME, [0, 0, np.nan, 0, 0, 0, 0])
    with pytest.raises(FileNotFoundError, match="robot description not found"):
        PinocchioRobotModel.from_file(tmp_path / "missing.urdf")
    (tmp_path / "robot.sdf").write_text("<sdf/>")
    with pytest.raises(
        InvalidInputError, match=r"expected a .urdf or .xml \(MJCF\) file, got 'robot.sdf'"
    ):
        PinocchioRobotModel.from_file(tmp_path / "robot.sdf")


def test_mujoco_states_do_not_share_buffers(mj_model) -> None:
    # A state must keep its values after the model evaluates the next one (a shield step
    # keeps its state's rows; a test compares two states).
    (q1, v1), (q2, v2) = random_states(2, seed=3)
    first = mj_model.evaluate(q1, v1, POINTS)
    kept = {name: np.copy(getattr(first, name)) for name in ("mass_matrix", "jacobians")}
    mj_model.evaluate(q2, v2, POINTS)
    for name, value in kept.items():
        np.testing.assert_array_equal(getattr(first, name), value, err_msg=name)


def test_a_joint_left_out_of_the_chosen_chain_is_refused() -> None:
    """A passive pole on a driven cart (InvertedPendulum-v5): M couples the hinge to the
    slider, so the slider's M and bias alone would mispredict its acceleration."""
    import gymnasium as gym

    model = gym.make("InvertedPendulum-v5").unwrapped.model
    with pytest.raises(InvalidInputError, match="joint 'hinge' is not among the chosen joints"):
        MujocoRobotModel(model, joints=["slider"])
    MujocoRobotModel(model, joints=["slider", "hinge"])  # the whole chain: fine


def test_a_point_that_joints_outside_the_model_move_is_refused() -> None:
    """Reacher-v5's target hangs from two slide joints the shield does not control, and
    PandaHuman-v0's goal marker is a mocap body: ``evaluate`` would put them where qpos0 or
    the model's mocap put them, not where they are (an attacker's Reacher constraint on the
    target went 1.1 mm in, unreported). The arm's own points are fine."""
    import gymnasium as gym

    reacher = MujocoRobotModel(gym.make("Reacher-v5").unwrapped.model, joints=["joint0", "joint1"])
    with pytest.raises(InvalidInputError, match="point 'target' moves with a joint outside"):
        reacher.evaluate(np.zeros(2), np.zeros(2), ["fingertip", "target"])
    reacher.evaluate(np.zeros(2), np.zeros(2), ["fingertip"])
    panda = gym.make("SafeInvariance/PandaHuman-v0").unwrapped.robot_model()
    with pytest.raises(InvalidInputError, match=r"point 'goal' moves with .* a mocap body"):
        panda.point_addresses(["ee", "goal"])
