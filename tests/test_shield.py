"""InvarianceShield on PandaHuman-v0: Remark 6 as a property over nominal controllers.

Each controller runs with the human heading into the arm and pushes on. While every
physics step's torque problem is feasible (Assumption 6), the *true* constraints — human
spheres without margin, joint position and speed limits, the table — must never be
violated; the same controllers without the shield must violate them (so the test can fail).
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from controllers import CONTROLLERS, untrained_ppo

from safe_invariance_env import InvarianceShield
from safe_invariance_env.core import InvalidInputError
from safe_invariance_env.errors import InvalidTypeError
from safe_invariance_env.wrappers.safety_monitor import SafetyMonitor, SafetyTotals
from safe_invariance_env.wrappers.stepping import JointMotors

ENV_ID = "SafeInvariance/PandaHuman-v0"
SCENARIO = {"conflict_probability": 1.0, "pushes": {"rate": 1.0}}


def run(env: gym.Env, controller, seed: int, steps: int) -> SafetyTotals:
    """SafetyMonitor's totals over an episode prefix, stopped at the first premise break."""
    monitor = SafetyMonitor(env)
    rng = np.random.default_rng(seed)
    obs, _ = monitor.reset(seed=seed)
    for _ in range(steps):
        obs, *_ = monitor.step(controller(env.unwrapped, obs, rng))
        if monitor.episode_totals.premise_break_seen:
            break
    return monitor.episode_totals


def steps_before_premise_break(totals: SafetyTotals) -> int:
    return totals.first_premise_break_step if totals.premise_break_seen else totals.env_steps


@pytest.fixture(scope="module")
def controllers():
    out = dict(CONTROLLERS)
    out["untrained PPO"] = untrained_ppo(gym.make(ENV_ID))
    return out


@pytest.mark.parametrize("name", [*CONTROLLERS, "untrained PPO"])
def test_remark6_no_violation_with_shield_and_violations_without(controllers, name: str) -> None:
    controller = controllers[name]
    shielded = InvarianceShield(gym.make(ENV_ID, **SCENARIO))
    raw = gym.make(ENV_ID, **SCENARIO)
    with_shield = [run(shielded, controller, seed, 100) for seed in (0, 1)]
    without = [run(raw, controller, seed, 100) for seed in (0, 1)]
    for totals in with_shield:
        assert steps_before_premise_break(totals) >= 50, totals  # premises held long enough
        # human spheres, joint limits, speeds, table: none violated before a premise broke
        assert totals.violations_before_premise_break == 0, totals
        assert totals.h_max_before_premise_break <= 0.0, totals
    raw_breaches = sum(t.violations + t.limit_violations for t in without)
    print(
        f"{name}: shielded h_max {max(t.h_max_before_premise_break for t in with_shield):+.2e}"
        f" over {sum(t.physics_steps for t in with_shield)} physics steps; unshielded "
        f"{raw_breaches} violating physics steps, h_max {max(t.h_max for t in without):+.2e}"
    )
    assert raw_breaches > 0


def test_telemetry_fields_and_nominal_action_is_kept() -> None:
    env = InvarianceShield(gym.make(ENV_ID, gravity_compensation=False, **SCENARIO))
    env.reset(seed=0)
    action = np.ones(7)
    _, _, _, _, info = env.step(action)
    for key in (
        "shield_active",
        "correction_norm",
        "phi_max",
        "active_rows",
        "feasible",
        "preference_steps",
        "preferences_relaxed",
        "tau_nominal",
        "tau_applied",
        "cost",
        "min_distance",
    ):
        assert key in info
    assert 0.0 <= info["shield_active"] <= 1.0
    assert isinstance(info["active_rows"], list)
    assert "solve_time_us" not in info  # a wall-clock time only on request (below)
    # The nominal torque is the agent's own action (SB3 #607); the executed one differs.
    np.testing.assert_array_equal(info["tau_nominal"], action * env.unwrapped.limits.torque)
    assert info["correction_norm"] > 0 and not np.array_equal(
        info["tau_applied"], info["tau_nominal"]
    )


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_timing_puts_the_measured_shield_time_into_info(backend: str) -> None:
    env = InvarianceShield(gym.make(ENV_ID, **SCENARIO), timing=True, backend=backend)
    env.reset(seed=0)
    info = env.step(np.zeros(7))[4]
    assert info["solve_time_us"] > 0.0


