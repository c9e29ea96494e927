"""Every MuJoCo model feature that touches the controlled joints is modelled, bounded,
refused at wrap time or monitored — never a silent violation (docs/guarantee.md, "What
MuJoCo applies to the joints").

Each row of the docs' table is a :data:`feature_arms.FEATURES` entry on a foreign 4-joint
arm, attacked by full motor torque into a keep-out sphere. On the code before the audit
(be89e55) eulerdamp, actuatorgravcomp, a tendon motor and a site actuator gave 21, 246,
81 and 74 violating physics steps with no premise reported, and friction loss was
reported as "contact" on every step.
"""

from __future__ import annotations

import itertools
import re
import warnings
import zlib
from pathlib import Path

import mujoco
import numpy as np
import pytest
from arms import ArmEnv
from feature_arms import CENTER, FEATURES, SLOTS, arm_xml, attack, build

from safe_invariance_env.errors import InvalidInputError
from safe_invariance_env.wrappers import invariance_shield, model_audit
from safe_invariance_env.wrappers.premises import (
    PREMISE_REASONS,
    force_residual,
    predicted_momentum,
)

pytest.importorskip("numba")


def _bare(tmp_path, *features: str, center: np.ndarray = CENTER, seed: int = 0):
    path = tmp_path / "bare.xml"
    path.write_text(arm_xml(*features))
    bare = ArmEnv(path)
    return attack(bare, bare, features, seed=seed, center=center)


@pytest.mark.parametrize("name", sorted(FEATURES))
def test_each_feature_gets_its_answer(tmp_path, name: str) -> None:
    feature = FEATURES[name]
    if feature.answer == "refused":
        with pytest.raises(InvalidInputError, match=feature.names):
            build(tmp_path, name)
        return
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Feature.*switched to mjINT_EULER", UserWarning)
        base, env = build(tmp_path, name)
    outcome = attack(env, base, (name,))
    assert outcome.silent == 0
    if feature.answer in ("modelled", "bounded"):
        # the guarantee holds and is not empty: no violation, no premise break at all
        assert outcome.violations == 0 and outcome.reasons == frozenset()
        assert outcome.corrected >= 30  # of 300 env steps: the attack pressed on the rows
        assert _bare(tmp_path, name).violations > 0  # and without the shield it enters
    else:
        assert feature.names in outcome.reasons


def test_a_refused_wrap_leaves_the_env_unshielded(tmp_path) -> None:
    path = tmp_path / "arm.xml"
    path.write_text(arm_xml("tendon_motor"))
    base = ArmEnv(path)
    from feature_arms import JOINTS, arm_constraints

    from safe_invariance_env import InvarianceShield
    from safe_invariance_env.robots import MujocoRobotModel

    model = MujocoRobotModel(base.model, joints=JOINTS)
    with pytest.raises(InvalidInputError, match="'tm'"):
        InvarianceShield(base, model=model, constraints=arm_constraints(model))
    assert getattr(base, "torque_filter", None) is None


_REFUSED_AT_RUN_TIME = ("tendon_motor", "site_actuator", "actuatorgravcomp", "joint_equality",
                        "mocap_weld", "spatial_frictionloss")  # fmt: skip


@pytest.mark.parametrize("name", _REFUSED_AT_RUN_TIME)
@pytest.mark.parametrize("backend", ["compiled", "numpy"])
def test_without_the_refusal_the_force_residual_reports_it_first(
    tmp_path, monkeypatch, name: str, backend: str
) -> None:
    """The general answer: with the wrap-time audit switched off (a feature nobody
    listed), the residual between the torque the step applied and the one the shield
    predicted is reported at or before every violation, on both physics loops."""
    monkeypatch.setattr(invariance_shield, "refuse_unmodelled", lambda *args: None)
    monkeypatch.setattr(
        invariance_shield, "friction_bound", lambda model, dofs, names: np.zeros(len(dofs))
    )
    base, env = build(tmp_path, name, backend=backend)
    outcome = attack(env, base, (name,))
    assert "unmodelled_force" in outcome.reasons
    assert outcome.silent == 0


def _combinations(count: int, seed: int) -> list[tuple[str, ...]]:
    """``count`` random sets of 1–3 features that fill different exclusive slots, half of
    them from the features the shield accepts."""
    rng = np.random.default_rng(seed)
    accepted = sorted(n for n, f in FEATURES.items() if f.answer != "refused")
    exclusive = {"tendon", "flag", "equality", "world", "actuator", "body", "integrator", "m2",
                 "j1"}  # fmt: skip
    chosen: list[tuple[str, ...]] = []
    while len(chosen) < count:
        names = accepted if len(chosen) % 2 == 0 else sorted(FEATURES)
        pick = tuple(sorted(rng.choice(names, size=int(rng.integers(1, 4)), replace=False)))
        slots = [set(FEATURES[f].mjcf) & exclusive for f in pick]
        if all(not (a & b) for a, b in itertools.combinations(slots, 2)):
            chosen.append(pick)
    return chosen


