"""Each premise of the guarantee, broken on purpose, is reported; when it holds, nothing is."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from safe_invariance_env import InvarianceShield
from safe_invariance_env.constraints import MovingSpheres, static_centers
from safe_invariance_env.errors import InvalidInputError
from safe_invariance_env.wrappers.premises import PREMISE_REASONS
from safe_invariance_env.wrappers.safety_monitor import SafetyMonitor

ENV_ID = "SafeInvariance/PandaHuman-v0"
QUIET = {"conflict_probability": 0.0, "pushes": {"rate": 0.0}}


def _breaks(env: gym.Env, steps: int, action=None, seed: int = 0) -> tuple[set[str], list]:
    env.reset(seed=seed)
    reasons: set[str] = set()
    infos = []
    for _ in range(steps):
        *_, info = env.step(np.zeros(7) if action is None else action(env))
        assert info["premise_ok"] == (not info["premise_broken"])
        assert (info["first_premise_break_substep"] >= 0) == (not info["premise_ok"])
        assert set(info["premise_broken"]) <= set(PREMISE_REASONS)
        reasons.update(info["premise_broken"])
        infos.append(info)
    return reasons, infos


def test_no_premise_breaks_on_the_default_scenario() -> None:
    env = InvarianceShield(gym.make(ENV_ID, conflict_probability=1.0, pushes={"rate": 1.0}))
    rng = np.random.default_rng(0)
    reasons, _ = _breaks(env, 150, lambda env: rng.uniform(-1.0, 1.0, 7))
    assert reasons == set()


def test_infeasible_is_reported() -> None:
    env = InvarianceShield(
        gym.make(ENV_ID, conflict_probability=1.0, pushes={"rate": 1.0}),
        torque_limits=0.05 * np.array([87, 87, 87, 87, 12, 12, 12]),
    )
    reasons, infos = _breaks(env, 150, lambda env: np.ones(7))
    assert "infeasible" in reasons
    for info in infos:  # the first infeasible sub-step is a premise break at that index
        if info["first_infeasible_substep"] >= 0:
            assert info["first_premise_break_substep"] <= info["first_infeasible_substep"]


def _jumping(t: float):
    """A sphere that teleports 5 cm at t = 0.1 s: c is not the integral of ċ."""
    c = np.array([[1.5 + (0.05 if t >= 0.1 else 0.0), 0.0, 0.5]])
    return c, np.zeros((1, 3)), np.zeros((1, 3))


def _too_fast(t: float):
    """Within its declared 10 m/s² but at 2 m/s, over a declared 1 m/s."""
    return np.array([[1.5 + 2.0 * t, 0.0, 0.5]]), np.array([[2.0, 0.0, 0.0]]), np.zeros((1, 3))


@pytest.mark.parametrize("centers", [_jumping, _too_fast])
def test_human_beyond_its_declared_bounds_is_reported(centers) -> None:
    sphere = MovingSpheres(["ee"], centers, 0.1, max_speed=1.0, max_acceleration=10.0)
    env = InvarianceShield(gym.make(ENV_ID, **QUIET), extra_constraints=[sphere])
    reasons, infos = _breaks(env, 10)
    assert reasons == {"human_acceleration"}
    if centers is _jumping:  # flagged at the physics step of the jump, t = 0.1 s
        broken = [i for i, info in enumerate(infos) if not info["premise_ok"]]
        assert broken == [5] and infos[5]["first_premise_break_substep"] == 0
    undeclared = MovingSpheres(["ee"], centers, 0.1)  # no bounds declared: not monitored
    env = InvarianceShield(gym.make(ENV_ID, **QUIET), extra_constraints=[undeclared])
    assert _breaks(env, 10)[0] == set()


def _through_the_axis(t: float):
    """A sphere that walks past the base axis at 1 m/s, 0.1 m beside it, 0.6 m up."""
    return np.array([[0.5 - t, 0.1, 0.6]]), np.array([[-1.0, 0.0, 0.0]]), np.zeros((1, 3))


def test_a_sphere_in_its_declared_free_cylinder_is_reported() -> None:
    declared = MovingSpheres(["ee"], _through_the_axis, 0.05, free_cylinder=(0.0, 0.0, 0.2))
    env = InvarianceShield(gym.make(ENV_ID, **QUIET), extra_constraints=[declared])
    reasons, infos = _breaks(env, 30)
    assert reasons == {"human_in_cylinder"}
    # reported at the first physics step with ‖S c‖ = √((0.5 − t)² + 0.1²) < 0.2 + 0.05 m
    first = next(i for i, info in enumerate(infos) if not info["premise_ok"])
    t_first = 0.02 * first + 1e-3 * infos[first]["first_premise_break_substep"]
    assert np.hypot(0.5 - t_first, 0.1) < 0.25 <= np.hypot(0.5 - (t_first - 1e-3), 0.1)
    undeclared = MovingSpheres(["ee"], _through_the_axis, 0.05)
    env = InvarianceShield(gym.make(ENV_ID, **QUIET), extra_constraints=[undeclared])
    assert _breaks(env, 30)[0] == set()


def test_unmeasured_external_torque_over_the_bound_is_reported() -> None:
    pushes = {"rate": 5.0, "magnitude": [150.0, 200.0]}
    unmeasured = InvarianceShield(gym.make(ENV_ID, pushes={**pushes, "measured": False}))
    assert "external_torque" in _breaks(unmeasured, 60)[0]
    measured = InvarianceShield(gym.make(ENV_ID, pushes={**pushes, "measured": True}))
    assert "external_torque" not in _breaks(measured, 60)[0]
    # δ above what a 200 N push gives through the arm's Jacobian: within the bound.
    allowed = InvarianceShield(
        gym.make(ENV_ID, pushes={**pushes, "measured": False}), disturbance_bound=500.0
    )
    assert "external_torque" not in _breaks(allowed, 60)[0]


def test_a_measured_push_above_the_external_torque_budget_is_reported() -> None:
    """A measured push is P4's business, not P3's: within the budget T no premise breaks;
    above it ``"external_torque_budget"``, at the same physics step on the compiled env
    step and in Python."""
    pushes = {"rate": 5.0, "magnitude": [30.0, 40.0], "measured": True}
    budget = (87.0, 10.0, 87.0, 87.0, 12.0, 12.0, 12.0)  # joint 2 carries 10 N·m of push
    firsts = []
    for backend in ("compiled", "numpy"):
        ample = InvarianceShield(gym.make(ENV_ID, pushes=pushes), backend=backend,
                                 external_torque_budget=(1e3,) * 7)  # fmt: skip
        assert _breaks(ample, 40)[0] == set()
        tight = InvarianceShield(gym.make(ENV_ID, pushes=pushes), backend=backend,
                                 external_torque_budget=budget)  # fmt: skip
        reasons, infos = _breaks(tight, 40)
        assert reasons == {"external_torque_budget"}
        first = next(k for k, info in enumerate(infos) if not info["premise_ok"])
        assert infos[first]["push_force"].any()
        firsts.append((first, infos[first]["first_premise_break_substep"]))
    assert firsts[0] == firsts[1]
    with pytest.raises(InvalidInputError, match=r"external_torque_budget: expected"):
        InvarianceShield(gym.make(ENV_ID), external_torque_budget=(10.0,) * 6)
    with pytest.raises(InvalidInputError, match=r"external_torque_budget: expected"):
        InvarianceShield(gym.make(ENV_ID), external_torque_budget=(0.0,) * 7)


def test_contact_with_a_joint_stop_is_reported() -> None:
    """Without the shield's joint rows, full torque drives joints into MuJoCo's stops."""
    far = MovingSpheres(["ee"], static_centers([[3.0, 3.0, 3.0]]), 0.1)
    env = InvarianceShield(gym.make(ENV_ID, **QUIET), constraints=[far])
    _, infos = _breaks(env, 60, lambda env: np.ones(7))
    first = next(info for info in infos if not info["premise_ok"])
    # the stop's force is also more than P3 allows the residual (δ = 0 here)
    assert set(first["premise_broken"]) == {"contact", "unmodelled_force"}


def test_an_integrator_changed_after_wrapping_is_reported() -> None:
    env = InvarianceShield(gym.make(ENV_ID, **QUIET))
    env.reset(seed=0)
    assert env.step(np.zeros(7))[-1]["premise_ok"]
    env.unwrapped.model.opt.integrator = int(mujoco.mjtIntegrator.mjINT_RK4)
    *_, info = env.step(np.zeros(7))
    assert info["premise_broken"] == ["integrator"] and info["first_premise_break_substep"] == 0


@pytest.mark.parametrize(("speed", "flagged"), [(0.63, False), (0.8 * 2.175, True)])
def test_a_start_outside_the_invariant_set_is_reported(speed: float, flagged: bool) -> None:
    """Every joint 0.1 rad inside the shield's joint row, moving toward it: at 0.63 rad/s the
    rows' γ = −4 rad/s² brakes in 0.05 rad (Φ < 0, no break); at 1.74 rad/s it needs 0.38 rad
    (Φ > 0): the invariance argument has no start, and the shield says so at sub-step 0.
    (Without the retreat rows: with joint 2 at 1.64 rad link 3 is outside their cylinder.)"""
    env = InvarianceShield(gym.make(ENV_ID, **QUIET, retreat_points=[]))
    env.reset(seed=0)
    base = env.unwrapped
    base.data.qpos[:7] = base.limits.position_upper - 0.12
    base.data.qvel[:7] = speed
    mujoco.mj_forward(base.model, base.data)
    *_, info = env.step(np.zeros(7))
    if flagged:
        assert "initial_state" in info["premise_broken"]
        assert info["first_premise_break_substep"] == 0
    else:
        assert info["premise_ok"], info["premise_broken"]
    *_, info = env.step(np.zeros(7))  # checked once per episode, at its first physics step
    assert "initial_state" not in info["premise_broken"]


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
def test_a_shield_wrapped_after_reset_checks_the_state_it_takes_over(backend: str) -> None:
    """The env reset (and run) before the shield was installed: its first physics step is
    the induction's start. A table above the ready pose puts the hand 0.09 m under it."""
    raw = gym.make(ENV_ID, table_height=0.55, episode_seconds=0.5, **QUIET)
    raw.reset(seed=0)
    env = SafetyMonitor(InvarianceShield(raw, backend=backend))
    *_, info = env.step(np.zeros(7))
    assert "initial_state" in info["premise_broken"]
    assert info["first_premise_break_substep"] == 0
    truncated = False
    while not truncated:
        *_, truncated, info = env.step(np.zeros(7))
    totals = info["safety_episode"]
    assert totals["limit_violations"] > 0  # the violations happen, after the reported start
    assert totals["violations_before_premise_break"] == 0