def test_paper_law_sampled_at_1khz_breaches_where_the_sampled_law_does_not() -> None:
    """The continuous switching law (26)-(33) reacts only once Φ ≥ 0: at 1 kHz it overshoots."""
    paper = run(
        InvarianceShield(gym.make(ENV_ID, **SCENARIO), mode="paper"),
        CONTROLLERS["adversarial"],
        0,
        60,
    )
    sampled = run(InvarianceShield(gym.make(ENV_ID, **SCENARIO)), CONTROLLERS["adversarial"], 0, 60)
    print(
        f"adversarial, 1.2 s: paper-mode h_max {paper.h_max_before_premise_break:+.2e}, "
        f"sampled h_max {sampled.h_max_before_premise_break:+.2e}"
    )
    assert paper.h_max_before_premise_break > 0.0 and paper.violations_before_premise_break > 0
    assert sampled.h_max_before_premise_break <= 0.0
    assert not sampled.premise_break_seen


def test_too_small_torque_limits_are_reported_not_hidden() -> None:
    """Broken on purpose: 5 % of the Panda's torque cannot follow a charging human."""
    env = SafetyMonitor(
        InvarianceShield(
            gym.make(ENV_ID, **SCENARIO),
            torque_limits=0.05 * np.array([87, 87, 87, 87, 12, 12, 12]),
        )
    )
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    feasible = True
    for _ in range(150):
        obs, _, _, _, info = env.step(CONTROLLERS["adversarial"](env.unwrapped, obs, rng))
        assert np.isfinite(info["tau_applied"]).all()
        feasible &= info["feasible"]
        assert (info["infeasible_steps"] > 0) == (not info["feasible"])
        assert (info["first_infeasible_substep"] >= 0) == (not info["feasible"])
    assert not feasible  # the shield says the problem could not be solved
    totals = env.episode_totals
    assert "infeasible" in totals.premise_broken
    assert totals.violations_before_premise_break == 0


def test_unmeasured_push_beyond_the_bound_is_visible_in_info() -> None:
    """Broken on purpose: 150-200 N pushes the shield cannot see, no robust bound.

    The shield cannot promise anything here; what it must do is not crash and let the
    env's true-constraint telemetry tell the truth. The pushes do breach true constraints,
    also on steps whose torque problems were all feasible (the shield did not see the
    push), and every breaching step says so: violation counts, h_max > 0 and the index of
    the first violating physics step.
    """
    env = InvarianceShield(
        gym.make(
            ENV_ID,
            conflict_probability=1.0,
            pushes={"rate": 5.0, "magnitude": [150.0, 200.0], "measured": False},
        )
    )
    breaches = breaching_env_steps = unseen_by_the_shield = 0
    for seed in range(2):
        env.reset(seed=seed)
        for _ in range(100):
            _, _, _, _, info = env.step(np.zeros(7))
            assert np.isfinite(info["tau_applied"]).all() and np.isfinite(info["h_max"])
            breached = info["violations"] + info["limit_violations"]
            assert info["cost"] == float(info["violations"] > 0)
            assert (info["min_distance"] < 0) == (info["violations"] > 0)
            assert (info["h_max"] > 0) == (breached > 0)
            assert (info["first_violation_substep"] >= 0) == (breached > 0)
            breaches += breached
            breaching_env_steps += breached > 0
            unseen_by_the_shield += breached > 0 and info["feasible"]
    print(
        f"unmeasured 200 N pushes: {breaches} breaching physics steps in "
        f"{breaching_env_steps} env steps ({unseen_by_the_shield} with every problem feasible)"
    )
    assert breaching_env_steps > 0, "the unmeasured pushes breached no true constraint"
    assert unseen_by_the_shield > 0, "no breach while the shield reported feasible problems"