@pytest.mark.parametrize("features", _combinations(16, seed=7), ids="+".join)
def test_random_arms_never_violate_silently(tmp_path, features: tuple[str, ...]) -> None:
    """Arms built from random sets of features, attacked towards a randomly placed sphere:
    refused iff one is refused (the error names one of them), else no silent violation,
    and none at all when every feature is modelled or bounded."""
    answers = {FEATURES[f].answer for f in features}
    refused = [f for f in features if FEATURES[f].answer == "refused"]
    if refused:
        with pytest.raises(InvalidInputError) as error:
            build(tmp_path, *features)
        assert any(FEATURES[f].names in str(error.value) for f in refused)
        return
    rng = np.random.default_rng(zlib.crc32("+".join(features).encode()))
    center = CENTER + rng.uniform(-0.04, 0.04, 3)
    base, env = build(tmp_path, *features, center=center)
    seed = int(rng.integers(100))
    outcome = attack(env, base, features, steps=300, seed=seed, center=center)
    assert outcome.silent == 0
    if answers <= {"modelled", "bounded"}:
        assert outcome.violations == 0 and outcome.reasons == frozenset()
        assert outcome.corrected >= 30  # of 300 env steps: the attack pressed on the rows


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
@pytest.mark.parametrize("field", ["body_pos", "site_pos"])
def test_moving_a_body_or_site_between_env_steps_is_a_state_set(tmp_path, field, backend):
    """Shifting the arm's base (or its tip site) 1 mm towards the sphere every env step
    moves the tip as a qpos change would: checked as a new start, reported as
    ``"state_set"`` before any violation."""
    base, env = build(tmp_path, backend=backend)
    index = base.model.body("b1").id if field == "body_pos" else base.model.site("tip").id
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    broken = False
    violations = silent = 0
    for k in range(150):
        if k >= 60:
            toward = CENTER - base.data.site("tip").xpos
            getattr(base.model, field)[index] += 1e-3 * toward / np.linalg.norm(toward)
        info = env.step(_push(base, rng))[4]
        violated = info["violations"] + info["limit_violations"]
        first = info["first_premise_break_substep"]
        if violated and not broken and (first < 0 or info["first_violation_substep"] < first):
            silent += violated
        violations += violated
        broken |= bool(info["premise_broken"])
        if info["premise_broken"]:
            assert "state_set" in info["premise_broken"]
    assert violations > 0 and silent == 0  # violated, and reported first


def _push(base, rng):
    from feature_arms import _push_toward

    return _push_toward(base, CENTER, rng)


@pytest.mark.parametrize("backend", ["compiled", "numpy"])
def test_qpos_written_inside_the_physics_step_is_an_integrator_break(tmp_path, backend):
    """A sensor callback (called inside ``mj_step2``, after the shield) that nudges qpos
    towards the sphere: the step did not end at q + Δt q̇⁺, reported as ``"integrator"``
    at the physics step it happened, before any violation."""
    sensor = (
        '<sensor><user name="probe" objtype="site" objname="tip" needstage="acc" '
        'datatype="real" dim="1"/></sensor>\n  <actuator>'
    )
    path = tmp_path / "sensor_arm.xml"
    path.write_text(arm_xml().replace("  <actuator>", sensor, 1))
    base = ArmEnv(path)
    from feature_arms import JOINTS, arm_constraints

    from safe_invariance_env import InvarianceShield
    from safe_invariance_env.robots import MujocoRobotModel

    model = MujocoRobotModel(base.model, joints=JOINTS)
    env = InvarianceShield(base, model=model, constraints=arm_constraints(model), backend=backend)
    state = {"on": False}

    def nudge(m, d, stage):
        if state["on"] and stage == mujoco.mjtStage.mjSTAGE_ACC:
            jac = np.zeros((3, m.nv))
            mujoco.mj_jacSite(m, d, jac, None, m.site("tip").id)
            toward = CENTER - d.site_xpos[m.site("tip").id]
            d.qpos[:] += 2e-4 * np.linalg.pinv(jac) @ (toward / np.linalg.norm(toward))

    rng = np.random.default_rng(0)
    env.reset(seed=0)
    mujoco.set_mjcb_sensor(nudge)
    try:
        reasons, violations = set(), 0
        for k in range(150):
            state["on"] = k >= 60
            info = env.step(_push(base, rng))[4]
            if k < 60:
                assert info["premise_ok"]
            elif k == 60:
                assert "integrator" in info["premise_broken"]
                assert info["first_premise_break_substep"] == 0
            violations += info["violations"] + info["limit_violations"]
            reasons |= set(info["premise_broken"])
    finally:
        mujoco.set_mjcb_sensor(None)
    assert violations > 0 and "integrator" in reasons