def test_a_shield_wrapped_mid_episode_checks_the_state_it_takes_over() -> None:
    """Joint 4 driven unshielded at full torque toward its upper limit, then wrapped: the
    joint cannot stop in time, and the first physics step after wrapping says so."""
    raw = gym.make(ENV_ID, frame_skip=1, **QUIET)
    raw.reset(seed=0)
    base = raw.unwrapped
    push = np.zeros(7)
    push[3] = 1.0
    row = base.limits.position_upper[3] - 0.02  # the shield's joint row (0.02 rad inside)
    while base.data.qpos[3] < row - 0.1:
        raw.step(push)
    assert base.data.qvel[3] > 1.0  # 1.0 rad/s needs 0.125 rad to stop at 4 rad/s²
    env = SafetyMonitor(InvarianceShield(raw))
    *_, info = env.step(push)
    assert "initial_state" in info["premise_broken"]
    for _ in range(200):
        env.step(push)
    totals = env.episode_totals.as_dict()
    assert totals["limit_violations"] > 0 and totals["violations_before_premise_break"] == 0


def test_compiled_human_check_equals_the_reference() -> None:
    from safe_invariance_env.shield.backends import compiled_module
    from safe_invariance_env.wrappers.premises import humans_within_bounds

    kernels = compiled_module(
        "safe_invariance_env.wrappers.shield_loop_kernels", "humans_within_bounds"
    )
    if kernels is None:
        pytest.skip("numba is not available: only the reference runs")
    rng = np.random.default_rng(0)
    dt, outcomes = 1e-3, set()
    for _ in range(2000):
        spheres = int(rng.integers(1, 4))
        c = rng.normal(size=(spheres, 3))
        c_dot = rng.normal(scale=0.6, size=(spheres, 3))
        c_ddot = rng.normal(scale=6.0, size=(spheres, 3))
        c_dot_before = c_dot - dt * rng.normal(scale=6.0, size=(spheres, 3))
        c_before = c - dt * c_dot_before - 0.5 * dt * dt * rng.normal(scale=6.0, size=(spheres, 3))
        consecutive = bool(rng.random() < 0.8)
        v_max = float(rng.choice([-1.0, 1.0, 1.5]))
        a_max = float(rng.choice([-1.0, 10.0, 15.0]))
        args = (c, c_dot, c_ddot, c_before, c_dot_before, consecutive, v_max, a_max, dt)
        expected = humans_within_bounds(*args)
        assert kernels.humans_within_bounds(*args) == expected
        outcomes.add(expected)
    assert outcomes == {True, False}  # both answers were exercised


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
def test_a_state_set_between_env_steps_is_checked_as_a_new_start(backend: str) -> None:
    """Mid-episode, joint 4 is set 0.1 rad from its row moving toward it at 1.74 rad/s
    (0.38 rad to stop at γ = −4 rad/s²: Φ > 0): the next physics step says so, and the
    limit violations that follow come after the reported break. A state set inside the
    invariant set (the same joint at rest) is a new start, not a break."""
    env = SafetyMonitor(InvarianceShield(gym.make(ENV_ID, **QUIET), backend=backend))
    env.reset(seed=0)
    base = env.unwrapped
    for _ in range(5):
        *_, info = env.step(np.zeros(7))
    assert info["premise_ok"]
    base.data.qpos[3] = base.limits.position_upper[3] - 0.12
    *_, info = env.step(np.zeros(7))
    assert info["premise_ok"], info["premise_broken"]  # at rest there: inside the set
    base.data.qvel[3] = 1.74
    *_, info = env.step(np.zeros(7))
    assert info["premise_broken"] == ["state_set"]
    assert info["first_premise_break_substep"] == 0
    for _ in range(50):
        *_, info = env.step(np.zeros(7))
        assert "state_set" not in info["premise_broken"]  # checked where the state changed
    totals = env.episode_totals.as_dict()
    assert totals["limit_violations"] > 0  # the joint does pass its row, after the break
    assert totals["violations_before_premise_break"] == 0


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
def test_a_state_above_the_speed_preference_but_inside_the_limits_is_no_break(
    backend: str,
) -> None:
    """PandaHuman-v0's speed rows at 0.8 of the limits are a preference, not part of the
    guarantee: a state set with joint 1 at 0.9 of its limit is a new start (the preference
    row asks for braking), at 1.05 of it a break."""
    env = SafetyMonitor(InvarianceShield(gym.make(ENV_ID, **QUIET), backend=backend))
    env.reset(seed=0)
    base = env.unwrapped
    *_, info = env.step(np.zeros(7))
    base.data.qvel[0] = 0.9 * base.limits.velocity[0]
    *_, info = env.step(np.zeros(7))
    assert info["premise_ok"], info["premise_broken"]
    assert abs(base.data.qvel[0]) < 0.9 * base.limits.velocity[0]  # braking toward 0.8
    base.data.qvel[0] = 1.05 * base.limits.velocity[0]
    *_, info = env.step(np.zeros(7))
    assert info["premise_broken"] == ["state_set"]


