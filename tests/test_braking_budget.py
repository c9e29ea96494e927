"""The braking budget of the Panda's joints (docs/guarantee.md §5)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import safe_invariance_env  # noqa: F401  (registers the env)
from safe_invariance_env.errors import ConfigError
from safe_invariance_env.evaluation.braking_budget import braking_budget


def _budget(**options):
    base = gym.make("SafeInvariance/PandaHuman-v0").unwrapped
    limits = base.limits
    return braking_budget(
        base.model,
        limits.names,
        limits.position_lower + 0.02,
        limits.position_upper - 0.02,
        limits.velocity,
        limits.torque,
        **options,
    )


def test_the_shoulder_carries_the_arm_and_has_the_least_to_brake_with() -> None:
    """Joint 2 holds up to ~56 N·m of gravity, the wrists under 3 N·m; at full speed its
    braking budget is the smallest of all joints, at rest it brakes at γ = −4 everywhere."""
    full = _budget(samples=300)
    assert 50.0 < full.gravity[1] < 60.0 and (full.gravity[4:] < 3.5).all()
    assert int(np.argmin(full.available_min)) == 1
    at_rest = _budget(samples=300, speed_fraction=0.0)
    assert (at_rest.coriolis == 0.0).all()
    assert at_rest.failing == 0.0 and at_rest.available_min[1] > 4.0
    assert full.failing > at_rest.failing


def test_the_budget_is_the_torque_left_over_the_inertia_row_sums() -> None:
    """One sample, recomputed by hand with MuJoCo."""
    import mujoco

    base = gym.make("SafeInvariance/PandaHuman-v0").unwrapped
    limits = base.limits
    q = np.array([0.3, 1.2, -0.4, -1.0, 0.5, 1.8, 0.2])
    budget = braking_budget(
        base.model, limits.names, q, q, np.zeros(7), limits.torque, samples=1, speed_fraction=0.0
    )
    data = mujoco.MjData(base.model)
    data.qpos[:7] = q
    mujoco.mj_forward(base.model, data)
    full = np.zeros((base.model.nv, base.model.nv))
    mujoco.mj_fullM(base.model, data, full)
    inertia = full[:7, :7] + base.model.opt.timestep * np.diag(base.model.dof_damping[:7])
    expected = (limits.torque - np.abs(data.qfrc_bias[:7])) / np.abs(inertia).sum(axis=1)
    np.testing.assert_allclose(budget.available_min, expected, rtol=1e-12)


@pytest.mark.parametrize(
    ("options", "match"),
    [({"samples": 0}, "samples"), ({"speed_fraction": 1.5}, "speed_fraction"),
     ({"deceleration": -4.0}, "deceleration")],
)  # fmt: skip
def test_braking_budget_input_errors(options, match) -> None:
    with pytest.raises(ConfigError, match=match):
        _budget(**options)