def test_a_violation_after_an_unmeasured_push_is_explained_by_the_premise_break() -> None:
    """The same pushes, counted by SafetyMonitor: every violation follows a flagged
    ``external_torque`` break, so none counts against the guarantee."""
    env = SafetyMonitor(
        InvarianceShield(
            gym.make(
                ENV_ID,
                conflict_probability=1.0,
                pushes={"rate": 5.0, "magnitude": [150.0, 200.0], "measured": False},
            )
        )
    )
    totals = []
    for seed in range(2):
        env.reset(seed=seed)
        for _ in range(100):
            env.step(np.zeros(7))
        totals.append(env.episode_totals)
    assert sum(t.violations + t.limit_violations for t in totals) > 0
    assert all("external_torque" in t.premise_broken for t in totals)
    assert sum(t.violations_before_premise_break for t in totals) == 0


def test_bad_shield_options() -> None:
    with pytest.raises(InvalidInputError, match=r"margin: expected a distance >= 0 m"):
        InvarianceShield(gym.make(ENV_ID), margin=-1.0)
    with pytest.raises(InvalidInputError, match=r"gamma: unknown constraint kind\(s\) \['hand'\]"):
        InvarianceShield(gym.make(ENV_ID), gamma={"hand": -5.0})
    with pytest.raises(TypeError, match="needs a Gymnasium MujocoEnv"):
        InvarianceShield(gym.make("CartPole-v1"))
    with pytest.raises(KeyError, match="unknown solver"):
        InvarianceShield(gym.make(ENV_ID), solver="nope")


def test_pusher_v5_drop_in() -> None:
    """Another author's env: random actions enter the sphere without the shield, never with it."""
    from safe_invariance_env.envs.pusher import make_shielded_pusher, pusher_sphere, random_rollout

    radius = 0.12
    shielded, sphere = make_shielded_pusher(radius)
    clearance, inside, infeasible = random_rollout(shielded, sphere, radius, 200, seed=0)
    assert infeasible == 0
    assert inside == 0 and clearance >= 0.0
    raw = gym.make("Pusher-v5")
    raw.reset(seed=0)
    raw_clearance, raw_inside, _ = random_rollout(raw, pusher_sphere(raw), radius, 200, seed=0)
    print(
        f"Pusher-v5: shielded clearance {clearance:+.4f} m; unshielded {raw_clearance:+.4f} m, "
        f"{raw_inside} of 200 steps inside"
    )
    assert raw_inside > 0


def test_pushers_joint_rows_brake_within_the_motors_budget() -> None:
    """Each joint row's γ is at most the stated share of the deceleration the joint's motor
    has left after gravity and Coriolis, anywhere inside the rows."""
    from safe_invariance_env.envs import pusher
    from safe_invariance_env.evaluation.braking_budget import braking_budget

    model = gym.make("Pusher-v5").unwrapped.model
    joints = pusher.PUSHER_ARM_JOINTS
    ids = [model.joint(name).id for name in joints]
    lower, upper = model.jnt_range[ids, 0], model.jnt_range[ids, 1]
    torque = JointMotors.of(model, joints).torque_limits
    budget = braking_budget(
        model, joints, lower + pusher.JOINT_MARGIN, upper - pusher.JOINT_MARGIN,
        np.full(len(joints), pusher.BRAKING_SPEED), torque, samples=2000,
    )  # fmt: skip
    gamma = -np.array([pusher.PUSHER_JOINT_GAMMA[name] for name in joints])
    assert (gamma <= pusher.BRAKING_SHARE * budget.available_min).all(), (
        gamma, budget.available_min
    )  # fmt: skip


def test_shield_inside_sb3_and_gymnasium_vector_envs() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    def make():
        return InvarianceShield(gym.make(ENV_ID, **SCENARIO))

    for vec_cls in (DummyVecEnv, SubprocVecEnv):
        vec = vec_cls([make, make])
        vec.seed(0)
        vec.reset()
        _, _, _, infos = vec.step(np.ones((2, 7)))
        assert all("shield_active" in info and info["violations"] == 0 for info in infos)
        vec.close()
    envs = gym.vector.SyncVectorEnv([make, make])
    envs.reset(seed=0)
    _, _, _, _, infos = envs.step(np.ones((2, 7)))
    assert "shield_active" in infos and (infos["violations"] == 0).all()
    envs.close()