def test_the_catalogue_covers_at_least_eight_features_of_each_kind_in_use() -> None:
    answers = [f.answer for f in FEATURES.values()]
    assert len(FEATURES) >= 8
    assert {"modelled", "bounded", "refused", "monitored"} <= set(answers)
    assert all(set(f.mjcf) <= set(SLOTS) for f in FEATURES.values())
    assert "unmodelled_force" in PREMISE_REASONS


def test_friction_bound_adds_joint_and_fixed_tendon_losses(tmp_path) -> None:
    model = mujoco.MjModel.from_xml_string(arm_xml("joint_frictionloss", "tendon_frictionloss"))
    bound = model_audit.friction_bound(model, [0, 1, 2, 3])
    np.testing.assert_allclose(bound, [0.3 + 0.4, 0.2 + 0.4, 0.0, 0.0])
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS)
    np.testing.assert_array_equal(model_audit.friction_bound(model, [0, 1, 2, 3]), np.zeros(4))


def test_the_shield_allows_for_friction_in_its_p3_bound(tmp_path) -> None:
    _, env = build(tmp_path, "joint_frictionloss", disturbance_bound=0.5)
    assert env.shield.disturbance_bound == pytest.approx(0.5 + np.hypot(0.3, 0.2))
    assert env.premises.disturbance_bound == 0.5  # external torque keeps the declared δ
    assert env.settings.disturbance_bound == 0.5


def test_eulerdamp_disabled_means_no_implicit_damping() -> None:
    from safe_invariance_env.robots import MujocoRobotModel

    model = mujoco.MjModel.from_xml_string(arm_xml())
    assert MujocoRobotModel(model).implicit_damping.any()
    model = mujoco.MjModel.from_xml_string(arm_xml("eulerdamp_disabled"))
    np.testing.assert_array_equal(MujocoRobotModel(model).implicit_damping, np.zeros(4))


def test_the_residual_kernels_match_their_numpy_references() -> None:
    from safe_invariance_env.wrappers import shield_loop_kernels as kernels

    rng = np.random.default_rng(3)
    for _ in range(20):
        a = rng.normal(size=(5, 5))
        mass, bias, qdot, after = a @ a.T + 5 * np.eye(5), *rng.normal(size=(3, 5))
        tau, tau_ext = rng.normal(size=(2, 5))
        ours, theirs = np.empty(5), np.empty(5)
        predicted_momentum(mass, bias, qdot, tau, tau_ext, 1e-3, ours)
        kernels.predicted_momentum(mass, bias, qdot, tau, tau_ext, 1e-3, theirs)
        np.testing.assert_allclose(theirs, ours, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(
            kernels.force_residual(mass, ours, after, 1e-3),
            force_residual(mass, ours, after, 1e-3),
            rtol=1e-12,
        )


def _table_rows() -> list[tuple[str, str, str]]:
    """(feature, answer, test column) of every row of docs/guarantee.md's §1a table."""
    text = (Path(__file__).parents[1] / "docs" / "guarantee.md").read_text()
    section = text[text.index("## 1a.") : text.index("## 2.")]
    rows = []
    for line in section.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
        if len(cells) == 4 and cells[0] not in ("Feature", "---"):
            rows.append((cells[0], cells[1], cells[3]))
    return rows


def test_the_docs_table_lists_every_feature_with_its_answer_and_an_existing_test() -> None:
    rows = _table_rows()
    assert len(rows) >= 25
    named: dict[str, str] = {}
    for feature, answer, tests in rows:
        assert answer in ("modelled", "bounded", "refused", "monitored"), feature
        for name in re.findall(r"`feature:(\w+)`", tests):
            named[name] = answer
        for file, test in re.findall(r"`(test_\w+\.py)::(test_\w+)`", tests):
            source = (Path(__file__).parent / file).read_text()
            assert f"def {test}(" in source, f"{file}::{test} (row {feature!r})"
        assert re.search(r"`feature:\w+`|`test_\w+\.py::test_\w+`", tests), feature
    assert named == {name: f.answer for name, f in FEATURES.items()}
