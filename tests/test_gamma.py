"""Each constraint owns its γ; the shield's ``gamma=`` overrides it by kind or for all rows."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from safe_invariance_env import InvarianceShield
from safe_invariance_env.constraints import (
    Constraint,
    FunctionConstraint,
    JointPositionLimits,
    JointVelocityLimits,
    KinematicRows,
    MovingSpheres,
    static_centers,
)
from safe_invariance_env.core import InvalidInputError
from safe_invariance_env.errors import InvalidTypeError
from safe_invariance_env.robots.model import RobotState
from safe_invariance_env.robots.panda import PANDA_EE_SITE

ENV_ID = "SafeInvariance/PandaHuman-v0"
QUIET = {"conflict_probability": 0.0, "pushes": {"rate": 0.0}, "initial_joint_noise": 0.0}


class Wall(Constraint):
    """A user's own constraint type: the end effector stays at x ≤ ``x_max`` (m)."""

    kind = "wall"
    points = (PANDA_EE_SITE,)
    default_gamma = -3.0  # m/s²

    def __init__(self, x_max: float) -> None:
        self.x_max = x_max

    @property
    def labels(self) -> tuple[str, ...]:
        return ("wall@ee",)

    def rows(self, state: RobotState, t: float) -> KinematicRows:
        ee = state.point(PANDA_EE_SITE)
        (index,) = state.indices(self.points)
        # ċ = J̇_x: the shield carries c over one Euler step with it (without it this wall
        # was entered by 0.26 mm while every step was feasible).
        return KinematicRows(
            y=np.array([ee.position[0] - self.x_max]),
            ydot=ee.jacobian[0:1] @ state.qdot,
            c=ee.jacobian[0:1],
            d=ee.jdot_qdot[0:1],
            relative_degree=np.array([2]),
            c_dot=state.jacobian_dots[index, 0:1],
        )


class WallWithoutGamma(Wall):
    kind = "bare_wall"
    default_gamma = None


def _row_gamma(env: InvarianceShield, prefix: str) -> np.ndarray:
    labels = env.shield.constraints.labels
    return env.shield.gamma[[i for i, label in enumerate(labels) if label.startswith(prefix)]]


def _push_along_x(env: gym.Env) -> np.ndarray:
    """Full torque that drives the end effector toward +x (J_xᵀ, signs only)."""
    base = env.unwrapped
    state = base.robot_model().evaluate_data(base.data, [PANDA_EE_SITE])
    return np.sign(state.point(PANDA_EE_SITE).jacobian[0])


def _largest_x(env: gym.Env, steps: int) -> tuple[float, bool]:
    env.reset(seed=3)
    largest, feasible = -np.inf, True
    for _ in range(steps):
        obs, *_, info = env.step(_push_along_x(env))
        feasible &= info.get("feasible", True)
        largest = max(largest, float(obs[14]))
    return largest, feasible


def test_a_user_constraint_kind_with_its_own_gamma_is_enforced() -> None:
    raw = gym.make(ENV_ID, **QUIET)
    start_x = float(raw.reset(seed=3)[0][14])
    wall = Wall(start_x + 0.05)
    shielded = InvarianceShield(gym.make(ENV_ID, **QUIET), extra_constraints=[wall])
    assert (_row_gamma(shielded, "wall") == -3.0).all()
    assert (_row_gamma(shielded, "sphere") == MovingSpheres.default_gamma).all()
    unshielded_x, _ = _largest_x(raw, 40)
    shielded_x, feasible = _largest_x(shielded, 40)
    assert unshielded_x > wall.x_max + 0.05  # the push crosses the wall without the shield
    assert feasible
    assert shielded_x <= wall.x_max
    # The user's kind can be overridden by name too.
    tighter = InvarianceShield(
        gym.make(ENV_ID, **QUIET), extra_constraints=[wall], gamma={"wall": -5}
    )
    assert (_row_gamma(tighter, "wall") == -5.0).all()


def test_a_constraint_without_gamma_says_how_to_give_one() -> None:
    message = r"WallWithoutGamma \(kind 'bare_wall'\): no γ; set the class attribute default_gamma"
    with pytest.raises(InvalidInputError, match=message):
        InvarianceShield(gym.make(ENV_ID), extra_constraints=[WallWithoutGamma(1.0)])
    given = WallWithoutGamma(1.0)
    given.gamma = -2.5
    env = InvarianceShield(gym.make(ENV_ID), extra_constraints=[given])
    assert (_row_gamma(env, "wall") == -2.5).all()
    env = InvarianceShield(gym.make(ENV_ID), extra_constraints=[WallWithoutGamma(1.0)], gamma=-7)
    assert (env.shield.gamma == -7.0).all()