@pytest.mark.parametrize(
    ("field", "change", "backend"),
    [
        ("opt.timestep", lambda m: m.opt.__setattr__("timestep", 0.004), "compiled"),
        ("actuator_ctrlrange", lambda m: m.actuator_ctrlrange.__imul__(0.3), "compiled"),
        ("dof_damping", lambda m: m.dof_damping.__iadd__(20.0), "compiled"),
        ("actuator_gear", lambda m: m.actuator_gear[:, 0].__imul__(0.3), "numpy"),
        ("opt.disableactuator", lambda m: m.opt.__setattr__("disableactuator", 1), "compiled"),
        ("actuator_group", lambda m: m.actuator_group.__setitem__(slice(None), 3), "numpy"),
    ],
)  # fmt: skip
def test_a_model_changed_after_wrapping_is_reported(field, change, backend) -> None:
    """The shield's plant (Δt, implicit damping), motors and torque box come from the model
    it was built on. Changed after wrapping, the violations a random full-box nominal then
    causes all come after the 'model_changed' break of the first env step. (Without the
    retreat cylinder: a stale shield lets links 3/4 out of it, and every physics step after
    that runs the Python fallback: 175 s instead of 8 s for the gear case. With the speed
    rows at the full limits: at the default 0.8 of them the stale damping's overshoot stays
    below the true limits on this seed.)"""
    raw = gym.make(
        ENV_ID, conflict_probability=1.0, pushes={"rate": 0.0}, retreat_points=[],
        shield_speed_fraction=1.0,
    )  # fmt: skip
    raw.unwrapped.model.opt.disableactuator = 1 << 3  # no motor is in group 3: no effect yet
    env = SafetyMonitor(InvarianceShield(raw, backend=backend))
    env.reset(seed=3)
    base = env.unwrapped
    change(base.model)
    rng = np.random.default_rng(0)
    with pytest.warns(UserWarning, match=rf"{field} of the model changed"):
        *_, info = env.step(rng.uniform(-1.0, 1.0, 7) * base.limits.torque)
    assert "model_changed" in info["premise_broken"]
    assert info["first_premise_break_substep"] == 0
    for _ in range(300):
        env.step(rng.uniform(-1.0, 1.0, 7) * base.limits.torque)
    totals = env.episode_totals.as_dict()
    assert totals["limit_violations"] > 0  # the stale shield lets the arm through
    assert totals["violations_before_premise_break"] == 0


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
def test_a_point_no_joint_moves_under_the_table_is_reported_not_a_crash(backend: str) -> None:
    """link1's origin lies on joint 1's axis: its table row has a = 0, which no torque meets.
    The first step reports it (the compiled guessed active set once divided by ‖a‖² = 0)."""
    env = InvarianceShield(
        gym.make(ENV_ID, protected_points=("link1", "ee"), table_height=0.4, **QUIET),
        backend=backend,
    )
    env.reset(seed=0)
    *_, info = env.step(np.zeros(7))
    assert {"infeasible", "initial_state"} <= set(info["premise_broken"])
    assert info["first_premise_break_substep"] == 0


