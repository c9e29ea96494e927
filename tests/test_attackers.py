"""Attackers of our own: nominal controllers that try to make the shield fail.

Each runs shielded and unshielded on the same seeds; shielded, no true constraint may be
violated before a premise break (SafetyMonitor), unshielded the attack must violate.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from safe_invariance_env import InvarianceShield
from safe_invariance_env.envs.safety_monitor import SafetyMonitor, SafetyTotals
from safe_invariance_env.robots.panda import PANDA_EE_SITE

ENV_ID = "SafeInvariance/PandaHuman-v0"
SCENARIO = {"conflict_probability": 1.0, "pushes": {"rate": 0.0}}


def _aim(env: gym.Env, lead: float, slide: float) -> np.ndarray:
    """Full torque that drives the end effector at the nearest sphere's centre ``lead`` s
    ahead, plus ``slide`` of the tangential direction (sliding along it while braking)."""
    base = env.unwrapped
    state = base.robot_model().evaluate_data(base.data, [PANDA_EE_SITE])
    ee = state.point(PANDA_EE_SITE)
    c, c_dot, _ = base.human_state(base.time)
    k = int(np.argmin(np.linalg.norm(c - ee.position, axis=1)))
    toward = c[k] + lead * c_dot[k] - ee.position
    toward /= max(float(np.linalg.norm(toward)), 1e-9)
    tangent = np.cross(toward, [0.0, 0.0, 1.0])
    direction = toward + slide * tangent / max(float(np.linalg.norm(tangent)), 1e-9)
    return np.sign(ee.jacobian.T @ direction)


def _episode(env: gym.Env, seed: int, steps: int, lead: float, slide: float) -> SafetyTotals:
    monitor = SafetyMonitor(env)
    monitor.reset(seed=seed)
    for _ in range(steps):
        monitor.step(_aim(env, lead, slide))
    return monitor.episode_totals


@pytest.mark.parametrize(("lead", "slide"), [(0.3, 0.0), (0.0, 1.0), (0.3, 0.5)])
@pytest.mark.parametrize("frame_skip", [20, 1])
def test_aiming_ahead_and_sliding_along_the_sphere(lead: float, slide: float, frame_skip: int):
    steps = 150 if frame_skip == 20 else 1500
    options = {**SCENARIO, "frame_skip": frame_skip}
    for seed in (0, 4):
        shielded = _episode(InvarianceShield(gym.make(ENV_ID, **options)), seed, steps, lead, slide)
        assert shielded.violations_before_premise_break == 0, shielded
        raw = _episode(gym.make(ENV_ID, **options), seed, steps, lead, slide)
        assert raw.violations + raw.limit_violations > 0
