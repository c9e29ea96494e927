"""P3 under unmeasured torque ‖τ_u‖₂ ≤ δ: the bound the exact chain adds for it covers every
row type, including the rows' curvature (docs/guarantee.md, P3).

The property is checked on the model's own Euler prediction, the plant of the guarantee:
for random states, torques and disturbances τ_u of norm δ (among them each row's
worst first-order direction), the rise of every row's chain input z_k is at most
``Constraint.disturbance_effect``. The same samples show that the two simpler bounds fail:
‖a‖₂ δ at the step's start (the rows' own margin) and the first-order part alone.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from arms import THREE_JOINT_ARM, planar_arm

from safe_invariance_env.constraints import (
    CartesianSpeedLimit,
    ConstraintSet,
    Disturbance,
    FunctionConstraint,
    HalfSpaces,
    InsideCylinder,
    JointPositionLimits,
    JointVelocityLimits,
    MovingSpheres,
    static_centers,
)
from safe_invariance_env.errors import InvalidInputError
from safe_invariance_env.robots import (
    PANDA_HOME,
    PANDA_XML,
    MujocoRobotModel,
    PinocchioRobotModel,
    panda_limits,
)
from safe_invariance_env.shield import TorqueShield

DT = 1e-3
JOINTS = tuple(f"joint{i}" for i in range(1, 8))
POINTS = ("link4", "link7", "hand", "ee")


def _panda() -> MujocoRobotModel:
    model = mujoco.MjModel.from_xml_path(str(PANDA_XML))
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    return MujocoRobotModel(model, JOINTS)


def _every_row_type(robot: MujocoRobotModel) -> ConstraintSet:
    lower, upper = robot.joint_limits()
    return ConstraintSet(
        [
            HalfSpaces(POINTS, [[0.0, 0.0, -1.0], [1.0, 0.3, 0.0]], [-0.2, 0.7]),
            MovingSpheres(POINTS, static_centers([[0.5, 0.2, 0.4], [0.3, -0.4, 0.6]]), [0.2, 0.25]),
            MovingSpheres(
                ["hand"],
                static_centers([0.4, 0.0, 0.3]),
                0.2,
                prediction="measured",
                max_speed=1.0,
                max_acceleration=10.0,
            ),
            InsideCylinder(POINTS, 0.9),
            CartesianSpeedLimit(POINTS, 1.0),
            JointPositionLimits(lower, upper, JOINTS),
            JointVelocityLimits(panda_limits().velocity, JOINTS),
        ]
    )


@pytest.mark.parametrize("arm", ["panda", "pinocchio_panda", "three_joint_arm"])
def test_chain_lengths_bound_the_point_jacobians_and_their_derivatives(arm: str) -> None:
    """‖∂p/∂q_k‖ ≤ L_k and ‖∇²p[u, w]‖ ≤ |u|ᵀΛ|w| at random configurations (finite
    differences of the model's own Jacobians)."""
    if arm == "panda":
        robot, points = _panda(), POINTS
    elif arm == "pinocchio_panda":
        robot, points = PinocchioRobotModel.from_file(PANDA_XML), POINTS
    else:
        model = mujoco.MjModel.from_xml_string(THREE_JOINT_ARM)
        robot, points = MujocoRobotModel(model), ("fore", "hand", "tip")
    bounds = robot.point_curvature(points)
    lower, upper = (robot if arm == "three_joint_arm" else _panda()).joint_limits()
    rng = np.random.default_rng(1)
    n, h = len(robot.joint_names), 1e-6
    column, mixed = 0.0, 0.0
    for _ in range(200):
        q = rng.uniform(np.maximum(lower, -3.0), np.minimum(upper, 3.0))
        u, w = rng.normal(size=n), rng.normal(size=n)
        here = robot.evaluate(q, np.zeros(n), points)
        there = robot.evaluate(q + h * u, np.zeros(n), points)
        for name in points:
            k, b = here.point_index[name], bounds[name]
            norms = np.linalg.norm(here.jacobians[k], axis=0)
            assert (norms <= b.lengths * (1 + 1e-9) + 1e-12).all(), name
            column = max(column, (norms / np.maximum(b.lengths, 1e-300)).max())
            second = (there.jacobians[k] - here.jacobians[k]) @ w / h
            bound = np.abs(u) @ b.spread @ np.abs(w)
            assert np.linalg.norm(second) <= bound * (1 + 1e-4) + 1e-9, name
            mixed = max(mixed, np.linalg.norm(second) / bound)
    assert column > 0.9  # the column bound is reached: L_k is the distance from the axis
    assert mixed > 0.3  # and the second-derivative bound is not vacuous


def _rise_and_bounds(
    samples: int, delta: float
) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    """Per sampled (state, τ, τ_u): each row's rise of z_k, its disturbance_effect, ‖a‖₂ δ
    at the start (the rows' own margin), and the first-order part alone."""
    robot = _panda()
    constraints = _every_row_type(robot)
    curvature = robot.point_curvature(constraints.points)
    degree = np.concatenate(
        [np.full(len(c.labels), c.relative_degree) for c in constraints.constraints]
    )
    lower, upper = robot.joint_limits()
    box = panda_limits().torque
    rng = np.random.default_rng(0)
    t = 0.0

    def predicted(state, tau):
        qddot = np.linalg.solve(state.mass_matrix, tau - state.bias)
        v = state.qdot + DT * qddot
        after = robot.evaluate(state.q + DT * v, v, constraints.points)
        return constraints.next_values(after, t, DT), after

    rises, effects, margins, firsts = [], [], [], []
    for _ in range(samples):
        q = rng.uniform(lower + 0.1, upper - 0.1)
        state = robot.evaluate(q, rng.uniform(-1.5, 1.5, 7), constraints.points)
        tau = rng.uniform(-box, box)
        y_next, after = predicted(state, tau)
        inverse = np.linalg.inv(state.mass_matrix)
        disturbance = Disturbance(delta, DT, 0.5 * (inverse + inverse.T), curvature)
        effect = constraints.disturbance_effect(after, t, disturbance)
        first = disturbance.first_order(
            np.concatenate([c.rows(after, t + DT).c for c in constraints.constraints])
        )
        margin = np.linalg.norm(constraints.rows(state, t, None, 0.0, 2 * DT).a, axis=1) * delta
        gradients = np.concatenate([c.rows(after, t + DT).c for c in constraints.constraints])
        directions = [*(g @ inverse for g in gradients), *rng.normal(size=(20, 7))]
        for direction in directions:
            size = np.linalg.norm(direction)
            if size < 1e-12:
                continue
            for sign in (1.0, -1.0):
                y_pushed, _ = predicted(state, tau + sign * delta * direction / size)
                rise = (y_pushed - y_next) / np.where(degree == 2, DT * DT, DT)
                rises.append(rise)
                effects.append(effect)
                margins.append(margin)
                firsts.append(first)
    return rises, effects, margins, firsts


def test_the_disturbance_effect_bounds_every_row_type_and_simpler_bounds_do_not() -> None:
    rises, effects, margins, firsts = _rise_and_bounds(samples=40, delta=40.0)
    rise, effect = np.array(rises), np.array(effects)
    # round-off of the finite differences: 1e-9 of the rise
    assert (rise <= effect + 1e-9 * (1.0 + np.abs(rise))).all()
    assert (rise > 0.5 * effect).any()  # the bound is reached within a factor 2
    # ‖a‖₂ δ at q_k misses the gradient's change over the step (and a norm row's kink)
    assert (rise > np.array(margins) + 1e-6).any()
    # the first-order part at q⁺ alone misses the rows' curvature
    assert (rise > np.array(firsts) + 1e-6).any()


def test_a_disturbance_bound_needs_every_constraint_to_bound_its_curvature() -> None:
    robot = _panda()
    box = panda_limits().torque

    def height(state, t):  # y = p_z − 1 m at the hand
        p = state.point("hand")
        return p.position[2] - 1.0, p.jacobian[2] @ state.qdot, p.jacobian[2], p.jdot_qdot[2]

    custom = FunctionConstraint(height, 2, ["hand"])
    with pytest.raises(InvalidInputError, match="FunctionConstraint states no bound"):
        TorqueShield(robot, [custom], tau_min=-box, tau_max=box, plant="semi_implicit_euler",
                     disturbance_bound=5.0)  # fmt: skip
    # δ = 0 builds; so does a stated curvature (‖∇²p_z‖₂ ≤ ‖Λ‖₂ of the hand)
    TorqueShield(robot, [custom], tau_min=-box, tau_max=box, plant="semi_implicit_euler")
    spread = robot.point_curvature(["hand"])["hand"].spread
    stated = FunctionConstraint(height, 2, ["hand"], curvature=np.linalg.eigvalsh(spread)[-1])
    TorqueShield(robot, [stated], tau_min=-box, tau_max=box, plant="semi_implicit_euler",
                 disturbance_bound=5.0)  # fmt: skip
    speed = FunctionConstraint(height, 1, ["hand"], curvature=1.0)  # degree 1: not covered
    with pytest.raises(InvalidInputError, match="FunctionConstraint states no bound"):
        TorqueShield(robot, [speed], tau_min=-box, tau_max=box, plant="semi_implicit_euler",
                     disturbance_bound=5.0)  # fmt: skip


def test_pinocchio_gives_the_same_curvature_bounds_as_mujoco() -> None:
    """The chain lengths from Pinocchio's joint origins are MuJoCo's from its anchors, so a
    shield on a URDF robot can take δ > 0 too."""
    robot = PinocchioRobotModel.from_file(PANDA_XML)
    ours, theirs = robot.point_curvature(POINTS), _panda().point_curvature(POINTS)
    for name in POINTS:
        np.testing.assert_allclose(ours[name].lengths, theirs[name].lengths, atol=1e-12)
        np.testing.assert_allclose(ours[name].spread, theirs[name].spread, atol=1e-12)
    box = panda_limits().torque
    table = HalfSpaces(["hand"], [0.0, 0.0, -1.0], -0.1)
    shield = TorqueShield(robot, [table], tau_min=-box, tau_max=box, plant="semi_implicit_euler",
                          disturbance_bound=5.0)  # fmt: skip
    assert shield(0.0, PANDA_HOME, np.zeros(7), np.zeros(7)).feasible


def test_a_point_moved_by_a_slide_joint_has_no_curvature_bound() -> None:
    xml = THREE_JOINT_ARM.replace('name="elbow" type="hinge"', 'name="elbow" type="slide"')
    robot = MujocoRobotModel(mujoco.MjModel.from_xml_string(xml))
    with pytest.raises(InvalidInputError, match="'elbow' is not a controlled hinge"):
        robot.point_curvature(["tip"])


def test_the_compiled_backend_says_the_disturbed_chain_runs_in_python() -> None:
    robot = _panda()
    box = panda_limits().torque
    table = HalfSpaces(["hand"], [0.0, 0.0, -1.0], -0.1)
    shield = TorqueShield(robot, [table], tau_min=-box, tau_max=box, plant="semi_implicit_euler",
                          disturbance_bound=5.0, backend="compiled")  # fmt: skip
    assert any("disturbance_bound > 0" in reason for reason in shield.python_reasons)
    step = shield(0.0, PANDA_HOME, np.zeros(7), np.zeros(7))
    assert step.feasible and np.isfinite(step.tau).all()


PLANAR_ARM = planar_arm("0 0 0")


def _curvature_attack(delta: float, sweep: float) -> float:
    """Largest y = x_w − x_tip of a 2-link arm (5 kg links, 0.5 m, ±100 N·m, Δt = 10 ms)
    whose nominal presses the tip 0.1 m past the wall x_w = 0.6 m while its target slides
    along the wall at ``sweep`` rad/s, under τ_u = δ along −M̃⁻¹J_x (the first-order worst
    direction, so the first-order part of the bound is tight and the wall's curvature,
    ∇²y[e, e] ≥ 0 here, is what is left), applied through ``qfrc_applied`` on MuJoCo's
    Euler plant; 600 steps. P4 (a feasible torque problem) is asserted at every step."""
    model = mujoco.MjModel.from_xml_string(PLANAR_ARM)
    data = mujoco.MjData(model)
    robot = MujocoRobotModel(model, ["shoulder", "elbow"])
    wall = 0.6
    box = np.array([100.0, 100.0])
    constraints = [
        HalfSpaces(["tip"], [-1.0, 0.0, 0.0], -wall),
        JointVelocityLimits([3.0, 3.0]),
        JointPositionLimits([-3.0, 0.3], [3.0, 2.6]),  # away from the stretched arm
    ]
    shield = TorqueShield(robot, constraints, tau_min=-box, tau_max=box, dt=model.opt.timestep,
                          plant="semi_implicit_euler", disturbance_bound=delta)  # fmt: skip
    data.qpos[:] = [0.3, 0.9]
    mujoco.mj_forward(model, data)
    tip = model.site("tip").id
    jacobian = np.zeros((3, 2))
    worst = -np.inf
    for k in range(600):
        mujoco.mj_step1(model, data)
        mujoco.mj_jacSite(model, data, jacobian, None, tip)
        target = np.array([wall - 0.1, 0.5 + 0.2 * np.sin(sweep * k * 0.01), 0.0])
        push = 1000.0 * (target - data.site_xpos[tip]) - 20.0 * (jacobian @ data.qvel)
        nominal = jacobian.T @ push - 2.0 * data.qvel
        step = shield.from_data(data, np.clip(nominal, -box, box))
        assert step.feasible, k
        mass, _ = shield.last_dynamics()
        toward_wall = -np.linalg.solve(mass, jacobian[0])
        data.ctrl[:] = step.tau
        data.qfrc_applied[:] = delta * (1.0 - 1e-12) * toward_wall / np.linalg.norm(toward_wall)
        mujoco.mj_step2(model, data)
        mujoco.mj_kinematics(model, data)
        worst = max(worst, wall - data.site_xpos[tip][0])
    return worst


@pytest.mark.parametrize("sweep", [5.0, 10.0])
def test_the_curvature_attacker_at_margin_zero_breaks_the_first_order_bound_only(
    sweep: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """δ = 12 N·m, margin 0: with the curvature term y ≤ 0 at every step; with the
    first-order part alone (the remainder set to 0) the same attack reaches y > 0. The
    remainder grows as Δt² (½ ēᵀΛē/Δt² with ē ∝ Δt²), hence a 10 ms step, where it is large
    enough to show in the closed loop (docs/guarantee.md, P3)."""
    assert _curvature_attack(12.0, sweep) <= 0.0
    monkeypatch.setattr(Disturbance, "remainder", lambda self, second, first: 0.0 * second)
    assert _curvature_attack(12.0, sweep) > 0.0
