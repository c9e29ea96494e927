"""P1′: a plant that differs from the shield's model within stated bounds (docs/guarantee.md).

The bound ρ on the unmodelled torque (``core.robust``, ``shield.model_error``) is checked
on perturbed copies of the Panda's MuJoCo model stepped by MuJoCo itself: for random
states, torques, pushes and plants within the bounds, ‖τ_u‖ in the M̃⁻¹ norm stays at most
ρ, and the same samples exceed the bound without its inertial term. A closed-loop attacker
then drives a 2-link arm into a wall with ``margin=0`` on a plant that is heavier, whose
motors and friction push toward the wall within the bounds: y > 0 without the robust term,
y ≤ 0 with it.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from arms import planar_arm

from safe_invariance_env.constraints import HalfSpaces, JointPositionLimits, JointVelocityLimits
from safe_invariance_env.core.robust import UnmodelledTorque, box_energy_max, energy_norms
from safe_invariance_env.errors import InvalidInputError, InvalidTypeError, UnknownNameError
from safe_invariance_env.robots import (
    PANDA_XML,
    MujocoRobotModel,
    PinocchioRobotModel,
    panda_limits,
)
from safe_invariance_env.robots.mujoco_model import copy_model
from safe_invariance_env.shield import ShieldSettings, TorqueShield
from safe_invariance_env.shield.model_error import ModelError, ModelErrorBound

JOINTS = [f"joint{i}" for i in range(1, 8)]
ERROR = ModelError(mass=0.1, inertia=0.1, motor_constant=0.05, coulomb=0.5, viscous=0.2)


def _panda() -> tuple[mujoco.MjModel, MujocoRobotModel]:
    model = mujoco.MjModel.from_xml_path(str(PANDA_XML))
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    return model, MujocoRobotModel(model, JOINTS)


def test_model_error_fields_are_checked() -> None:
    for bad, field in (
        ({"mass": 1.0}, "mass"),
        ({"inertia": -0.1}, "inertia"),
        ({"motor_constant": float("nan")}, "motor_constant"),
        ({"coulomb": -1.0}, "coulomb"),
        ({"viscous": [0.1, -0.1]}, "viscous"),
    ):
        with pytest.raises(InvalidInputError, match=rf"model_error\.{field}"):
            ShieldSettings(model_error=bad)
    with pytest.raises(UnknownNameError, match="valid"):
        ShieldSettings(model_error={"masses": 0.1})
    with pytest.raises(InvalidTypeError, match="model_error"):
        ShieldSettings(model_error=0.1)  # type: ignore[arg-type]
    _, robot = _panda()
    box = panda_limits().torque
    with pytest.raises(InvalidInputError, match=r"model_error\.coulomb"):
        TorqueShield(robot, [HalfSpaces(["hand"], [0, 0, -1], 0.0)], tau_min=-box,
                     tau_max=box, model_error={"coulomb": [0.5, 0.5]})  # fmt: skip


def test_settings_with_a_model_error_round_trip() -> None:
    settings = ShieldSettings(model_error={"mass": 0.1, "coulomb": [0.5] * 7})
    assert isinstance(settings.model_error, ModelError)
    again = ShieldSettings.from_mapping(settings.as_dict())
    assert again == settings
    assert again.as_dict()["model_error"]["coulomb"] == [0.5] * 7


def test_the_body_shares_sum_to_the_bias_and_the_mass_matrix() -> None:
    model, robot = _panda()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    limits = panda_limits()
    for _ in range(5):
        q = rng.uniform(limits.position_lower, limits.position_upper)
        v = rng.uniform(-1.0, 1.0, 7) * limits.velocity
        data.qpos[:], data.qvel[:] = q, v
        mujoco.mj_forward(model, data)
        shares, masses = robot.body_terms(q, v)
        assert shares.shape == (len(robot.body_parts), 7)
        scale = 1.0 + np.abs(data.qfrc_bias).max()
        assert np.abs(shares.sum(axis=0) - data.qfrc_bias).max() < 1e-12 * scale
        full = np.zeros((7, 7))
        mujoco.mj_fullM(model, data, full)
        assert np.abs(masses.sum(axis=0) - full).max() < 1e-12 * (1.0 + np.abs(full).max())
        assert all(np.linalg.eigvalsh(m).min() > -1e-12 for m in masses)  # each M_b ⪰ 0
    assert "link7.mass" in robot.body_parts and "hand.inertia" in robot.body_parts


def test_pinocchio_read_from_a_file_has_mujocos_parts_link_by_link() -> None:
    """Pinocchio merges the hand into joint 7's body; read again per link, its parts are
    MuJoCo's (the parallel-axis inertia of link 7 and the hand with the mass parts)."""
    robot = PinocchioRobotModel.from_file(PANDA_XML)
    _, mujoco_robot = _panda()
    assert robot.body_parts == mujoco_robot.body_parts
    rng = np.random.default_rng(4)
    limits = panda_limits()
    for _ in range(3):
        q = rng.uniform(limits.position_lower, limits.position_upper)
        v = rng.uniform(-1.0, 1.0, 7) * limits.velocity
        shares, masses = robot.body_terms(q, v)
        state = robot.evaluate(q, v)
        assert np.abs(shares.sum(axis=0) - state.bias).max() < 1e-10
        assert np.abs(masses.sum(axis=0) - state.mass_matrix).max() < 1e-10
        theirs, their_masses = mujoco_robot.body_terms(q, v)
        assert np.abs(shares - theirs).max() < 1e-10
        assert np.abs(masses - their_masses).max() < 1e-10
    merged = PinocchioRobotModel(robot.model)  # a pin.Model as it is: merged joint bodies
    assert merged.body_parts[-1] == "joint7.inertia" and len(merged.body_parts) == 14


