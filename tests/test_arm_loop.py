"""A shielded ``MujocoArm``'s compiled env step (``wrappers.arm_kernels``) is its Python loop.

Each scenario runs two copies of a foreign env in lockstep from the same seed and
actions: one as the shield chooses (every physics step of an env step in one compiled
call), one forced onto the Python loop (``physics_step`` per physics step with the same
compiled shield kernel). Observations and every info value except the measured solve
time must be bitwise equal, and the compiled loop must actually have run.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from arms import JOINTS, arm_env

from safe_invariance_env import InvarianceShield
from safe_invariance_env.constraints import (
    CircularMotion,
    HalfSpaces,
    JointPositionLimits,
    JointVelocityLimits,
    MovingSpheres,
    static_centers,
)
from safe_invariance_env.envs.pusher import make_shielded_pusher
from safe_invariance_env.robots import MujocoRobotModel

pytest.importorskip("numba")

TIMED = "solve_time_us"  # a measured time: the only info that may differ
Make = Callable[[], InvarianceShield]


def _arm(tmp_path: Path, spheres: Callable[[MujocoRobotModel], list], **settings) -> Make:
    def make() -> InvarianceShield:
        base = arm_env(tmp_path)
        model = MujocoRobotModel(base.model, joints=JOINTS)
        lower, upper = model.joint_limits()
        constraints = [
            *spheres(model),
            JointPositionLimits(lower + 0.05, upper - 0.05, JOINTS),
            JointVelocityLimits(np.full(3, 4.0), JOINTS),
            HalfSpaces(["tip"], [0.0, 0.0, -1.0], 0.0),
        ]
        return InvarianceShield(base, model=model, constraints=constraints, **settings)

    return make


def _static(model: MujocoRobotModel) -> list:  # on the circle the tip sweeps at reset
    return [MovingSpheres(["tip", "hand"], static_centers([0.45, 0.4, 0.1]), 0.1)]


def _circling(model: MujocoRobotModel) -> list:
    return [
        MovingSpheres(["tip"], CircularMotion([0.5, 0.35, 0.1], 0.05, 3.0), 0.1),
        MovingSpheres(["hand", "tip"], static_centers([[0.0, -0.35, 0.1]]), 0.1),
    ]


def _lockstep(make: Make, steps: int, seed: int, action: Callable) -> list[dict]:
    """Run both loops; assert every step equal; the compiled run's infos."""
    compiled, python = make(), make()
    python._target.shield_loop = None  # the Python loop, same shield
    assert compiled._loop is not None, "the compiled env step is not available here"
    for env in (compiled, python):
        env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    infos = []
    for _ in range(steps):
        a = action(rng)
        ours, theirs = compiled.step(a), python.step(a)
        assert compiled._loop.ran and not python._loop.ran
        np.testing.assert_array_equal(ours[0], theirs[0])
        assert ours[1:4] == theirs[1:4]
        assert ours[4].keys() == theirs[4].keys()
        for key in ours[4].keys() - {TIMED}:
            np.testing.assert_array_equal(
                np.asarray(ours[4][key]), np.asarray(theirs[4][key]), err_msg=key
            )
        np.testing.assert_array_equal(compiled.last_step.tau, python.last_step.tau)
        infos.append(ours[4])
    physics_steps = round(compiled.unwrapped.data.time / compiled.unwrapped.model.opt.timestep)
    for env in (compiled, python):  # every physics step timed once, on either path
        assert env.latency.samples == physics_steps
    return infos


def _random(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, 3)


def _towards_the_sphere(rng: np.random.Generator) -> np.ndarray:
    """Random, with the shoulder swinging the arm towards ``_static``'s sphere."""
    return np.clip(rng.uniform(-1.0, 1.0, 3) + np.array([0.6, 0.0, 0.0]), -1.0, 1.0)


def _corrected_joints(infos: list[dict]) -> set[int]:
    """The joints whose applied torque the shield changed in some env step."""
    changed = [np.flatnonzero(info["tau_applied"] != info["tau_nominal"]) for info in infos]
    return {int(joint) for joints in changed for joint in joints}


def test_the_arm_loop_is_the_python_loop_around_a_static_sphere(tmp_path) -> None:
    infos = _lockstep(_arm(tmp_path, _static), 80, 0, _towards_the_sphere)
    assert _corrected_joints(infos) == {0, 1, 2}  # every joint's correction was compared
    assert all(info["shield_backend"] == "compiled" for info in infos)
    assert min(info["min_distance"] for info in infos) < 0.02  # it came close
    assert sum(info["violations"] for info in infos) == 0


