"""PandaHuman-v0's compiled env step (``envs.panda_kernels.env_substeps``) is its Python loop.

Each scenario runs twice from the same seed and actions: once as the env chooses (the
compiled loop), once forced onto the Python loop (``physics_step`` per physics step, with
the same compiled kernels for each piece). Observations, rewards and every info value
except the measured solve time must be bitwise equal.
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest
from controllers import CONTROLLERS
from test_constraints import below_ceiling

import safe_invariance_env  # noqa: F401  (registers the env)
from safe_invariance_env import InvarianceShield
from safe_invariance_env.constraints import FunctionConstraint, MovingSpheres
from safe_invariance_env.envs.panda_human import PandaHumanEnv

pytest.importorskip("numba")

ENV_ID = "SafeInvariance/PandaHuman-v0"
BUSY = {"conflict_probability": 1.0, "pushes": {"rate": 2.0}}
TIMED = "solve_time_us"  # a measured time: the only info that may differ


Shield = dict | Callable[[PandaHumanEnv], dict] | None
"""InvarianceShield keywords (None: unshielded), or a function of the env giving them
(constraints on that env's own human)."""


def _make(shield: Shield, python_loop: bool, **options) -> gym.Env:
    env = gym.make(ENV_ID, **options)
    if not env.unwrapped._compiled:
        pytest.skip("the env runs its numpy code (SAFE_INVARIANCE_BACKEND=numpy)")
    if shield is not None:
        env = InvarianceShield(env, **(shield(env.unwrapped) if callable(shield) else shield))
    if python_loop:
        env.unwrapped._compiled_loop_shield = lambda: False
    return env


def _rollouts(shield: Shield, controller: str, steps: int, seed: int, **options):
    """Both loops in lockstep: yields (compiled, python) step results."""
    envs = [_make(shield, python_loop, **options) for python_loop in (False, True)]
    observations = [env.reset(seed=seed)[0] for env in envs]
    rngs = [np.random.default_rng(seed) for _ in envs]
    policy = CONTROLLERS[controller]
    for _ in range(steps):
        results = [
            env.step(policy(env.unwrapped, obs, rng))
            for env, obs, rng in zip(envs, observations, rngs, strict=True)
        ]
        observations = [result[0] for result in results]
        yield envs, results


def _assert_same(compiled, python) -> None:
    np.testing.assert_array_equal(compiled[0], python[0])
    assert compiled[1:4] == python[1:4]
    ours, theirs = compiled[4], python[4]
    assert ours.keys() == theirs.keys()
    for key in ours.keys() - {TIMED}:
        np.testing.assert_array_equal(np.asarray(ours[key]), np.asarray(theirs[key]), err_msg=key)


def _run(shield: Shield, controller: str, steps: int, seed: int, **options) -> list[dict]:
    infos = []
    for envs, (compiled, python) in _rollouts(shield, controller, steps, seed, **options):
        _assert_same(compiled, python)
        assert envs[0].unwrapped.time == envs[1].unwrapped.time
        if shield is not None:  # the last physics step's ShieldStep, built from the buffers
            ours, theirs = (env.last_step for env in envs)
            np.testing.assert_array_equal(ours.tau, theirs.tau)
            np.testing.assert_array_equal(ours.phi, theirs.phi)
            np.testing.assert_array_equal(ours.control.z_max, theirs.control.z_max)
            assert ours.feasible == theirs.feasible
        infos.append(compiled[4])
    if shield is not None:  # every shielded physics step timed once, on either path
        physics_steps = round(envs[0].unwrapped.time / envs[0].unwrapped.model.opt.timestep)
        for env in envs:
            latency = env.latency.summary()
            assert latency["samples"] == physics_steps
            assert 0.0 < latency["p50_us"] <= latency["p99_us"] <= latency["max_us"]
    return infos


def test_the_unshielded_loop_is_the_python_loop() -> None:
    infos = _run(None, "random", 300, 2, **BUSY)
    assert sum(np.any(info["push_force"] != 0) for info in infos) > 20  # pushes happened
    assert min(info["min_distance"] for info in infos) < 0.3  # the human came close


def test_the_shielded_loop_is_the_python_loop_with_pushes_and_human_motion() -> None:
    infos = _run({}, "adversarial", 300, 1, **BUSY)
    assert sum(info["shield_active"] > 0 for info in infos) > 100
    assert sum(np.any(info["push_force"] != 0) for info in infos) > 20
    assert all(info["premise_ok"] for info in infos)


def test_an_infeasible_physics_step_returns_to_python_and_rejoins_the_loop() -> None:
    shield = {"torque_limits": 0.05 * np.array([87, 87, 87, 87, 12, 12, 12])}
    infos = _run(shield, "bang-bang", 100, 0, **BUSY)
    infeasible = [info for info in infos if not info["feasible"]]
    assert infeasible and any(info["infeasible_steps"] < 20 for info in infeasible)
    assert all("infeasible" in info["premise_broken"] for info in infeasible)


def test_premise_breaks_are_the_python_loops() -> None:
    # unmeasured pushes: external torque; joints driven into their stops: contact
    pushes = {"rate": 5.0, "magnitude": [150.0, 200.0], "measured": False}
    infos = _run({}, "zero", 60, 0, pushes=pushes)
    assert any("external_torque" in info["premise_broken"] for info in infos)

    def human_only(env: PandaHumanEnv) -> dict:  # no joint rows: the stops are reached
        return {"constraints": [MovingSpheres(["ee"], env.human_state, env.human_radii)]}

    infos = _run(human_only, "bang-bang", 60, 0, conflict_probability=0.0, pushes={"rate": 0.0})
    assert any("contact" in info["premise_broken"] for info in infos)


def test_a_human_beyond_its_declared_bounds_breaks_the_premise_in_both_loops() -> None:
    def slow_declared(env: PandaHumanEnv) -> dict:
        sphere = MovingSpheres(
            env.config.protected_points,
            env.human_state,
            env.human_radii + 1e-3,
            max_speed=0.2,
            max_acceleration=1.0,
        )
        return {"constraints": [sphere, *env.shield_constraints()[1:]]}

    declared = _make(slow_declared, False)
    declared.reset(seed=0)
    assert declared.unwrapped._compiled_loop_shield() is declared.unwrapped.shield_loop
    infos = _run(slow_declared, "random", 100, 5, **BUSY)
    assert any("human_acceleration" in info["premise_broken"] for info in infos)


def test_a_human_in_the_declared_free_cylinder_breaks_the_premise_in_both_loops() -> None:
    def wide_declared(env: PandaHumanEnv) -> dict:  # wider than the human keeps free
        spheres, *rest = env.shield_constraints()
        wide = MovingSpheres(
            spheres.points, env.human_state, spheres.radii, free_cylinder=(0.0, 0.0, 0.7)
        )
        return {"constraints": [wide, *rest]}

    declared = _make(wide_declared, False)
    declared.reset(seed=0)
    assert declared.unwrapped._compiled_loop_shield() is declared.unwrapped.shield_loop
    infos = _run(wide_declared, "zero", 60, 5, **BUSY)
    assert any("human_in_cylinder" in info["premise_broken"] for info in infos)
    infos = _run({}, "zero", 60, 5, **BUSY)  # the default: the cylinder the human keeps free
    assert not any("human_in_cylinder" in info["premise_broken"] for info in infos)


def test_the_loop_runs_only_when_everything_in_it_is_compiled(tmp_path) -> None:
    def loop_of(env: gym.Env):
        env.reset(seed=0)
        return env.unwrapped._compiled_loop_shield()

    assert loop_of(_make(None, False)) is None  # unshielded: the compiled loop
    shielded = _make({}, False)
    assert loop_of(shielded) is shielded.unwrapped.shield_loop is not None
    assert loop_of(_make({"backend": "numpy"}, False)) is False
    ceiling = FunctionConstraint(below_ceiling, relative_degree=2, points=["ee"])
    assert loop_of(_make({"extra_constraints": [ceiling]}, False)) is False
    recording = tmp_path / "hand.csv"
    times = np.linspace(0.0, 2.0, 21)
    recording.write_text("".join(f"{t},1.5,{0.1 * t},0.5\n" for t in times))
    assert loop_of(_make({}, False, human_csv=str(recording))) is False  # ReplayHuman
    closed = _make({}, False)
    base = closed.unwrapped
    closed.close()
    assert base.shield_loop is None and loop_of(base) is None