@pytest.mark.parametrize(
    "value", [np.float32(-3), np.int64(-3), np.float64(-3.0), np.array(-3.0), -3]
)
def test_numpy_scalar_gamma_takes_effect(value) -> None:
    everywhere = InvarianceShield(gym.make(ENV_ID), gamma=value)
    assert (everywhere.shield.gamma == -3.0).all()
    by_kind = InvarianceShield(gym.make(ENV_ID), gamma={"sphere": value})
    assert (_row_gamma(by_kind, "sphere") == -3.0).all()
    assert (_row_gamma(by_kind, "q_max") == JointPositionLimits.default_gamma).all()
    assert (_row_gamma(by_kind, "v_max") == JointVelocityLimits.default_gamma).all()


@pytest.mark.parametrize(
    ("value", "got"),
    [([-3.0], r"list \[-3.0\]"), ("fast", "str 'fast'"), (True, "bool True"), (None, None)],
)
def test_gamma_that_is_not_a_number_is_refused(value, got) -> None:
    if value is None:  # None means "the constraints' own γ"
        env = InvarianceShield(gym.make(ENV_ID), gamma=None)
        assert (_row_gamma(env, "sphere") == MovingSpheres.default_gamma).all()
        return
    with pytest.raises(InvalidTypeError, match=rf"gamma: expected a finite number < 0 .*got {got}"):
        InvarianceShield(gym.make(ENV_ID), gamma=value)


@pytest.mark.parametrize("value", [0.0, 2.0, float("nan"), -np.inf])
def test_gamma_must_be_finite_and_negative_in_every_constructor(value: float) -> None:
    centers = static_centers([[0.5, 0.0, 0.5]])
    builders = [
        lambda: MovingSpheres(["ee"], centers, 0.1, gamma=value),
        lambda: JointPositionLimits([-1.0], [1.0], gamma=value),
        lambda: JointVelocityLimits([1.0], gamma=value),
        lambda: FunctionConstraint(lambda s, t: (0, 0, 0, 0), 2, gamma=value),
    ]
    for build in builders:
        with pytest.raises(InvalidInputError, match=r"gamma: expected a finite number < 0"):
            build()
    with pytest.raises(InvalidInputError, match=r"gamma\['sphere'\]: expected a finite number < 0"):
        InvarianceShield(gym.make(ENV_ID), gamma={"sphere": value})


def test_constructor_gamma_and_override_precedence() -> None:
    env = gym.make(ENV_ID)
    base = env.unwrapped
    limits = base.limits
    constraints = [
        MovingSpheres(["ee"], static_centers([[0.5, 0.0, 0.5]]), 0.1, gamma=np.float32(-18)),
        JointPositionLimits(limits.position_lower, limits.position_upper),
    ]
    own = InvarianceShield(env, constraints=constraints)
    assert (_row_gamma(own, "sphere") == -18.0).all()
    assert (_row_gamma(own, "q_") == -4.0).all()
    overridden = InvarianceShield(gym.make(ENV_ID), constraints=constraints, gamma={"sphere": -2})
    assert (_row_gamma(overridden, "sphere") == -2.0).all()
    assert (_row_gamma(overridden, "q_") == -4.0).all()


def test_joint_gamma_gives_named_joints_their_own_gamma() -> None:
    limits = gym.make(ENV_ID).unwrapped.limits
    joints = JointPositionLimits(
        limits.position_lower, limits.position_upper, limits.names, joint_gamma={"joint2": -1.5}
    )
    env = InvarianceShield(gym.make(ENV_ID), constraints=[joints])
    assert _row_gamma(env, "q_max[joint2]").tolist() == [-1.5]
    assert _row_gamma(env, "q_min[joint2]").tolist() == [-1.5]
    others = [i for i, label in enumerate(env.shield.constraints.labels) if "joint2" not in label]
    assert (env.shield.gamma[others] == -4.0).all()
    # A kind override replaces every row's γ, the named joints' too.
    overridden = InvarianceShield(gym.make(ENV_ID), constraints=[joints], gamma=-3.0)
    assert (overridden.shield.gamma == -3.0).all()