def test_the_box_maximum_is_the_largest_vertex() -> None:
    rng = np.random.default_rng(1)
    root = rng.normal(size=(4, 4))
    weight = root @ root.T
    center, radius = rng.normal(size=4), rng.uniform(0.1, 2.0, 4)
    inside = center + rng.uniform(-1.0, 1.0, (2000, 4)) * radius
    best = box_energy_max(weight, center, radius)
    assert energy_norms(weight, inside).max() <= best
    corners = center + np.sign(rng.normal(size=(2000, 4))) * radius
    assert energy_norms(weight, corners).max() == pytest.approx(best)
    # beyond EXACT_VERTEX_JOINTS the triangle bound: still above every point of the box
    root = rng.normal(size=(13, 13))
    weight, center, radius = root @ root.T, rng.normal(size=13), rng.uniform(0.1, 1.0, 13)
    corners = center + np.sign(rng.normal(size=(5000, 13))) * radius
    assert energy_norms(weight, corners).max() <= box_energy_max(weight, center, radius)


def test_a_point_block_is_bounded_over_the_whole_set() -> None:
    """block_effect ≥ ‖A τ_u‖₂ for τ_u drawn over the set (box ⊕ Σ ε g ⊕ ball)."""
    rng = np.random.default_rng(5)
    root = rng.normal(size=(4, 4))
    mass = root @ root.T + np.eye(4)
    vectors, errors = rng.normal(size=(3, 4)), np.array([0.1, 0.05, 0.1])
    unmodelled = UnmodelledTorque(rng.uniform(0, 1, 4), vectors, errors, 0.3, mass, 1.0)
    block = rng.normal(size=(3, 4))
    cholesky = np.linalg.cholesky(mass)
    worst = 0.0
    for _ in range(3000):
        ball = rng.normal(size=4)
        ball *= 0.3 / np.linalg.norm(ball)
        tau_u = (
            np.sign(rng.normal(size=4)) * unmodelled.box
            + (np.sign(rng.normal(size=3)) * errors) @ vectors
            + cholesky @ ball  # ‖L w‖_W = ‖w‖ for M̃ = L Lᵀ
        )
        worst = max(worst, float(np.linalg.norm(block @ tau_u)))
        rows = np.abs(block @ tau_u) <= unmodelled.row_effect(block) + 1e-12
        assert rows.all()
    assert worst <= unmodelled.block_effect(block)
    assert worst > 0.5 * unmodelled.block_effect(block)


def _plant_step(
    plant: mujoco.MjModel,
    q: np.ndarray,
    v: np.ndarray,
    tau_applied: np.ndarray,
    tau_external: np.ndarray,
) -> np.ndarray:
    """q̈ of one MuJoCo Euler step of ``plant`` from (q, v) under the motors' τ and τ_ext."""
    data = mujoco.MjData(plant)
    data.qpos[:], data.qvel[:] = q, v
    mujoco.mj_step1(plant, data)
    data.ctrl[:] = tau_applied / plant.actuator_gear[:, 0]
    data.qfrc_applied[:] = tau_external
    mujoco.mj_step2(plant, data)
    return (data.qvel - v) / plant.opt.timestep


