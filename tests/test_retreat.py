"""The retreat cylinder: PandaHuman-v0's upper arm stays where the human cannot come.

The human's spheres keep the vertical cylinder of radius ``keep_out_radius`` around the
base axis free; the shield keeps links 3 and 4 inside it (shrunk by the margin) instead of
giving them sphere rows, which they could not keep: they are slower than the human in
most directions (docs/guarantee.md §5).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import safe_invariance_env  # noqa: F401  (registers the env)
from safe_invariance_env.constraints import InsideCylinder, JointVelocityLimits, MovingSpheres
from safe_invariance_env.core import InvalidInputError
from safe_invariance_env.envs.human import HumanConfig, MinimumJerkHuman
from safe_invariance_env.evaluation.census import CENSUS_SCENARIOS, run_census

ENV_ID = "SafeInvariance/PandaHuman-v0"
#: The census episodes below were recorded on v0 (pushes of 10–40 N), which they replay.
V0 = ENV_ID


def test_a_point_inside_the_free_cylinder_is_clear_of_every_sphere_that_keeps_it_free() -> None:
    """‖p − c‖ − r ≥ ‖S(c − a)‖ − ‖S(p − a)‖ − r ≥ (R + m + r) − R − r = m: the bound the
    retreat rows rest on, on random spheres and points."""
    rng = np.random.default_rng(0)
    radius, margin = 0.249, 0.001
    for _ in range(2000):
        r = rng.uniform(0.05, 0.6)
        angle, height = rng.uniform(0, 2 * np.pi), rng.uniform(-1, 2)
        reach = radius + margin + r + rng.exponential(0.05)  # the premise, just kept
        center = np.array([reach * np.cos(angle), reach * np.sin(angle), height])
        rho, phi = radius * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
        point = np.array([rho * np.cos(phi), rho * np.sin(phi), rng.uniform(-1, 2)])
        assert np.linalg.norm(point - center) - r >= margin - 1e-12


def test_the_human_keeps_the_cylinder_free_along_its_segments() -> None:
    """MinimumJerkHuman's construction (its every centre ≥ keep_out_radius + radius from the
    axis), checked on the motion itself, with two spheres at an offset."""
    config = HumanConfig(radii=(0.3, 0.1), offsets=((0.0, 0.0, 0.0), (0.15, 0.0, 0.1)))
    for seed in range(5):
        human = MinimumJerkHuman(config, np.random.default_rng(seed))
        for t in np.arange(0.0, 20.0, 0.005):
            c = human(t)[0]
            assert (np.hypot(c[:, 0], c[:, 1]) >= 0.25 + np.array([0.3, 0.1]) - 1e-9).all()


def test_the_shield_keeps_links_3_and_4_in_the_cylinder_instead_of_outside_the_spheres() -> None:
    env = gym.make(ENV_ID).unwrapped
    spheres, cylinder = env.shield_constraints()[:2]
    assert isinstance(spheres, MovingSpheres) and isinstance(cylinder, InsideCylinder)
    assert spheres.points == ("link5", "link6", "link7", "hand", "ee")
    assert cylinder.points == ("link3", "link4") and cylinder.priority == "keep_out"
    assert cylinder.radius == pytest.approx(0.249)
    np.testing.assert_allclose(spheres.free_cylinder, [0.0, 0.0, 0.249])
    every = gym.make(ENV_ID, retreat_points=[]).unwrapped.shield_constraints()
    assert every[0].points == env.config.protected_points and every[0].free_cylinder is None
    assert not any(isinstance(c, InsideCylinder) for c in every)
    with pytest.raises(InvalidInputError, match=r"keep_out_radius − margin must be > 0 m"):
        env.shield_constraints(margin=0.3)
    with pytest.raises(InvalidInputError, match=r"free_cylinder: expected \(x, y, R\)"):
        MovingSpheres(["ee"], env.human_state, [0.4], free_cylinder=(0.0, 0.0, -1.0))


#: The recorded corners below were found with the joint rows at the limits, before
#: ``shield_joint_room``; each test keeps that design to show what its own change did.
AS_RECORDED = {"shield_joint_room": 0.0}


#: Default-scenario census episodes (seeds 0-199, 2026-12-20) whose first infeasible step
#: had a sphere row of link 3 or 4 in its conflict, before the retreat cylinder (and with
#: the speed rows at the full limits, as then): the controller, the seed, and the time of
#: that step (s).
UPPER_ARM_CORNERS = [
    ("unstable", 123, 5.348),  # kinematic: link 3 pinned at the joint 1/2 stops
    ("zero", 60, 8.236),  # torque: links 3 and 4 with joint 3's limit
]


@pytest.mark.parametrize(("controller", "seed", "time"), UPPER_ARM_CORNERS)
def test_recorded_upper_arm_corners_stay_feasible_with_the_retreat_cylinder(
    controller: str, seed: int, time: float
) -> None:
    steps = int(np.ceil(time / 0.02)) + 25
    scenario = CENSUS_SCENARIOS["default"]

    def census(**options) -> dict:
        return run_census(
            {**scenario, "shield_speed_fraction": 1.0, **AS_RECORDED, **options}, 1, steps,
            controllers=[controller], progress=False, first_seed=seed, env_id=V0,
        )  # fmt: skip

    before = census(retreat_points=[])
    assert before["infeasible_episodes"][controller] == 1
    conflict = before["cases"][0]["conflicting"]
    assert any(row in conflict for row in ("sphere[0]@link3", "sphere[0]@link4")), conflict
    after = census()
    assert after["infeasible_episodes"][controller] == 0, after["cases"]


#: Default-scenario census episodes (seeds 0-199, 2026-12-20) whose first infeasible step
#: was the cylinder's own corner (its row with joint speed rows, no sphere) with the speed
#: rows at the full limits and γ = −1 m/s²: joint 2 short of torque for gravity (37–47 N·m),
#: Coriolis torque (15–30 N·m) and braking (13–18 N·m), with a push in the unstable cases.
CYLINDER_CORNERS = [
    ("random", 59, 1.062),
    ("random", 152, 1.140),
    ("unstable", 75, 0.670),
    ("unstable", 160, 0.906),
]


@pytest.mark.parametrize(("controller", "seed", "time"), CYLINDER_CORNERS)
def test_recorded_cylinder_corners_stay_feasible_within_the_torque_budget(
    controller: str, seed: int, time: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The default speed rows (0.8 of the limits: Coriolis torque × 0.64) and γ = −0.5 m/s²
    (half the braking) leave joint 2 the torque these corners lacked."""
    import safe_invariance_env.envs.panda_constraints as panda_constraints

    steps = int(np.ceil(time / 0.02)) + 25

    def infeasible(**options) -> int:
        report = run_census(
            {**CENSUS_SCENARIOS["default"], **AS_RECORDED, **options}, 1, steps,
            controllers=[controller], progress=False, first_seed=seed, env_id=V0,
        )  # fmt: skip
        return report["infeasible_episodes"][controller]

    with monkeypatch.context() as patch:
        patch.setattr(panda_constraints, "RETREAT_GAMMA", -1.0)
        assert infeasible(shield_speed_fraction=1.0) == 1
    assert infeasible() == 0