def test_a_gentler_joint_gamma_brakes_earlier() -> None:
    """Φ = y + ẏ²/(2g) > 0 for a joint 0.3 rad from its row at 1.2 rad/s when g = 1.5
    (braking needs 0.48 rad), not when g = 4 (0.18 rad): under a gravity-compensated zero
    action the shield corrects only with the gentler γ."""
    limits = gym.make(ENV_ID).unwrapped.limits
    corrected = {}
    for gamma in (None, -1.5):
        joints = JointPositionLimits(
            limits.position_lower,
            limits.position_upper,
            limits.names,
            joint_gamma=None if gamma is None else {"joint2": gamma},
        )
        env = InvarianceShield(gym.make(ENV_ID, **QUIET), constraints=[joints])
        env.reset(seed=0)
        q, v = env.unwrapped.data.qpos[:7].copy(), np.zeros(7)
        q[1], v[1] = limits.position_upper[1] - 0.3, 1.2
        env.unwrapped.set_state(q, v)
        _, _, _, _, info = env.step(np.zeros(7))
        corrected[gamma] = info["shield_active"] > 0.0
        env.close()
    assert corrected == {None: False, -1.5: True}


@pytest.mark.parametrize(
    ("joint_gamma", "match"),
    [
        ({"elbow": -1.0}, r"joint_gamma: unknown joint\(s\) \['elbow'\]"),
        ({"joint2": 1.0}, r"joint_gamma\['joint2'\]"),
        ([-1.0], "joint_gamma: expected a mapping"),
    ],
)
def test_joint_gamma_input_errors(joint_gamma, match) -> None:
    limits = gym.make(ENV_ID).unwrapped.limits
    with pytest.raises(InvalidInputError, match=match):
        JointPositionLimits(
            limits.position_lower, limits.position_upper, limits.names, joint_gamma=joint_gamma
        )


def test_joint_rows_know_their_stops() -> None:
    limits = gym.make(ENV_ID).unwrapped.limits
    lower, upper = limits.position_lower, limits.position_upper
    joints = JointPositionLimits(lower + 0.02, upper - 0.02, limits.names, stops=(lower, upper))
    q = 0.5 * (lower + upper)
    assert not joints.rows_at_stop(q).any()
    q[1], q[3] = upper[1], lower[3] + 5e-4  # joint 2 at its upper stop, joint 4 near its lower
    labels = np.array(joints.labels)
    assert labels[joints.rows_at_stop(q)].tolist() == ["q_max[joint2]", "q_min[joint4]"]
    assert not JointPositionLimits(lower, upper, limits.names).rows_at_stop(q).any()  # unknown
    with pytest.raises(InvalidInputError, match="stops: expected the physical range ends"):
        JointPositionLimits(lower, upper, limits.names, stops=(lower + 0.1, upper))
    with pytest.raises(InvalidInputError, match=r"stops: expected \(lower, upper\)"):
        JointPositionLimits(lower, upper, limits.names, stops=upper)


def test_speed_rows_know_the_actuator_limit() -> None:
    """At 2.5 rad/s under a 2.61 rad/s actuator limit, one 1 ms step allows
    q̈ ≤ 110 rad/s² outward and q̈ ≥ −5110 rad/s² back (the v_min row: −q̈ ≤ 5110)."""
    limits = gym.make(ENV_ID).unwrapped.limits
    speeds = JointVelocityLimits(
        limits.velocity - 0.01, limits.names, actuator_limit=limits.velocity
    )
    qdot = np.zeros(7)
    qdot[4] = 2.5
    bound = dict(zip(speeds.labels, speeds.physical_bounds(np.zeros(7), qdot, 1e-3), strict=True))
    assert bound["v_max[joint5]"] == pytest.approx((limits.velocity[4] - 2.5) / 1e-3)
    assert bound["v_min[joint5]"] == pytest.approx((limits.velocity[4] + 2.5) / 1e-3)
    unknown = JointVelocityLimits(limits.velocity, limits.names)
    assert np.isinf(unknown.physical_bounds(np.zeros(7), qdot, 1e-3)).all()
    with pytest.raises(InvalidInputError, match="actuator_limit: expected speeds"):
        JointVelocityLimits(limits.velocity, limits.names, actuator_limit=limits.velocity - 0.1)