def _perturbed(
    model: mujoco.MjModel, error: ModelError, rng: np.random.Generator
) -> mujoco.MjModel:
    """A plant whose every body's mass and inertia are scaled within the bounds (mostly at
    their ends, where the bound is tightest)."""
    plant = copy_model(model)
    for body in range(1, plant.nbody):
        plant.body_mass[body] *= 1.0 + rng.choice([-1.0, 1.0]) * error.mass * rng.uniform(0.9, 1)
        plant.body_inertia[body] *= 1.0 + rng.choice([-1.0, 1.0]) * error.inertia
    return plant


def _sampled_ratios(
    error: ModelError, samples: int, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per sample ‖τ_u‖_W / ρ over the box, the same over ρ without its inertial term η B,
    and the largest over rows a of |a τ_u| / (the bound at the applied torque), the rows
    being those of M̃⁻¹ (each joint's acceleration) and random ones."""
    model, robot = _panda()
    limits = panda_limits()
    box = limits.torque
    bound = ModelErrorBound(robot, error, -box, box)
    rng = np.random.default_rng(seed)
    ratios, without, at_torque = np.empty(samples), np.empty(samples), np.empty(samples)
    for k in range(samples):
        plant = _perturbed(model, error, rng)
        q = rng.uniform(limits.position_lower, limits.position_upper)
        v = rng.uniform(-1.0, 1.0, 7) * limits.velocity
        tau = rng.choice([-1.0, 1.0], 7) * box * rng.uniform(0.8, 1.0, 7)
        external = rng.normal(size=7) * 3.0
        gain = 1.0 + rng.choice([-1.0, 1.0], 7) * error.motor_constant
        friction = rng.choice([-1.0, 1.0], 7) * (error.coulomb + error.viscous * np.abs(v))
        applied = np.clip(gain * tau + friction, -box, box)
        qddot = _plant_step(plant, q, v, applied, external)
        state = robot.evaluate(q, v)
        unmodelled = state.mass_matrix @ qddot + state.bias - tau - external
        inverse = state.solve_mass(np.eye(7))
        norm = float(np.sqrt(unmodelled @ inverse @ unmodelled))
        rho = bound(state, external).rho
        eta = error.bodies
        inertial = eta * box_energy_max(inverse, external - state.bias, box) / (1.0 - eta)
        ratios[k], without[k] = norm / rho, norm / (rho - inertial)
        applied = bound(state, external, tau)
        rows = np.vstack([inverse, rng.normal(size=(20, 7)) @ inverse])
        effect = np.abs(rows @ unmodelled) / applied.row_effect(rows)
        at_torque[k] = max(float(effect.max()), norm / applied.rho)
    return ratios, without, at_torque


def test_the_bound_holds_on_plants_within_it_and_needs_its_inertial_term() -> None:
    ratios, without, at_torque = _sampled_ratios(ERROR, samples=150, seed=2)
    assert ratios.max() <= 1.0, ratios.max()
    assert without.max() > 1.0, without.max()  # the bound would fail without η B
    assert ratios.max() > 0.3  # and is not vacuous
    assert at_torque.max() <= 1.0 + 1e-9, at_torque.max()  # the set at the applied τ
    assert at_torque.max() > 0.3


def test_the_actuation_bound_is_reached_at_a_vertex() -> None:
    """Motor constant and friction only: ρ = A is the exact maximum over the box of
    actuation errors, so random plants never exceed it and the plant at its worst vertex
    meets it to round-off."""
    error = ModelError(motor_constant=0.05, coulomb=0.5, viscous=0.2)
    ratios, _, at_torque = _sampled_ratios(error, samples=40, seed=3)
    assert ratios.max() <= 1.0 + 1e-9 and at_torque.max() <= 1.0 + 1e-9
    model, robot = _panda()
    limits = panda_limits()
    bound = ModelErrorBound(robot, error, -limits.torque, limits.torque)
    rng = np.random.default_rng(6)
    q = rng.uniform(limits.position_lower, limits.position_upper)
    v = rng.uniform(-1.0, 1.0, 7) * limits.velocity
    tau = 0.3 * limits.torque * rng.choice([-1.0, 1.0], 7)  # the worst vertex stays unclamped
    state = robot.evaluate(q, v)
    inverse = state.solve_mass(np.eye(7))
    reach = 0.05 * np.abs(tau) + 0.5 + 0.2 * np.abs(v)
    signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * 7)).reshape(7, -1).T
    worst = signs[np.argmax(energy_norms(inverse, signs * reach))] * reach
    qddot = _plant_step(model, q, v, tau + worst, np.zeros(7))
    unmodelled = state.mass_matrix @ qddot + state.bias - tau
    np.testing.assert_allclose(unmodelled, worst, atol=1e-8)
    norm = float(np.sqrt(unmodelled @ inverse @ unmodelled))
    assert norm / bound(state, None, tau).rho == pytest.approx(1.0, abs=1e-8)