#: Default-scenario episodes (controller, seed, time of the first infeasible step in s) that
#: were infeasible with the speed rows at 0.8 of the limits as guarantee rows: the fallback
#: gave up only speed rows, and the joints then stayed below 0.84 of their true limits.
SPEED_PREFERENCE_CORNERS = [("zero", 143, 5.949)]


@pytest.mark.parametrize(("controller", "seed", "time"), SPEED_PREFERENCE_CORNERS)
def test_speed_rows_inside_the_limits_give_way_as_a_preference(
    controller: str, seed: int, time: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The speed rows at 0.8 of the limits are a preference inside the true limits: where
    keeping them leaves no torque for the human's and the joints' rows, they are relaxed to
    the limits, the step is feasible, and the true limits and the spheres still hold. With
    the rows at 0.8 as their own guarantee, the same episode has an infeasible step."""
    import safe_invariance_env.envs.panda_human as panda_human

    steps = int(np.ceil(time / 0.02)) + 25

    def census() -> dict:
        return run_census(
            {**CENSUS_SCENARIOS["default"], **AS_RECORDED}, 1, steps, controllers=[controller],
            progress=False, first_seed=seed, env_id=V0,
        )  # fmt: skip

    report = census()
    assert report["infeasible_episodes"][controller] == 0
    assert report["preference_episodes"][controller] == 1
    assert report["preference_violations"] == 0
    assert report["preference_speed_ratio"] <= 1.0

    design = panda_human.PandaHumanEnv.shield_constraints

    def preference_as_guarantee(self, *args, **kwargs) -> list:
        limits = self.limits
        at_the_preference = JointVelocityLimits(0.8 * limits.velocity - 0.01, limits.names)
        return [
            at_the_preference if isinstance(c, JointVelocityLimits) else c
            for c in design(self, *args, **kwargs)
        ]

    with monkeypatch.context() as patch:
        patch.setattr(panda_human.PandaHumanEnv, "shield_constraints", preference_as_guarantee)
        assert census()["infeasible_episodes"][controller] == 1


#: Default-scenario census episodes (seeds 0-199, 2026-12-23, the speed preference in) whose
#: first infeasible step had a human sphere at link 6 or 7 against joint position rows at
#: their limits, with the joint rows at the limits (no ``shield_joint_room``): the
#: controller, the seed and the time of that step (s). unstable/103 is kinematic (no torque
#: of any size meets the rows) and then spent 346 physics steps inside the sphere.
SPHERE_CORNERS = [("unstable", 103, 6.624), ("adversarial", 94, 3.393)]


@pytest.mark.parametrize(("controller", "seed", "time"), SPHERE_CORNERS)
def test_joint_rows_inside_the_limits_leave_the_arm_room_to_evade(
    controller: str, seed: int, time: float
) -> None:
    """With the joint rows at ``shield_joint_room`` inside the limits as a preference, a
    human sphere that pins the arm against them gets the room up to the limits: the
    episode has no infeasible step. With the rows at the limits it has one, whose
    conflict is a sphere row with joint position rows."""
    steps = int(np.ceil(time / 0.02)) + 25

    def census(room: float) -> dict:
        return run_census(
            {**CENSUS_SCENARIOS["default"], "shield_joint_room": room}, 1, steps,
            controllers=[controller], progress=False, first_seed=seed, env_id=V0,
        )  # fmt: skip

    before = census(0.0)
    assert before["infeasible_episodes"][controller] == 1
    conflict = before["cases"][0]["conflicting"]
    assert any(row.startswith("sphere") for row in conflict), conflict
    assert sum(row.startswith(("q_max", "q_min")) for row in conflict) >= 2, conflict
    after = census(0.2)
    assert after["infeasible_episodes"][controller] == 0, after["cases"]
    assert after["preference_violations"] == 0
