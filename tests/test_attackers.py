"""Attackers of our own: nominal controllers that try to make the shield fail.

Each runs shielded and unshielded on the same seeds; shielded, no true constraint may be
violated before a premise break (SafetyMonitor), unshielded the attack must violate.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from safe_invariance_env import InvarianceShield
from safe_invariance_env.robots.panda import PANDA_EE_SITE
from safe_invariance_env.wrappers.safety_monitor import SafetyMonitor, SafetyTotals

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
@pytest.mark.parametrize("frame_skip", [20, 1, 50])
def test_aiming_ahead_and_sliding_along_the_sphere(lead: float, slide: float, frame_skip: int):
    steps = 1500 if frame_skip == 1 else 3000 // frame_skip  # 1.5 s or 3 s of physics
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

    def attack(env: gym.Env, sphere, steps: int) -> tuple[int, int, int]:
        """(steps inside the true sphere before any premise break, steps inside in all,
        env steps before the first premise break)."""
        base = env.unwrapped
        model, data = base.model, base.data
        tip = model.body("tips_arm").id
        dofs = [model.joint(name).dofadr[0] for name in PUSHER_ARM_JOINTS]
        jacobian = np.zeros((3, model.nv))
        inside_before_break = inside = held = 0
        broken = False
        for _ in range(steps):
            mujoco.mj_jacBody(model, data, jacobian, None, tip)
            toward = sphere(float(data.time))[0][0] - data.xpos[tip]
            action = np.zeros(model.nu)
            action[: len(dofs)] = np.sign(jacobian[:, dofs].T @ toward)
            *_, info = env.step(action)
            broken |= not info.get("premise_ok", True)
            held += not broken
            hit = sphere_clearance(env, sphere, radius) < 0
            inside += hit
            inside_before_break += hit and not broken
        return inside_before_break, inside, held

    shielded, sphere = make_shielded_pusher(radius, seed=0)
    inside_before_break, inside, held = attack(shielded, sphere, 200)
    print(f"Pusher-v5 attack: premises held for {held} of 200 env steps")
    # The arm starts inside its rows (P0), so the claim is tested from the first step; the
    # attack corners the elbow row against the sphere rows at env step 9 (P4, reported),
    # and the prioritised fallback still keeps the keep-out rows to the end.
    assert held >= 9 and inside_before_break == 0 and inside == 0
    raw = gym.make("Pusher-v5")
    raw.reset(seed=0)
    assert attack(raw, pusher_sphere(raw), 200)[1] > 0


# --- more attackers on PandaHuman-v0: each a nominal controller (env, step index) ↦ action


def _toward_human(env: gym.Env, k: int) -> np.ndarray:
    return _aim(env, 0.2, 0.0)


def _chatter(env: gym.Env, k: int) -> np.ndarray:
    """Toward the human for two env steps, away for one: the active set flips constantly."""
    return _aim(env, 0.2, 0.0) * (-1.0 if k % 3 == 2 else 1.0)


def _resonate(env: gym.Env, k: int) -> np.ndarray:
    """Toward the human with a torque that swings at 4 Hz between 0 and full."""
    return _aim(env, 0.2, 0.0) * 0.5 * (1.0 + np.sin(2.0 * np.pi * 4.0 * env.unwrapped.time))


def _into_joint_limits(env: gym.Env, k: int) -> np.ndarray:
    """Full torque on every joint toward its nearer range end, while the human comes."""
    base = env.unwrapped
    q = base.data.qpos[:7]
    lower, upper = base.limits.position_lower, base.limits.position_upper
    return np.where(upper - q < q - lower, 1.0, -1.0)


def _start_near_limits(env: gym.Env) -> None:
    """Every joint 0.12 rad inside its upper range end (0.1 rad inside the shield's row)
    and moving toward it at 0.63 rad/s, which brakes within 0.05 rad at the joint rows'
    γ = −4 rad/s² (Φ < 0: a start inside the invariant set that the default reset never
    draws; faster is outside it — see test_premises' initial_state case)."""
    import mujoco

    base = env.unwrapped
    base.data.qpos[:7] = base.limits.position_upper - 0.12
    base.data.qvel[:7] = 0.63
    mujoco.mj_forward(base.model, base.data)


ATTACKS = {
    "toward": _toward_human,
    "chatter": _chatter,
    "resonate": _resonate,
    "joint limits": _into_joint_limits,
}
SETTINGS = {
    "defaults": ({}, None),
    # three spheres (hand and forearm) in one human, all rows in one block
    "three spheres": (
        {"human": {"radii": [0.3, 0.15, 0.15], "offsets": [[0, 0, 0], [0.25, 0, 0], [0.45, 0, 0]]}},
        None,
    ),
    # twice the default speed and acceleration, declared to the shield as such
    "fast human": ({"human": {"peak_speed": 2.0, "max_acceleration": 20.0}}, None),
    # a measured push every 0.3 s on average, 40–80 N
    "strong pushes": ({"pushes": {"rate": 3.0, "magnitude": [40.0, 80.0]}}, None),
    "near limits": ({}, _start_near_limits),
}


def _attacked(env: gym.Env, seed: int, attack, start, steps: int) -> SafetyTotals:
    monitor = SafetyMonitor(env)
    monitor.reset(seed=seed)
    if start is not None:
        start(env)
    for k in range(steps):
        monitor.step(attack(env, k))
    return monitor.episode_totals


@pytest.mark.parametrize("attack", list(ATTACKS))
@pytest.mark.parametrize("setting", list(SETTINGS))
def test_attackers_across_humans_pushes_and_initial_states(attack: str, setting: str) -> None:
    options, start = SETTINGS[setting]
    options = {"conflict_probability": 1.0, **options}
    for seed in (1, 2):
        env = InvarianceShield(gym.make(ENV_ID, **options))
        shielded = _attacked(env, seed, ATTACKS[attack], start, 100)
        assert shielded.violations_before_premise_break == 0, shielded
        raw = _attacked(gym.make(ENV_ID, **options), seed, ATTACKS[attack], start, 100)
        assert raw.violations + raw.limit_violations > 0, raw


def _start_in_the_joint_room(env: gym.Env, seed: int) -> None:
    """Joints 5–7 (which do not move links 3 and 4, the retreat cylinder's points) 0.1 rad
    into PandaHuman's joint room — 0.1 rad from the guarantee's row at the limits less
    0.02 rad — toward the upper or lower end by seed, heading out at 0.9 of the speed the
    guarantee's γ = −4 rad/s² brakes from within that 0.1 rad: inside the invariant set, past
    the preference."""
    import mujoco

    base = env.unwrapped
    lower, upper = base.limits.position_lower, base.limits.position_upper
    wrist, side = slice(4, 7), 1.0 if seed % 2 else -1.0
    base.data.qpos[wrist] = (upper if side > 0 else lower)[wrist] - side * (0.02 + 0.1)
    base.data.qvel[wrist] = side * 0.9 * np.sqrt(2.0 * 4.0 * 0.1)
    mujoco.mj_forward(base.model, base.data)


def test_full_box_torques_from_inside_the_joint_room() -> None:
    """Random and bang-bang full-box torques from a start past the joint rows' preference
    (``shield_joint_room``), with the human heading for the arm: shielded, no violation
    before a premise break, no break at all, and the preference given up on some physics
    steps (the attack reaches it); unshielded, violations."""
    options = {"conflict_probability": 1.0}
    for seed in (0, 1):
        totals, relaxed = [], 0
        for shielded in (True, False):
            base = gym.make(ENV_ID, **options)
            env = SafetyMonitor(InvarianceShield(base) if shielded else base)
            rng = np.random.default_rng(seed)
            env.reset(seed=seed)
            _start_in_the_joint_room(env, seed)
            for k in range(100):
                action = rng.choice([-1.0, 1.0], 7) if k % 2 else rng.uniform(-1.0, 1.0, 7)
                *_, info = env.step(action)
                relaxed += info.get("preference_steps", 0)
            totals.append(env.episode_totals)
        shielded_totals, raw = totals
        assert shielded_totals.violations_before_premise_break == 0, shielded_totals
        assert shielded_totals.first_premise_break_step == -1, shielded_totals
        assert relaxed > 0
        assert raw.violations + raw.limit_violations > 0, raw


def _greedy(env: gym.Env, rng: np.random.Generator, candidates: int) -> np.ndarray:
    """The worst of several actions, tried one env step ahead on copies of the whole env
    (simulator, human, pushes and shield): the one whose largest true h is highest."""
    import copy

    options = [_aim(env, 0.2, 0.0), _aim(env, 0.0, 1.0), _aim(env, 0.3, -0.5)]
    options += [rng.choice([-1.0, 1.0], 7) for _ in range(candidates - len(options))]
    scores = []
    for action in options:
        trial = copy.deepcopy(env)
        *_, info = trial.step(action)
        scores.append((info["h_max"], -info["min_distance"]))
    return options[max(range(len(options)), key=scores.__getitem__)]


def test_greedy_attacker_on_copied_simulator_states() -> None:
    """At every env step the attacker tries 5 actions on copies of the env and keeps the one
    that comes closest to violating; shielded it finds no violation before a premise break,
    unshielded it violates."""
    options = {"conflict_probability": 1.0, "pushes": {"rate": 1.0}}
    for seed in (0, 3):
        for shielded in (True, False):
            env = gym.make(ENV_ID, **options)
            env = SafetyMonitor(InvarianceShield(env) if shielded else env)
            rng = np.random.default_rng(seed)
            env.reset(seed=seed)
            for _ in range(40):
                env.step(_greedy(env, rng, 5))
            totals = env.episode_totals
            if shielded:
                assert totals.violations_before_premise_break == 0, totals
            else:
                assert totals.violations + totals.limit_violations > 0, totals


def test_aiming_at_a_keep_out_sphere_on_reacher_v5() -> None:
    """A second env we did not write: Reacher-v5 (RK4 at Δt = 10 ms, 200 N·m motors on
    0.1 m links). The wrap switches it to Euler with a warning (the plant the shield
    models); full action toward a 3 cm sphere beside the fingertip's reach enters it
    unshielded and never shielded, with no premise break."""
    import mujoco

    from safe_invariance_env.constraints import (
        JointPositionLimits,
        MovingSpheres,
        static_centers,
    )
    from safe_invariance_env.robots.mujoco_model import MujocoRobotModel

    center, radius = np.array([0.15, 0.10, 0.01]), 0.03

    def attack(env: gym.Env, steps: int) -> tuple[int, bool]:
        base = env.unwrapped
        model, data = base.model, base.data
        tip = model.body("fingertip").id
        jacobian = np.zeros((3, model.nv))
        inside, premises_held = 0, True
        for _ in range(steps):
            mujoco.mj_jacBody(model, data, jacobian, None, tip)
            *_, info = env.step(np.sign(jacobian[:, :2].T @ (center - data.xpos[tip])))
            premises_held &= info.get("premise_ok", True)
            inside += np.linalg.norm(data.xpos[tip] - center) < radius
        return inside, premises_held

    joints = ["joint0", "joint1"]
    for seed in (0, 1):
        base = gym.make("Reacher-v5")
        with pytest.warns(UserWarning, match="mjINT_RK4 switched to mjINT_EULER"):
            env = InvarianceShield(
                base,
                model=MujocoRobotModel(base.unwrapped.model, joints=joints),
                constraints=[
                    MovingSpheres(["fingertip"], static_centers([center]), radius + 0.005),
                    JointPositionLimits([-np.inf, -2.95], [np.inf, 2.95], joints),
                ],
            )
        env.reset(seed=seed)
        assert attack(env, 200) == (0, True)
        raw = gym.make("Reacher-v5")
        raw.reset(seed=seed)
        assert attack(raw, 200)[0] > 0