PLANAR_ARM = planar_arm("0 -9.81 0")


def _wall_attack(error: ModelError, robust: bool, steps: int = 600) -> tuple[float, float]:
    """Largest y = x_w − x_tip and largest ‖τ_u‖_W / ρ of a 2-link arm in a vertical plane
    (5 kg links, 0.5 m, ±100 N·m, Δt = 10 ms) that a PD nominal presses 0.1 m past the wall
    x_w = 0.6 m while its target slides along it, with ``margin=0``. The plant is the
    model with every body heavier by η (a braking arm then overshoots), its motors and
    friction add (κ |τ_j| + f_c) toward the wall (the sign of −(M̃⁻¹ J_x)_j), all within
    ``error``; the shield has the nominal model, and the bound if ``robust``."""
    nominal = mujoco.MjModel.from_xml_string(PLANAR_ARM)
    plant = copy_model(nominal)
    plant.body_mass[1:] *= 1.0 + error.mass
    plant.body_inertia[1:] *= 1.0 + error.inertia
    data = mujoco.MjData(plant)
    robot = MujocoRobotModel(nominal, ["shoulder", "elbow"])
    wall, box = 0.6, np.array([100.0, 100.0])
    constraints = [
        HalfSpaces(["tip"], [-1.0, 0.0, 0.0], -wall),
        JointVelocityLimits([3.0, 3.0]),
        JointPositionLimits([-3.0, 0.3], [3.0, 2.6]),  # away from the stretched arm
    ]
    shield = TorqueShield(
        robot,
        constraints,
        tau_min=-box,
        tau_max=box,
        margin=0.0,
        plant="semi_implicit_euler",
        model_error=error if robust else None,
    )
    data.qpos[:] = [0.3, 0.9]
    mujoco.mj_forward(plant, data)
    tip, dt = plant.site("tip").id, plant.opt.timestep
    jacobian = np.zeros((3, 2))
    worst, worst_ratio = -np.inf, 0.0
    coulomb = float(np.max(error.coulomb))
    for k in range(steps):
        mujoco.mj_step1(plant, data)
        mujoco.mj_jacSite(plant, data, jacobian, None, tip)
        target = np.array([wall - 0.1, 0.5 + 0.2 * np.sin(5.0 * k * dt), 0.0])
        push = 1000.0 * (target - data.site_xpos[tip]) - 20.0 * (jacobian @ data.qvel)
        q, v = data.qpos.copy(), data.qvel.copy()
        step = shield(float(data.time), q, v, np.clip(jacobian.T @ push - 2.0 * v, -box, box))
        assert step.feasible, k
        mass, bias = shield.last_dynamics()
        toward = np.sign(-np.linalg.solve(mass, jacobian[0]))
        extra = toward * (error.motor_constant * np.abs(step.tau) + coulomb)
        data.ctrl[:] = np.clip(step.tau + extra, -box, box)
        mujoco.mj_step2(plant, data)
        mujoco.mj_kinematics(plant, data)
        worst = max(worst, wall - data.site_xpos[tip][0])
        if robust:
            unmodelled = mass @ ((data.qvel - v) / dt) + bias - step.tau
            norm = float(np.sqrt(unmodelled @ np.linalg.solve(mass, unmodelled)))
            worst_ratio = max(worst_ratio, norm / step.model_error_bound)
    return worst, worst_ratio