def test_the_arm_loop_is_the_python_loop_with_moving_spheres(tmp_path) -> None:
    infos = _lockstep(_arm(tmp_path, _circling), 80, 1, lambda rng: np.ones(3))
    assert _corrected_joints(infos) == {0, 1, 2}
    assert min(info["min_distance"] for info in infos) < 0.05  # it came close


def test_an_infeasible_step_leaves_the_arm_loop_and_rejoins_it(tmp_path) -> None:
    make = _arm(tmp_path, _static, torque_limits=[1.0] * 3)

    def fast() -> InvarianceShield:
        env = make()
        reset = env.env.reset

        def reset_fast(**kwargs):  # too fast to brake with 1 N·m before the rows
            result = reset(**kwargs)
            env.unwrapped.data.qvel[:] = [3.0, -3.0, 3.0]
            return result

        env.env.reset = reset_fast  # type: ignore[method-assign]
        return env

    with pytest.warns(RuntimeWarning, match="infeasible"):
        infos = _lockstep(fast, 30, 1, lambda rng: np.ones(3))
    infeasible = [info for info in infos if not info["feasible"]]
    assert infeasible and any(0 < info["infeasible_steps"] < 5 for info in infeasible)
    assert any(info["feasible"] for info in infos)  # back on the compiled path
    for info in infos:
        assert info["shield_backend"] == ("compiled" if info["feasible"] else "numpy")


def test_violations_the_shield_did_not_prevent_are_counted_alike(tmp_path) -> None:
    """A sphere around the arm's start: both loops count the same violating steps."""

    def around_the_start(model: MujocoRobotModel) -> list:
        return [MovingSpheres(["tip"], static_centers([0.65, 0.0, 0.1]), 0.08)]

    infos = _lockstep(_arm(tmp_path, around_the_start), 10, 0, _random)
    assert "initial_state" in infos[0]["premise_broken"]
    assert sum(info["violations"] for info in infos) > 0
    assert infos[0]["min_distance"] < 0.0


def test_pusher_runs_its_env_steps_in_the_arm_loop() -> None:
    infos = _lockstep(lambda: make_shielded_pusher()[0], 40, 2, _pusher_action)
    assert sum(info["shield_active"] > 0 for info in infos) > 5
    assert sum(info["violations"] for info in infos) == 0


def _pusher_action(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-2.0, 2.0, 7)


def test_an_attacker_aiming_at_the_moving_sphere_never_gets_in(tmp_path) -> None:
    """Full torque along Jᵀ(c − p) towards the circling sphere, through the compiled loop:
    no env step ends inside it with the shield (before any premise break), and the shield's
    telemetry counts no violating physics step; many env steps end inside without it."""
    import mujoco

    def attack(env, steps: int) -> tuple[int, int]:
        """(violating physics steps before a premise break, violating physics steps)."""
        base = env.unwrapped
        model, data = base.model, base.data
        tip = model.site("tip").id
        sphere = CircularMotion([0.5, 0.35, 0.1], 0.05, 3.0)
        jacobian = np.zeros((3, model.nv))
        now = mujoco.MjData(model)  # the state's own kinematics (data's lag a physics step)
        before_break = total = counted = 0
        broken = False
        for _ in range(steps):
            now.qpos[:] = data.qpos
            mujoco.mj_kinematics(model, now)
            mujoco.mj_comPos(model, now)
            mujoco.mj_jacSite(model, now, jacobian, None, tip)
            toward = sphere(float(data.time))[0][0] - now.site_xpos[tip]
            *_, info = env.step(np.sign(jacobian.T @ toward))
            now.qpos[:] = data.qpos
            mujoco.mj_kinematics(model, now)
            centre = sphere(float(data.time))[0][0]
            violating = bool(np.linalg.norm(now.site_xpos[tip] - centre) < 0.1)
            broken |= not info.get("premise_ok", True)
            total += violating
            before_break += violating and not broken
            counted += info.get("violations", 0)
        assert counted == 0 or not isinstance(env, InvarianceShield)
        return before_break, total

    shielded = _arm(tmp_path, _circling)()
    assert shielded._loop is not None
    shielded.reset(seed=0)
    before_break, total = attack(shielded, 200)
    assert shielded._loop.ran
    assert before_break == 0, (before_break, total)
    raw = arm_env(tmp_path)
    raw.reset(seed=0)
    assert attack(raw, 200)[1] > 20