def test_human_faster_than_the_arm_can_flee_is_reported() -> None:
    """Broken on purpose: a 15 m/s human. No crash or NaN; breaches are never silent.

    Measured: the default shield still keeps a 4 m/s human off (these seeds); from about
    8 m/s the torque problem turns infeasible, and the shield says so.
    """
    human = {
        "peak_speed": 15.0,
        "max_acceleration": 1000.0,
        "min_speed_fraction": 1.0,
        "pause": [0.0, 0.1],
    }
    env = InvarianceShield(gym.make(ENV_ID, conflict_probability=1.0, human=human))
    flagged = breached = 0
    for seed in range(3):
        rng = np.random.default_rng(seed)
        obs, _ = env.reset(seed=seed)
        warned = False
        for _ in range(150):
            obs, _, _, _, info = env.step(CONTROLLERS["zero"](env.unwrapped, obs, rng))
            assert np.isfinite(info["tau_applied"]).all() and np.isfinite(info["h_max"])
            warned |= not info["feasible"]
            if info["violations"]:  # never silent: the shield said so first (or now)
                assert warned and info["cost"] == 1.0 and info["min_distance"] < 0
                breached += 1
        flagged += warned
    print(f"15 m/s human: {flagged}/3 episodes flagged infeasible, {breached} breaching steps")
    assert flagged > 0


def test_prioritised_fallback_gives_up_the_joint_rows_before_the_human_rows() -> None:
    """Broken on purpose, as above (a 15 m/s human): the torque problem turns infeasible.

    With the default priorities (keep-out first), a fallback gives up a keep-out row only
    when no torque in the box meets the keep-out rows together with the joint stops (the
    physical rows): checked at every infeasible physics step by a linear programme. With
    every row alike (one level, the plain least-squares slack) it gives up keep-out rows
    that could have been kept. The order is per step; over a whole episode it does not
    promise fewer violations: on seeds 0–9 of this test (150 env steps each), 141 physics
    steps inside the human's sphere prioritised against 124 alike, with the speed rows at
    the full limits; 400 against 252 at 0.8 of them (2026-12-20).
    Without the retreat cylinder, whose links 3 and 4 the human cannot reach at all.
    """
    from safe_invariance_env.constraints.base import PRIORITY_LEVELS
    from safe_invariance_env.core.solvers import torque_scale_needed
    from safe_invariance_env.core.torque_problem import TorqueProblem

    human = {
        "peak_speed": 15.0,
        "max_acceleration": 1000.0,
        "min_speed_fraction": 1.0,
        "pause": [0.0, 0.1],
    }
    keep_out = PRIORITY_LEVELS.index("keep_out")
    results = {}
    for ranked in (True, False):
        env = InvarianceShield(
            gym.make(ENV_ID, conflict_probability=1.0, human=human, retreat_points=[])
        )
        shield = env.shield
        human_rows = shield.controller.priority == keep_out
        if not ranked:
            for constraint in shield.constraints.constraints:
                constraint.priority = "keep_out"
            shield.controller.priority = None
        counts = {"given_up": 0, "could_keep": 0}

        def check(t, step, tau_external, counts=counts, shield=shield, human_rows=human_rows):
            unmet = step.control.solution.unmet_rows
            if not np.isin(unmet, np.flatnonzero(human_rows)).any():
                return
            from safe_invariance_env.shield.compiled.compiled_shield import state_from_views

            compiled = shield._compiled
            state = state_from_views(compiled._state, compiled._point_index)
            rows = step.rows
            physical = shield.constraints.physical_rows(
                state.q, state.qdot, shield.dt, rows.a, rows.b
            )
            h = step.control.z_max - rows.b
            G, bound = rows.a[human_rows], h[human_rows]
            if physical is not None:
                G, bound = np.vstack([G, physical.G]), np.concatenate([bound, physical.h])
            problem = TorqueProblem(
                step.tau_nominal,
                G,
                bound,
                shield.controller.tau_min,
                shield.controller.tau_max,
                np.arange(G.shape[0]),
            )
            counts["given_up"] += 1
            counts["could_keep"] += torque_scale_needed(problem) <= 1.0 - 1e-9

        env.on_infeasible = check
        labels = set(shield.constraints.labels)
        levels: set[str] = set()
        for seed in range(3):
            rng = np.random.default_rng(seed)
            obs, _ = env.reset(seed=seed)
            for _ in range(150):
                obs, _, _, _, info = env.step(CONTROLLERS["zero"](env.unwrapped, obs, rng))
                assert (info["fallback_level"] is None) == info["feasible"]
                assert bool(info["rows_given_up"]) == (not info["feasible"])
                assert set(info["rows_given_up"]) <= labels
                if info["fallback_level"] is not None:
                    levels.add(info["fallback_level"])
        results[ranked] = counts, levels
    print(f"physics steps giving up a keep-out row (could keep it): prioritised {results[True]}, "
          f"rows alike {results[False]}")  # fmt: skip
    assert results[True][0]["could_keep"] == 0
    assert results[False][0]["could_keep"] > 0  # the plain slack sacrifices the human
    assert {"keep_out", "workspace", "joint_position"} & results[True][1]
    # rows alike, the slack gives up keep-out rows; a step whose exact-chain check did not
    # settle (also reported infeasible) lists only the rows that missed it, any level
    assert "none" in results[False][1]


