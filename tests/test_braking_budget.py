"""The braking budget of the Panda's joints (docs/guarantee.md §5)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import safe_invariance_env  # noqa: F401  (registers the env)
from safe_invariance_env.errors import ConfigError
from safe_invariance_env.evaluation.braking_budget import (
    braking_budget,
    cylinder_edge_budget,
    evasion_speeds,
)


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


def test_a_push_takes_its_worst_direction_torque_from_every_joint() -> None:
    """A 20 N push on the hand, one sample at rest, recomputed by hand: each joint loses
    F ‖J_hand[:, j]‖, and the need at per-joint decelerations is Σ_l |M̃_jl| g_l + |g_j| +
    that, over τ_max,j."""
    import mujoco

    base = gym.make("SafeInvariance/PandaHuman-v0").unwrapped
    limits, model = base.limits, base.model
    q = np.array([0.3, 1.2, -0.4, -1.0, 0.5, 1.8, 0.2])
    decelerations = np.array([2.0, 1.5, 2.0, 2.0, 4.0, 4.0, 4.0])
    options = {"samples": 1, "speed_fraction": 0.0, "deceleration": decelerations}
    args = (model, limits.names, q, q, np.zeros(7), limits.torque)
    pushed = braking_budget(*args, push_bound=20.0, push_bodies=("hand",), **options)
    data = mujoco.MjData(model)
    data.qpos[:7] = q
    mujoco.mj_forward(model, data)
    jacobian = np.zeros((3, model.nv))
    mujoco.mj_jacBody(model, data, jacobian, None, model.body("hand").id)
    lever = np.linalg.norm(jacobian[:, :7], axis=0)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    inertia = np.abs(full[:7, :7] + model.opt.timestep * np.diag(model.dof_damping[:7]))
    held = np.abs(data.qfrc_bias[:7]) + 20.0 * lever
    np.testing.assert_allclose(pushed.push, 20.0 * lever, rtol=1e-12)
    np.testing.assert_allclose(
        pushed.available_min, (limits.torque - held) / inertia.sum(axis=1), rtol=1e-12
    )
    np.testing.assert_allclose(
        pushed.need_max, (inertia @ decelerations + held) / limits.torque, rtol=1e-12
    )
    unpushed = braking_budget(*args, **options)
    assert (unpushed.push == 0.0).all() and (unpushed.need_max < pushed.need_max).all()


@pytest.mark.parametrize(
    ("options", "match"),
    [({"samples": 0}, "samples"), ({"speed_fraction": 1.5}, "speed_fraction"),
     ({"deceleration": -4.0}, "deceleration"), ({"deceleration": [4.0, 0.0]}, "7 .one per joint"),
     ({"deceleration": [4.0] * 6 + [0.0]}, "deceleration"),
     ({"push_bound": -1.0}, "push_bound"), ({"push_bound": 10.0}, "push_bodies"),
     ({"push_bound": 10.0, "push_bodies": ("hnad",)}, "hnad")],
)  # fmt: skip
def test_braking_budget_input_errors(options, match) -> None:
    with pytest.raises(ConfigError, match=match):
        _budget(**options)


def _evasion(**options):
    base = gym.make("SafeInvariance/PandaHuman-v0").unwrapped
    limits = base.limits
    arguments = {"samples": 40, "directions": 500, **options}
    speed_limits = arguments.pop("speed_limits", limits.velocity)
    return evasion_speeds(
        base.model,
        limits.names,
        limits.position_lower + 0.02,
        limits.position_upper - 0.02,
        speed_limits,
        ("link3", "ee"),
        **arguments,
    )


def test_link3_cannot_outrun_a_walking_human_and_the_end_effector_mostly_can() -> None:
    """Link 3 moves with joints 1 and 2 alone (a rank-2 Jacobian, 0.32 m from the
    shoulder): slower than 1 m/s in every direction, ~0 along the upper arm. The end
    effector is slower than that in only a few directions."""
    speeds = _evasion()
    assert speeds.slower_than_human[0] == 1.0 and speeds.worst[0] < 1e-2
    assert speeds.slower_than_human[1] < 0.1 and speeds.median[1] > 2.0


def test_evasion_speeds_scale_with_the_joint_speed_limits() -> None:
    """Σ_j |uᵀJ_j| v_j is linear in v: doubled limits, doubled speeds, and the fraction
    slower than a doubled human is the same."""
    base = gym.make("SafeInvariance/PandaHuman-v0").unwrapped
    once = _evasion()
    twice = _evasion(speed_limits=2.0 * base.limits.velocity, human_speed=2.0)
    np.testing.assert_allclose(twice.worst, 2.0 * once.worst, rtol=1e-12)
    np.testing.assert_allclose(twice.median, 2.0 * once.median, rtol=1e-12)
    np.testing.assert_array_equal(twice.slower_than_human, once.slower_than_human)


@pytest.mark.parametrize(
    ("options", "match"),
    [({"samples": 0}, "samples"), ({"directions": 0}, "directions"),
     ({"human_speed": 0.0}, "human_speed")],
)  # fmt: skip
def test_evasion_speeds_input_errors(options, match) -> None:
    with pytest.raises(ConfigError, match=match):
        _evasion(**options)


def test_evasion_speeds_name_an_unknown_point() -> None:
    base = gym.make("SafeInvariance/PandaHuman-v0").unwrapped
    limits = base.limits
    with pytest.raises(ConfigError, match="lnik3"):
        evasion_speeds(
            base.model, limits.names, limits.position_lower, limits.position_upper,
            limits.velocity, ("lnik3",),
        )  # fmt: skip


def _edge(**options):
    base = gym.make("SafeInvariance/PandaHuman-v0").unwrapped
    limits = base.limits
    defaults = {"joint": "joint2", "samples": 20000, "push_bodies": ["hand"]}
    return cylinder_edge_budget(
        base.model, limits.names, limits.position_lower + 0.02, limits.position_upper - 0.02,
        limits.velocity, limits.torque, ["link3", "link4"], 0.249, **{**defaults, **options},
    )  # fmt: skip


def test_at_the_cylinders_edge_the_default_speed_rows_and_gamma_leave_joint_2_enough() -> None:
    """PandaHuman-v0's retreat rows (γ = −0.5 m/s², speed rows at 0.8 of the limits): no
    sampled edge configuration needs more than joint 2's box without a push; at the full
    limits and γ = −1 (the earlier design) some do, and a 40 N push on the hand takes it
    over the box in a tenth of them whatever the design."""
    design = _edge(deceleration=0.5, speed_fraction=0.8)
    earlier = _edge(deceleration=1.0, speed_fraction=1.0)
    assert design.samples > 1000 and design.failing == 0.0 and design.need_max < 0.95
    assert earlier.failing > 0.01 and earlier.need_max > 1.1
    assert earlier.coriolis_max == pytest.approx(design.coriolis_max / 0.64, rel=1e-9)  # q̇²
    pushed = _edge(deceleration=0.5, speed_fraction=0.8, push_bound=40.0)
    assert 0.05 < pushed.failing < 0.2


def test_the_cylinder_edge_budget_names_bad_input() -> None:
    with pytest.raises(ConfigError, match=r"joint: expected one of"):
        _edge(joint="joint9", deceleration=0.5)
    with pytest.raises(ConfigError, match=r"deceleration: expected a number > 0"):
        _edge(deceleration=0.0)
    base = gym.make("SafeInvariance/PandaHuman-v0").unwrapped
    limits = base.limits
    with pytest.raises(ConfigError, match=r"points: unknown body \['elbow'\]"):
        cylinder_edge_budget(
            base.model, limits.names, limits.position_lower, limits.position_upper,
            limits.velocity, limits.torque, ["elbow"], 0.249, joint="joint2", deceleration=0.5,
        )  # fmt: skip
    with pytest.raises(ConfigError, match=r"band: no sampled configuration"):
        _edge(deceleration=0.5, samples=1, band=1e-9)


def test_the_push_certificate_of_the_default_arm_covers_pandahuman_v1() -> None:
    """certified_push recomputed on fewer samples than the declared budget was taken from:
    every declared T_j is at most the measured one (a smaller sample's minimum is larger),
    joint 2's edge budget is what limits, and v1's largest push stays within T at every
    sampled configuration."""
    from safe_invariance_env.envs.panda_constraints import RETREAT_GAMMA
    from safe_invariance_env.envs.panda_human import (
        V1_EXTERNAL_TORQUE_BUDGET,
        V1_PUSH_MAGNITUDE,
    )
    from safe_invariance_env.evaluation.braking_budget import certified_push

    base = gym.make("SafeInvariance/PandaHuman-v1").unwrapped
    limits, config = base.limits, base.config
    certificate = certified_push(
        base.model, limits.names, limits.position_lower + 0.02, limits.position_upper - 0.02,
        limits.velocity, limits.torque, config.retreat_points, config.human.keep_out_radius - 1e-3,
        push_bodies=config.pushes.bodies, edge_joint="joint2", deceleration=-RETREAT_GAMMA,
        speed_fraction=config.shield_speed_fraction, samples=4000, edge_samples=20000,
    )  # fmt: skip
    assert (np.array(V1_EXTERNAL_TORQUE_BUDGET) <= certificate.joint_torque).all()
    assert certificate.force_joint == "joint2" and certificate.edge < certificate.hold[1]
    assert 25.0 < certificate.hold[1] < 35.0  # N·m: holding still alone leaves ~30
    reach = certificate.joint_torque[1] / certificate.force  # max_q ‖J_hand[:, 2]‖, m
    assert 0.85 < reach < 0.86 and V1_PUSH_MAGNITUDE[1] * reach <= V1_EXTERNAL_TORQUE_BUDGET[1]
    with pytest.raises(ConfigError, match="torque_limits: the box cannot carry"):
        certified_push(
            base.model, limits.names, limits.position_lower, limits.position_upper,
            limits.velocity, np.full(7, 1.0), config.retreat_points, 0.249,
            push_bodies=["hand"], edge_joint="joint2", deceleration=0.5, speed_fraction=0.8,
            samples=50, edge_samples=2000,
        )  # fmt: skip


def test_the_push_budget_command_writes_its_report_and_refuses_bad_input(tmp_path, capsys) -> None:
    """`python -m safe_invariance_env.cli.push_budget` (small samples): one certificate per
    seed, the smallest over them, PandaHuman-v1's declared budget within it."""
    import json

    from safe_invariance_env.cli import push_budget

    out = tmp_path / "push_budget.json"
    argv = ["--seeds", "0", "1", "--samples", "300", "--edge-samples", "6000", "--quiet",
            "--json", str(out)]  # fmt: skip
    assert push_budget.main(argv) == 0
    report = json.loads(out.read_text())
    assert [row["seed"] for row in report["per_seed"]] == [0, 1]
    assert report["env_id"] == "PandaHuman-v1" and report["declared_within"] is True
    smallest = np.min([row["joint_torque"] for row in report["per_seed"]], axis=0)
    np.testing.assert_array_equal(report["joint_torque_min"], smallest)
    assert report["largest_push_torque"] <= report["declared"][1]
    assert "smallest over the seeds" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_info:
        push_budget.main(["--samples", "0"])
    assert exit_info.value.code == 2