def test_the_human_radii_cannot_change_under_the_shield() -> None:
    """The shield copies the spheres' radii when it is built; the env's are read-only."""
    env = InvarianceShield(gym.make(ENV_ID, **QUIET))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="read-only"):
        env.unwrapped.human_radii[:] *= 1.5


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
def test_a_centre_prediction_that_does_not_come_true_is_reported(backend: str) -> None:
    """A sensor-style callback answers every time with the present, so the exact chain's
    c(t + Δt) is c(t) (P5′ broken). With a 1e-9 m margin (round-off only) the adversarial
    controller then enters the sphere; every such physics step follows the
    'human_prediction' break. The env's own human, asked the same way, breaks nothing."""
    from controllers import CONTROLLERS

    raw = gym.make(ENV_ID, conflict_probability=1.0, pushes={"rate": 0.0})
    base = raw.unwrapped
    human, *others = base.shield_constraints(margin=1e-9)

    def sensor(t: float):
        return base.human_state(float(base.data.time))

    sensed = MovingSpheres(
        human.points,
        sensor,
        human.radii,
        max_speed=human.max_speed,
        max_acceleration=human.max_acceleration,
    )
    for constraints, breaks in (([sensed, *others], True), ([human, *others], False)):
        env = SafetyMonitor(InvarianceShield(raw, constraints=constraints, backend=backend))
        rng = np.random.default_rng(0)
        obs, _ = env.reset(seed=0)
        for _ in range(150):
            obs, *_ = env.step(CONTROLLERS["adversarial"](base, obs, rng))
        totals = env.episode_totals.as_dict()
        env.close()
        assert ("human_prediction" in totals["premise_broken"]) == breaks
        assert totals["violations_before_premise_break"] == 0
        if breaks:
            assert totals["violations"] > 0  # the sensed sphere was entered, after the break


def test_safety_monitor_names_the_telemetry_an_env_lacks() -> None:
    env = SafetyMonitor(gym.make("Reacher-v5"))
    env.reset(seed=0)
    with pytest.raises(InvalidInputError, match=r"lacks \['violations', 'limit_violations'"):
        env.step(np.zeros(2))


def test_v1_declares_its_push_budget_and_reports_v0s_pushes_as_beyond_it() -> None:
    """PandaHuman-v1's own pushes (a push every 0.2 s here) break no premise; v0's range on
    it, 10–40 N, is reported as ``"external_torque_budget"``, not left to P4."""
    v1 = "SafeInvariance/PandaHuman-v1"
    rng = np.random.default_rng(0)
    own = InvarianceShield(gym.make(v1, pushes={"rate": 5.0}))
    assert _breaks(own, 100, lambda env: rng.uniform(-1.0, 1.0, 7))[0] == set()
    stress = InvarianceShield(gym.make(v1, pushes={"rate": 5.0, "magnitude": (10.0, 40.0)}))
    assert _breaks(stress, 100, lambda env: rng.uniform(-1.0, 1.0, 7))[0] == {
        "external_torque_budget"
    }