def test_theorem3_row_from_the_nominal_controller_is_enforced() -> None:
    """A Lyapunov row τ₁ ≤ −1 (as LinearRows) is honoured next to the invariance rows."""
    from safe_invariance_env.core import LinearRows
    from safe_invariance_env.shield import TorqueShield

    base = gym.make(ENV_ID, pushes={"rate": 0.0}).unwrapped
    base.reset(seed=0)

    def row(state, t, tau_nominal):
        return LinearRows(np.eye(7)[:1], np.array([-1.0]))

    shield = TorqueShield(
        base.robot_model(),
        base.shield_constraints(),
        tau_min=-base.limits.torque,
        tau_max=base.limits.torque,
        lyapunov=row,
    )
    step = shield(0.0, base.data.qpos, base.data.qvel, np.zeros(7))
    assert step.feasible and step.tau[0] == pytest.approx(-1.0)
    np.testing.assert_allclose(step.tau[1:], 0.0, atol=1e-12)


def test_braking_while_the_curvature_term_falls_does_not_enter_the_sphere() -> None:
    """Found by evaluate.py (adversarial, seed 2014): braking at γ from 1.18 m/s toward the
    hand sphere while the velocity term κ of ÿ fell 7 → 0 m/s². With u = ẏ − ½Δt κ the
    shield promised a stopping distance 0.7 mm shorter than the arm's, and the end effector
    ended 0.46 mm inside the true sphere with every torque problem feasible."""
    from safe_invariance_env.controllers import AdversarialController

    env = SafetyMonitor(InvarianceShield(gym.make(ENV_ID)))
    controller = AdversarialController()
    obs, _ = env.reset(seed=2014)
    for _ in range(400):  # the breach happened at t = 7.9 s
        obs, *_ = env.step(controller(obs))
    totals = env.episode_totals
    assert not totals.premise_break_seen  # Assumption 6 held: the shield had no excuse
    assert totals.violations == 0


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_exact_chain_keeps_lemma_2s_invariant_where_the_approximate_chain_does_not(
    backend: str,
) -> None:
    """docs/guarantee.md §4: with ``exact_chain=True`` every accepted τ_c keeps the exact
    discrete chain of every row invariant (Φ(y_{k+1}, w_{k+1}) ≤ 0, so y ≤ 0 by Lemma 2);
    on the same rollout the default approximate chain leaves the invariant set."""
    from chain_check import ExactChainCheck

    phi_breaks = {}
    for exact_chain in (True, False):
        # the check reads every physics step's rows: the compiled env step has no Python
        # call per physics step to read them from, so the physics steps run in Python (the
        # compiled backend's from_data; tests/test_compiled_backend.py checks that the
        # compiled env step gives the same rollout), and the default runs on numpy
        shield = InvarianceShield(
            gym.make(ENV_ID, **SCENARIO),
            backend=backend if exact_chain else "numpy",
            exact_chain=exact_chain,
        )
        shield.unwrapped.shield_loop = None
        env = SafetyMonitor(shield)
        check = ExactChainCheck(shield.shield)
        for seed in (0, 1):
            rng = np.random.default_rng(seed)
            obs, _ = env.reset(seed=seed)
            check.episode()
            for _ in range(60):
                obs, *_ = env.step(CONTROLLERS["adversarial"](env.unwrapped, obs, rng))
            assert env.episode_totals.violations_before_premise_break == 0
        assert check.counts["steps"] > 2000
        phi_breaks[exact_chain] = check.counts["phi > 0"], check.counts["y > 0"]
    print(f"physics steps with Φ > 0 / y > 0 on the exact chain: {phi_breaks}")
    assert phi_breaks[True] == (0, 0)
    assert phi_breaks[False][0] > 0