@pytest.mark.parametrize(
    "error",
    [
        ModelError(mass=0.1, inertia=0.1),
        ModelError(motor_constant=0.05),
        ModelError(coulomb=0.5),
        ModelError(mass=0.1, inertia=0.1, motor_constant=0.05, coulomb=0.5),
    ],
    ids=["mass", "motor_constant", "coulomb", "all"],
)
def test_the_wall_attacker_breaks_the_nominal_shield_not_the_robust_one(error: ModelError) -> None:
    nominal, _ = _wall_attack(error, robust=False)
    assert nominal > 1e-4, nominal  # mm into the wall without the bound (measured 2–16 mm)
    robust, ratio = _wall_attack(error, robust=True)
    assert robust <= 0.0, robust
    assert ratio <= 1.0 + 1e-9, ratio  # the plant stayed within the premise it was given


def test_the_compiled_backend_says_the_model_error_runs_in_python() -> None:
    _, robot = _panda()
    box = panda_limits().torque
    table = HalfSpaces(["hand"], [0.0, 0.0, -1.0], -0.1)
    shield = TorqueShield(robot, [table], tau_min=-box, tau_max=box, model_error=ERROR,
                          plant="semi_implicit_euler", backend="compiled")  # fmt: skip
    assert any("model_error" in reason for reason in shield.python_reasons)
    step = shield(0.0, np.zeros(7), np.zeros(7), np.zeros(7))
    assert step.feasible and step.model_error_bound > 0.0


def test_the_step_reports_the_bound_at_the_torque_it_applies() -> None:
    """A step the shield corrects is checked, and reported, at its own torque's set."""
    _, robot = _panda()
    box = panda_limits().torque
    table = HalfSpaces(["hand"], [0.0, 0.0, -1.0], -0.45)  # just below the hand's height
    shield = TorqueShield(robot, [table], tau_min=-box, tau_max=box, model_error=ERROR,
                          plant="semi_implicit_euler", backend="numpy")  # fmt: skip
    q = np.array([0.0, 0.3, 0.0, -2.0, 0.0, 2.3, 0.8])
    v = np.zeros(7)
    nominal = -box * np.array([0, 1, 0, 1, 0, 1, 0])  # drives the hand down, at full torque
    step = shield(0.0, q, v, nominal)
    assert step.corrected
    state = robot.evaluate(q, v, shield.points)
    at_tau = ModelErrorBound(robot, ERROR, -box, box)(state, None, step.tau).rho
    at_nominal = ModelErrorBound(robot, ERROR, -box, box)(state, None, nominal).rho
    assert step.model_error_bound == pytest.approx(at_tau, rel=1e-12)
    assert at_tau != pytest.approx(at_nominal)


TWO_LINK_URDF = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="upper">
    <inertial><origin xyz="0.25 0 0"/><mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/></inertial>
  </link>
  <link name="fore">
    <inertial><origin xyz="0.2 0 0"/><mass value="1.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>
  </link>
  <link name="tool">
    <inertial><origin xyz="0.05 0.02 0"/><mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/></inertial>
  </link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="50" velocity="3"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/>
    <origin xyz="0.5 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="3"/></joint>
  <joint name="weld" type="fixed"><parent link="fore"/><child link="tool"/>
    <origin xyz="0.4 0 0"/></joint>
</robot>
"""


def test_a_urdf_is_split_link_by_link_welded_links_included(tmp_path) -> None:
    path = tmp_path / "two_link.urdf"
    path.write_text(TWO_LINK_URDF)
    robot = PinocchioRobotModel.from_file(path)
    assert robot.body_parts == (
        "upper.mass", "upper.inertia", "fore.mass", "fore.inertia", "tool.mass", "tool.inertia"
    )  # fmt: skip
    q, v = np.array([0.4, -0.7]), np.array([1.0, -2.0])
    shares, masses = robot.body_terms(q, v)
    state = robot.evaluate(q, v)
    assert np.abs(shares.sum(axis=0) - state.bias).max() < 1e-12
    assert np.abs(masses.sum(axis=0) - state.mass_matrix).max() < 1e-12
    # the welded tool's parts are its own: its mass part alone carries its parallel axis
    merged = PinocchioRobotModel(robot.model)
    assert len(merged.body_parts) == 4
    assert not np.allclose(masses[4], 0.0) and not np.allclose(masses[5], 0.0)
