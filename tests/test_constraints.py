"""Constraint rows against MuJoCo forward dynamics: a·τ + b must be the actual y^(r).

The reference derivative uses only positions: with q̈ from ``mj_forward`` (applied torque
τ + τ_ext), the path q(t) = q + q̇t + q̈t²/2 and the sphere path c(t) = c + ċt + c̈t²/2
have the true second derivative at t = 0, so a Richardson-extrapolated central difference
of y(t) gives ÿ (and ẏ) without any of the Jacobians the rows are built from.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np
import pytest

from safe_invariance_env.constraints import (
    Box,
    CartesianSpeedLimit,
    Constraint,
    FunctionConstraint,
    HalfSpaces,
    InsideCylinder,
    JointPositionLimits,
    JointVelocityLimits,
    MovingSpheres,
    constraint_rows,
    required_points,
    static_centers,
)
from safe_invariance_env.core import InvalidInputError
from safe_invariance_env.robots import (
    PANDA_HOME,
    PANDA_XML,
    MujocoRobotModel,
    UnknownNameError,
    panda_limits,
)

MODEL = mujoco.MjModel.from_xml_path(str(PANDA_XML))
ROBOT = MujocoRobotModel(MODEL)
LIMITS = panda_limits()


class QuadraticSpheres:
    """Two sphere centres moving on c(t) = c0 + ċ0 t + c̈ t²/2 (exact derivatives)."""

    def __init__(self, rng: np.random.Generator, around: np.ndarray) -> None:
        self.c0 = around + rng.normal(scale=0.3, size=(2, 3))
        self.v0 = rng.normal(scale=1.0, size=(2, 3))
        self.acc = rng.normal(scale=5.0, size=(2, 3))

    def __call__(self, t: float):
        return self.c0 + self.v0 * t + 0.5 * self.acc * t * t, self.v0 + self.acc * t, self.acc


def below_ceiling(state, t):
    """The custom-constraint example of the docs: p_z(ee) ≤ 1.2 m."""
    ee = state.point("ee")
    return (
        [ee.position[2] - 1.2],
        [ee.jacobian[2] @ state.qdot],
        ee.jacobian[2:3],
        [ee.jdot_qdot[2]],
    )


def make_constraints(rng: np.random.Generator) -> dict[str, Constraint]:
    ee = ROBOT.evaluate(PANDA_HOME, np.zeros(7), ["ee"]).point("ee").position
    normals = rng.normal(size=(3, 3))
    return {
        "spheres": MovingSpheres(["ee", "link4", "hand"], QuadraticSpheres(rng, ee), [0.4, 0.1]),
        "joint position": JointPositionLimits(LIMITS.position_lower, LIMITS.position_upper),
        "joint velocity": JointVelocityLimits(LIMITS.velocity),
        "half-spaces": HalfSpaces(["ee", "link6"], normals, rng.normal(size=3)),
        "box": Box("hand", [-0.8, -0.8, 0.05], [0.8, 0.8, 1.2]),
        "speed": CartesianSpeedLimit(["ee", "link4"], 0.25),
        "cylinder": InsideCylinder(["ee", "link4", "link3"], 0.3, rng.normal(scale=0.2, size=2)),
        "custom": FunctionConstraint(below_ceiling, 2, points=["ee"]),
    }


def y_along_path(
    constraint: Constraint, q, qdot, qddot, t0: float
) -> Callable[[float], np.ndarray]:
    def y(s: float) -> np.ndarray:
        state = ROBOT.evaluate(
            q + qdot * s + 0.5 * qddot * s * s, qdot + qddot * s, constraint.points
        )
        return constraint.rows(state, t0 + s).y

    return y


def derivative(f: Callable[[float], np.ndarray], order: int) -> np.ndarray:
    """Central difference of order 1 or 2, Richardson-extrapolated (error O(h⁴)).

    Steps balance truncation against round-off (which grows like ε/h^order) for joint
    accelerations up to ~3000 rad/s², which full wrist torque on the light Panda wrist gives.
    """
    h = 2e-5 if order == 1 else 3e-4

    def central(step: float) -> np.ndarray:
        if order == 1:
            return (f(step) - f(-step)) / (2 * step)
        return (f(step) - 2 * f(0.0) + f(-step)) / step**2

    return (4 * central(h / 2) - central(h)) / 3


KINDS = [
    "spheres",
    "joint position",
    "joint velocity",
    "half-spaces",
    "box",
    "speed",
    "cylinder",
    "custom",
]


@pytest.mark.parametrize("kind", KINDS)
def test_rows_equal_forward_dynamics(kind: str) -> None:
    data = mujoco.MjData(MODEL)
    rng = np.random.default_rng(KINDS.index(kind))
    checked = 0
    for _ in range(25):
        constraint = make_constraints(rng)[kind]
        q = rng.uniform(LIMITS.position_lower + 0.1, LIMITS.position_upper - 0.1)
        qdot = rng.normal(scale=1.0, size=7)
        tau = rng.uniform(-LIMITS.torque, LIMITS.torque)
        tau_ext = rng.normal(scale=5.0, size=7)
        t0 = rng.uniform(0.0, 5.0)
        data.qpos[:], data.qvel[:], data.qfrc_applied[:] = q, qdot, tau + tau_ext
        mujoco.mj_forward(MODEL, data)
        state = ROBOT.evaluate(q, qdot, required_points([constraint]))
        rows = constraint_rows([constraint], state, t0, tau_external=tau_ext)
        path = y_along_path(constraint, q, qdot, data.qacc.copy(), t0)
        np.testing.assert_allclose(rows.y, path(0.0), rtol=0, atol=1e-12)
        model_derivative = rows.a @ tau + rows.b
        for order in (1, 2):
            mask = rows.relative_degree == order
            if not mask.any():
                continue
            actual = derivative(path, order)[mask]
            scale = 1.0 + np.abs(actual).max()  # finite-difference round-off scales with it
            np.testing.assert_allclose(model_derivative[mask], actual, rtol=0, atol=1e-6 * scale)
            checked += int(mask.sum())
        second = rows.relative_degree == 2
        if second.any():  # ẏ of r = 2 rows is Φ's input: check it too
            np.testing.assert_allclose(
                rows.ydot[second], derivative(path, 1)[second], rtol=1e-6, atol=1e-7
            )
    assert checked > 0


def test_sphere_rows_follow_equation_46_at_one_point() -> None:
    """Single point, single static sphere: hand-computed (44)–(46)."""
    state = ROBOT.evaluate(PANDA_HOME, np.linspace(-0.5, 0.5, 7), ["ee"])
    ee = state.point("ee")
    center = ee.position + np.array([0.3, 0.1, -0.2])
    rows = MovingSpheres(["ee"], static_centers(center), 0.4).rows(state, 0.0)
    delta = ee.position - center
    dist = np.linalg.norm(delta)
    p_dot = ee.jacobian @ state.qdot
    assert rows.y[0] == pytest.approx(0.4 - dist)
    assert rows.ydot[0] == pytest.approx(-delta @ p_dot / dist)
    expected_d = (
        -delta @ ee.jdot_qdot / dist - p_dot @ p_dot / dist + (delta @ p_dot) ** 2 / dist**3
    )
    assert rows.d[0] == pytest.approx(expected_d)
    np.testing.assert_allclose(rows.c[0], -delta @ ee.jacobian / dist)


def test_signs_negative_inside_positive_outside() -> None:
    state = ROBOT.evaluate(PANDA_HOME, np.zeros(7), ["ee", "hand"])
    ee = state.point("ee").position
    far = MovingSpheres(["ee"], static_centers(ee + np.array([1.0, 0, 0])), 0.4).rows(state, 0.0)
    near = MovingSpheres(["ee"], static_centers(ee + np.array([0.1, 0, 0])), 0.4).rows(state, 0.0)
    assert far.y[0] < 0 < near.y[0]
    inside = JointPositionLimits(LIMITS.position_lower, LIMITS.position_upper).rows(state, 0.0)
    assert (inside.y < 0).all()
    beyond = JointPositionLimits(LIMITS.position_lower, PANDA_HOME - 0.1).rows(state, 0.0)
    assert (beyond.y[:7] > 0).all()
    moving = ROBOT.evaluate(PANDA_HOME, np.full(7, 3.0), ["ee"])
    velocity = JointVelocityLimits(LIMITS.velocity)
    assert (velocity.rows(state, 0).y < 0).all() and (velocity.rows(moving, 0).y[:7] > 0).all()
    below = HalfSpaces("ee", [0, 0, 1], ee[2] + 0.1).rows(state, 0)  # forbidden above z + 0.1
    above = HalfSpaces("ee", [0, 0, 1], ee[2] - 0.1).rows(state, 0)
    assert below.y[0] < 0 < above.y[0]
    assert (Box("hand", [-1, -1, 0], [1, 1, 1.5]).rows(state, 0).y < 0).all()
    assert Box("hand", [-1, -1, 0.9], [1, 1, 1.5]).rows(state, 0).y.max() > 0
    speed = CartesianSpeedLimit("ee", 0.25)
    assert speed.rows(state, 0).y[0] == -0.25 and speed.rows(moving, 0).y[0] > 0


def test_cylinder_rows_are_signed_by_the_radius_and_smooth_on_the_axis() -> None:
    state = ROBOT.evaluate(PANDA_HOME, np.ones(7), ["ee", "link1"])
    ee = state.point("ee").position
    rho = np.hypot(ee[0], ee[1])
    inside = InsideCylinder(["ee"], rho + 0.01).rows(state, 0.0)
    outside = InsideCylinder(["ee"], rho - 0.01).rows(state, 0.0)
    assert inside.y[0] < 0 < outside.y[0]
    assert inside.y[0] == pytest.approx(-0.01, rel=0.05)  # ≈ ‖Δ‖ − R near the surface
    on_axis = InsideCylinder(["link1"], 0.2).rows(state, 0.0)  # link1 sits on the axis
    assert on_axis.y[0] == pytest.approx(-0.1)  # −R/2
    assert on_axis.ydot[0] == 0.0 and not on_axis.c.any() and on_axis.d[0] == 0.0


def test_sphere_centre_on_the_point_is_well_defined() -> None:
    state = ROBOT.evaluate(PANDA_HOME, np.ones(7), ["ee"])
    ee = state.point("ee").position
    rows = MovingSpheres(["ee"], static_centers(ee), 0.4).rows(state, 0.0)
    assert rows.y[0] == 0.4
    assert np.isfinite(rows.c).all() and np.isfinite(rows.d).all() and np.isfinite(rows.ydot).all()


def test_disturbance_bound_adds_the_robust_margin() -> None:
    constraint = JointPositionLimits(LIMITS.position_lower, LIMITS.position_upper)
    state = ROBOT.evaluate(PANDA_HOME, np.zeros(7))
    plain = constraint_rows([constraint], state, 0.0)
    robust = constraint_rows([constraint], state, 0.0, disturbance_bound=3.0)
    np.testing.assert_allclose(robust.b - plain.b, 3.0 * np.linalg.norm(plain.a, axis=1))
    assert len(robust.labels) == robust.y.size == 14
    assert robust.labels[0] == "q_max[0]" and robust.labels[7] == "q_min[0]"


def test_many_constraints_share_one_state() -> None:
    rng = np.random.default_rng(5)
    constraints = list(make_constraints(rng).values())
    points = required_points(constraints)
    assert len(points) == len(set(points))
    state = ROBOT.evaluate(PANDA_HOME, np.zeros(7), points)
    rows = constraint_rows(constraints, state, 0.0)
    assert rows.a.shape == (rows.y.size, 7) and len(rows.labels) == rows.y.size


def test_bad_constraint_arguments() -> None:
    with pytest.raises(
        InvalidInputError, match=r"radii: expected every radius > 0 m, got \[0.4, -0.1\]"
    ):
        MovingSpheres(["ee"], static_centers(np.zeros((2, 3))), [0.4, -0.1])
    with pytest.raises(InvalidInputError, match=r"lower > upper at joints \[1\]"):
        JointPositionLimits([-1.0, 2.0], [1.0, 1.0])
    with pytest.raises(InvalidInputError, match=r"limit: expected every velocity limit > 0"):
        JointVelocityLimits([1.0, 0.0])
    with pytest.raises(InvalidInputError, match=r"max_speed: expected a finite speed > 0 m/s"):
        CartesianSpeedLimit("ee", -1)
    with pytest.raises(InvalidInputError, match=r"box: expected lower < upper"):
        Box("ee", [0, 0, 1], [1, 1, 0])
    with pytest.raises(InvalidInputError, match=r"normals: expected non-zero vectors"):
        HalfSpaces("ee", [0, 0, 0], 0.0)
    state = ROBOT.evaluate(PANDA_HOME, np.zeros(7), ["ee"])
    with pytest.raises(UnknownNameError, match=r"unknown point 'tcp'; valid points: ee"):
        MovingSpheres(["tcp"], static_centers([0, 0, 0]), 0.4).rows(state, 0.0)
    broken = MovingSpheres(["ee"], lambda t: ([0, 0, np.nan], [0, 0, 0], [0, 0, 0]), 0.4)
    with pytest.raises(InvalidInputError, match=r"expected \(c, ċ, c̈\), each 1 finite 3-vectors"):
        broken.rows(state, 0.0)


def test_a_preferred_speed_limit_gives_its_rows_room_up_to_the_limit() -> None:
    """JointVelocityLimits(limit, preferred_limit=p): rows at p, room limit − p per row (both
    signs), stacked by the set; bad preferred limits name the field."""
    from safe_invariance_env.constraints.base import ConstraintSet

    speeds = JointVelocityLimits([2.0, 1.0], preferred_limit=[1.5, 1.0])
    np.testing.assert_allclose(speeds.preference_room(), [0.5, 0.0, 0.5, 0.0])
    state = ROBOT.evaluate(PANDA_HOME, np.r_[1.6, np.zeros(6)], ["ee"])
    rows = JointVelocityLimits(np.full(7, 2.0), preferred_limit=np.full(7, 1.5)).rows(state, 0.0)
    assert rows.y[0] == pytest.approx(0.1)  # 1.6 rad/s against the preferred 1.5
    stacked = ConstraintSet([JointPositionLimits([-1.0, -1.0], [1.0, 1.0]), speeds])
    np.testing.assert_allclose(stacked.preference_room, [0.0] * 4 + [0.5, 0.0, 0.5, 0.0])
    assert JointVelocityLimits([2.0, 1.0]).preference_room() is None
    assert ConstraintSet([JointVelocityLimits([2.0, 1.0])]).preference_room is None
    for wrong in ([2.5, 1.0], [0.0, 1.0], [1.0]):
        with pytest.raises(InvalidInputError, match=r"preferred_limit: expected"):
            JointVelocityLimits([2.0, 1.0], preferred_limit=wrong)

    class NegativeRoom(JointPositionLimits):  # a room below 0 would tighten the guarantee
        def preference_room(self):
            return np.full(len(self.labels), -0.1)

    with pytest.raises(InvalidInputError, match=r"expected finite room >= 0 per row"):
        ConstraintSet([NegativeRoom([-1.0], [1.0])])


def test_a_preferred_joint_range_gives_its_rows_room_up_to_the_limits() -> None:
    """JointPositionLimits(lower, upper, preferred=(pl, pu)): rows at the preferred range,
    room upper − pu and pl − lower per row (relative degree 2: Φ(y − r) = Φ(y) − r); a
    preferred range outside the limits, inverted or of the wrong size is refused."""
    from safe_invariance_env.constraints.base import ConstraintSet

    positions = JointPositionLimits(
        [-1.0, -2.0],
        [1.0, 2.0],
        preferred=([-0.8, -2.0], [0.7, 2.0]),
        stops=([-1.1, -2.1], [1.1, 2.1]),
    )
    np.testing.assert_allclose(positions.preference_room(), [0.3, 0.0, 0.2, 0.0])
    np.testing.assert_allclose(positions.bounds, [0.7, 2.0, 0.8, 2.0])
    q = np.r_[0.75, np.zeros(6)]
    rows = JointPositionLimits(
        np.full(7, -1.0), np.full(7, 1.0), preferred=(np.full(7, -0.7), np.full(7, 0.7))
    ).rows(ROBOT.evaluate(q, np.zeros(7), ["ee"]), 0.0)
    assert rows.y[0] == pytest.approx(0.05)  # 0.75 rad against the preferred 0.7
    assert rows.relative_degree[0] == 2
    np.testing.assert_allclose(ConstraintSet([positions]).preference_room, [0.3, 0.0, 0.2, 0.0])
    assert JointPositionLimits([-1.0], [1.0]).preference_room() is None
    for wrong in (([-1.2], [1.0]), ([-1.0], [1.1]), ([0.5], [0.4]), ([-1.0, 0.0], [1.0, 0.0])):
        with pytest.raises(InvalidInputError, match=r"preferred"):
            JointPositionLimits([-1.0], [1.0], preferred=wrong)
    with pytest.raises(InvalidInputError, match=r"preferred: expected \(lower, upper\)"):
        JointPositionLimits([-1.0], [1.0], preferred=[0.5])


def test_priority_levels_of_the_built_in_constraints_and_a_custom_one() -> None:
    """Keep-out rows are given up last, then the workspace, joint positions, speeds."""
    from safe_invariance_env.constraints.base import PRIORITY_LEVELS, ConstraintSet

    def row(state, t):
        return 0.0, 0.0, np.zeros(7), 0.0

    custom = FunctionConstraint(row, 2, priority="speed")
    stack = ConstraintSet(
        [
            MovingSpheres(["ee"], lambda t: np.zeros((1, 3)), [0.1]),
            HalfSpaces(["ee"], [0.0, 0.0, -1.0], 0.0),
            JointPositionLimits(-np.ones(7), np.ones(7)),
            JointVelocityLimits(np.ones(7)),
            custom,
        ]
    )
    expected = [0] + [1] + [2] * 14 + [3] * 14 + [3]
    assert stack.priorities.tolist() == expected
    assert PRIORITY_LEVELS[0] == "keep_out"
    assert FunctionConstraint(row, 2).priority == "keep_out"  # unknown rows: kept longest
    with pytest.raises(InvalidInputError, match=r"custom: priority: expected one of \['keep_out'"):
        FunctionConstraint(row, 2, priority="human")
