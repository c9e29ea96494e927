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


def test_aiming_at_the_sphere_on_pusher_v5() -> None:
    """The same attack on an env we did not write: full action toward the circling sphere."""
    import mujoco

    from safe_invariance_env.envs.pusher import (
        PUSHER_ARM_JOINTS,
        make_shielded_pusher,
        pusher_sphere,
        sphere_clearance,
    )

    radius = 0.12

    def attack(env: gym.Env, sphere, steps: int) -> tuple[int, int]:
        """(steps inside the true sphere before any premise break, steps inside in all)."""
        base = env.unwrapped
        model, data = base.model, base.data
        tip = model.body("tips_arm").id
        dofs = [model.joint(name).dofadr[0] for name in PUSHER_ARM_JOINTS]
        jacobian = np.zeros((3, model.nv))
        inside_before_break = inside = 0
        broken = False
        for _ in range(steps):
            mujoco.mj_jacBody(model, data, jacobian, None, tip)
            toward = sphere(float(data.time))[0][0] - data.xpos[tip]
            action = np.zeros(model.nu)
            action[: len(dofs)] = np.sign(jacobian[:, dofs].T @ toward)
            *_, info = env.step(action)
            broken |= not info.get("premise_ok", True)
            hit = sphere_clearance(env, sphere, radius) < 0
            inside += hit
            inside_before_break += hit and not broken
        return inside_before_break, inside

    shielded, sphere = make_shielded_pusher(radius, seed=0)
    assert attack(shielded, sphere, 200)[0] == 0
    raw = gym.make("Pusher-v5")
    raw.reset(seed=0)
    assert attack(raw, pusher_sphere(raw), 200)[1] > 0
