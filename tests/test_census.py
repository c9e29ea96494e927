"""The infeasibility census and the shield's ``on_infeasible`` observer."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from safe_invariance_env import InvarianceShield
from safe_invariance_env.cli.census import main as census_main
from safe_invariance_env.cli.census import scenario_with
from safe_invariance_env.core.solvers import irreducible_infeasible_rows
from safe_invariance_env.core.torque_problem import assemble_unchecked
from safe_invariance_env.errors import ConfigError, InvalidTypeError
from safe_invariance_env.evaluation.census import (
    CENSUS_SCENARIOS,
    cause_of,
    census_markdown,
    kind_of,
    run_census,
)

ENV_ID = "SafeInvariance/PandaHuman-v0"
#: A human faster than the arm can evade (as in tests/test_shield.py): infeasible steps.
TOO_FAST = {
    "conflict_probability": 1.0,
    "human": {"peak_speed": 15.0, "max_acceleration": 1000.0, "pause": [0.0, 0.1]},
}


def _observed(loop: str) -> list[tuple[float, np.ndarray, tuple[int, ...]]]:
    """(t, τ, rows given up) of every infeasible physics step seen by ``on_infeasible``."""
    seen = []
    env = InvarianceShield(
        gym.make(ENV_ID, **TOO_FAST),
        on_infeasible=lambda t, step, tau_external: seen.append(
            (t, step.tau.copy(), tuple(step.control.solution.unmet_rows.tolist()))
        ),
    )
    if loop == "python":
        env.unwrapped.shield_loop = None
    else:
        assert env.unwrapped.shield_loop is not None
    env.reset(seed=0)
    for _ in range(60):
        _, _, _, _, info = env.step(np.zeros(7))
        assert len(seen) >= info["infeasible_steps"]
    env.close()
    return seen


def test_on_infeasible_sees_the_same_steps_on_both_physics_loops() -> None:
    compiled, python = _observed("compiled"), _observed("python")
    assert len(compiled) > 5
    assert [t for t, _, _ in compiled] == [t for t, _, _ in python]
    for (_, tau_c, given_c), (_, tau_p, given_p) in zip(compiled, python, strict=True):
        np.testing.assert_array_equal(tau_c, tau_p)
        assert given_c == given_p


def test_on_infeasible_must_be_callable() -> None:
    with pytest.raises(InvalidTypeError, match="on_infeasible"):
        InvarianceShield(gym.make(ENV_ID), on_infeasible="print")


def test_the_census_names_an_irreducible_conflict() -> None:
    """The too-fast human: the census names the irreducible infeasible subset of the first
    infeasible step's problem as recorded by ``on_infeasible`` (irreducibility itself is
    tests/test_solvers.py's), and the human's sphere is among the conflicting rows."""
    problems = []

    def keep(t, step, tau_external) -> None:
        rows, control = step.rows, step.control
        limits = env.shield.controller
        problems.append(
            assemble_unchecked(
                rows.a, rows.b, control.z_max, step.tau_nominal, limits.tau_min, limits.tau_max
            )
        )

    env = InvarianceShield(gym.make(ENV_ID, **TOO_FAST), on_infeasible=keep)
    env.reset(seed=0)
    for _ in range(40):
        env.step(np.zeros(7))
    env.close()
    assert problems
    conflict = irreducible_infeasible_rows(problems[0])
    assert conflict.size > 0
    report = run_census(TOO_FAST, 1, episode_env_steps=40, controllers=["zero"], progress=False)
    assert report["infeasible_episodes"] == {"zero": 1}
    (case,) = report["cases"]
    labels = env.shield.constraints.labels
    assert case["conflicting"] == tuple(labels[i] for i in conflict)
    assert any(label.startswith("sphere") for label in case["conflicting"])
    assert case["cause"].startswith("keep_out")
    assert case["human_speed"] > 1.0
    # A 15 m/s human asks for more than the box, not for contradicting accelerations.
    assert case["kind"] == "torque"
    assert 1.0 < case["torque_needed"] < np.inf
    assert report["kinds"] == {"torque": 1}
    assert 0.0 < case["gravity_load"] < 1.0  # the Panda holds itself against gravity
    # After the break: the prioritised fallback keeps the human out (tests/test_shield.py)
    # and gives up joint rows instead, which the census counts, with the joints' speed.
    assert case["human_steps_after"] == 0
    assert case["limit_steps_after"] > 0
    assert case["speed_ratio_after"] > 1.0  # evading a 15 m/s human takes over-speed
    assert "After the first infeasible step:" in census_markdown(report)


def test_causes_name_the_levels_of_the_conflicting_rows() -> None:
    assert cause_of(["speed", "keep_out", "joint_position"], 0.0) == (
        "keep_out + joint_position + speed"
    )
    assert cause_of(["joint_position"], 12.5) == "joint_position, push"
    assert cause_of([], 0.0) == "check unsettled"


def test_kinds_tell_a_torque_shortfall_from_a_kinematic_conflict() -> None:
    assert kind_of(1.3, True) == "torque"
    assert kind_of(np.inf, True) == "kinematic"
    assert kind_of(0.4, False) == "unsettled"


def test_census_input_errors() -> None:
    with pytest.raises(ConfigError, match="seeds"):
        run_census({}, 0)
    with pytest.raises(ConfigError, match="controllers"):
        run_census({}, 1, controllers=["nobody"], progress=False)
    assert census_main(["--seeds", "1", "--controllers", "nobody", "--quiet"]) == 2
    for bad in ("no_such_option=1", "shield_joint_room=-1", "shield_joint_room", "pushes.x=1"):
        assert census_main(["--seeds", "1", "--quiet", "--set", bad]) == 2, bad


def test_census_options_override_the_scenario() -> None:
    scenario = scenario_with("study", ["shield_joint_room=0.3", "pushes.magnitude=[5, 10]"])
    assert scenario == {
        **CENSUS_SCENARIOS["study"],
        "shield_joint_room": 0.3,
        "pushes": {**CENSUS_SCENARIOS["study"]["pushes"], "magnitude": [5, 10]},
    }
    assert scenario_with("default", []) == CENSUS_SCENARIOS["default"]
    with pytest.raises(ConfigError, match="no_such_option"):
        scenario_with("default", ["no_such_option=1"])