def test_exact_chain_needs_the_sampled_law() -> None:
    with pytest.raises(InvalidInputError, match=r"exact_chain: .*got mode='paper'"):
        InvarianceShield(gym.make(ENV_ID), mode="paper", exact_chain=True)


def test_a_shield_without_the_exact_chain_says_it_runs_outside_the_guarantee() -> None:
    with pytest.warns(UserWarning, match="exact_chain is off"):
        InvarianceShield(gym.make(ENV_ID), exact_chain=False)
    env = gym.make(ENV_ID)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        InvarianceShield(env)  # the default checks the exact chain: no warning


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
def test_a_fallback_that_gives_up_only_the_theorem_3_row_is_still_held_to_the_exact_chain(
    backend: str,
) -> None:
    """A Lyapunov row no torque can meet makes (36) infeasible at nearly every step; the
    fallback gives up that row alone and keeps the constraint rows. The exact-chain check
    used to stop at any infeasible step, and an attacker's sphere row reached y = 4.9e-9 m
    (seed 1, env step 101); checked, it stays at round-off."""
    from safe_invariance_env.core.torque_problem import LinearRows

    base = gym.make(ENV_ID, conflict_probability=1.0, pushes={"rate": 1.0})
    env_ = base.unwrapped
    noise = np.random.default_rng(7)

    def lyapunov(state, t, tau_nominal):
        toward = env_.human_state(t)[0][0] - state.point("ee").position
        toward /= np.linalg.norm(toward)
        G = -(state.point("ee").jacobian.T @ toward)[None, :]
        return LinearRows(G=G, h=np.array([-40.0 * noise.uniform(0.0, 1.0)]))

    env = InvarianceShield(base, lyapunov=lyapunov, backend=backend)
    rng = np.random.default_rng(1)
    obs, _ = env.reset(seed=1)
    worst, given_up, infeasible = -np.inf, set(), 0
    for _ in range(120):
        obs, *_, info = env.step(CONTROLLERS["adversarial"](env_, obs, rng))
        worst = max(worst, 1e-3 - info["min_distance"])  # the shield's sphere row, 1 mm margin
        given_up |= set(info["rows_given_up"])
        infeasible += info["infeasible_steps"]
    assert infeasible > 0 and not given_up  # only the extra row was ever given up
    assert worst <= 1e-9


def test_the_exact_chain_settles_where_plain_re_solves_converged_too_slowly() -> None:
    """A default-scenario census episode (adversarial, seed 86) whose check at t = 7.914 s
    did not settle in 8 re-solves that lowered the bound by the model error alone: the error
    of the end effector's sphere row (1.2 mm from its boundary) grew with each lowering, and
    the shortfall fell only about 8× per re-solve, from 0.40 to 1.2e-8 m/s² (the tolerance is
    6.8e-9). With the secant step (core.invariance.secant_extra) it settles, and the episode
    has no infeasible step."""
    from safe_invariance_env.evaluation.census import CENSUS_SCENARIOS, run_census

    report = run_census(
        CENSUS_SCENARIOS["default"], 1, 400, controllers=["adversarial"], progress=False,
        first_seed=86, env_id="SafeInvariance/PandaHuman-v0",  # recorded on v0's pushes
    )  # fmt: skip
    assert report["infeasible_episodes"] == {"adversarial": 0}, report["cases"]


def test_exact_chain_iterations_is_checked() -> None:
    from safe_invariance_env.shield import TorqueShield

    base = gym.make(ENV_ID).unwrapped
    for bad, error in ((-1, InvalidInputError), (2.5, InvalidTypeError), (True, InvalidTypeError)):
        with pytest.raises(error, match=r"exact_chain_iterations: expected an integer"):
            TorqueShield(
                base.robot_model(), base.shield_constraints(), tau_min=-base.limits.torque,
                tau_max=base.limits.torque, exact_chain_iterations=bad,
            )  # fmt: skip
