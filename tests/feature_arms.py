"""Foreign 4-joint MJCF arms, one MuJoCo model feature each, and a pushing attacker.

Each entry of :data:`FEATURES` is a piece of MJCF put into :data:`FOUR_JOINT_ARM` and the
answer the shield gives it (``docs/guarantee.md``, "What MuJoCo applies to the joints"):
``modelled`` / ``bounded`` (the guarantee holds: no violation, no premise break),
``refused`` (wrap time, an error naming the element), ``monitored`` (its premise is
reported at or before any violation). :func:`attack` drives the arm's tip into a sphere
with full motor torque and reports what the shield's telemetry saw.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from arms import ArmEnv

from safe_invariance_env import InvarianceShield
from safe_invariance_env.constraints import (
    HalfSpaces,
    JointPositionLimits,
    MovingSpheres,
    static_centers,
)
from safe_invariance_env.robots import MujocoRobotModel

FOUR_JOINT_ARM = """
<mujoco model="four_joint_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="{integrator}" {option}>{flag}</option>
  <default><joint damping="4" armature="0.05" stiffness="2" springref="0.3" {joint}/></default>
  <worldbody>
    {world}
    <body name="b1" pos="0 0 0.1" {body}>
      <joint name="j1" type="hinge" axis="0 0 1" range="-2.5 2.5" {j1}/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1.0" contype="0"
            conaffinity="0"/>
      <body name="b2" pos="0.3 0 0" {body}>
        <joint name="j2" type="hinge" axis="0 1 0" range="-2 2" {j2}/>
        <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.025" mass="0.6" contype="0"
              conaffinity="0"/>
        <site name="s2" pos="0.1 0 0.03"/>
        <body name="b3" pos="0.25 0 0" {body}>
          <joint name="j3" type="hinge" axis="0 1 0" range="-2 2"/>
          <geom type="capsule" fromto="0 0 0 0.2 0 0" size="0.02" mass="0.4" contype="0"
                conaffinity="0"/>
          <body name="b4" pos="0.2 0 0" {body}>
            <joint name="j4" type="hinge" axis="1 0 0" range="-2 2"/>
            <geom name="hand" type="sphere" size="0.03" pos="0.1 0 0" mass="0.2" {hand}/>
            <site name="tip" pos="0.1 0 0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  {tendon}
  {equality}
  <actuator>
    <motor name="m1" joint="j1" gear="10" ctrlrange="-1 1"/>
    <motor name="m2" joint="j2" gear="10" ctrlrange="-1 1" {m2}/>
    <motor name="m3" joint="j3" gear="10" ctrlrange="-1 1"/>
    <motor name="m4" joint="j4" gear="10" ctrlrange="-1 1"/>
    {actuator}
  </actuator>
</mujoco>
"""
JOINTS = ("j1", "j2", "j3", "j4")
SLOTS = ("option", "flag", "joint", "world", "body", "j1", "j2", "hand", "tendon", "equality",
         "actuator", "m2", "integrator")  # fmt: skip
#: Where the attacker drives the tip, and the keep-out sphere's radius (m).
CENTER = np.array([0.45, 0.25, 0.1])
RADIUS = 0.12


@dataclass(frozen=True)
class Feature:
    """MJCF for :data:`FOUR_JOINT_ARM`'s slots, the shield's answer, and for ``refused``
    the element the error must name (for ``monitored``: the premise it must report)."""

    mjcf: dict[str, str]
    answer: str
    names: str = ""
    activate: str = ""
    """``monitored`` features switched on at run time: ``"equality"`` sets eq_active."""


_FIXED = (
    '<tendon><fixed name="t12" {extra}><joint joint="j1" coef="1"/>'
    '<joint joint="j2" coef="1"/></fixed></tendon>'
)
_SPATIAL = (
    '<tendon><spatial name="sp" frictionloss="0.3"><site site="s2"/><site site="tip"/>'
    "</spatial></tendon>"
)
_TENDON_MOTOR = '<motor name="tm" tendon="t12" gear="3" ctrlrange="-1 1"/>'
_SITE_ACTUATOR = '<general name="push" site="tip" gear="0 0 1 0 0 0" ctrlrange="-1 1"/>'
_COUPLE = '<equality><joint name="couple" joint1="j2" joint2="j3" polycoef="0 1 0 0 0"/></equality>'
_LATE = (
    '<equality><joint name="late" joint1="j2" joint2="j3" active="false" '
    'polycoef="0 1 0 0 0"/></equality>'
)
_WELD = '<equality><weld name="hold" body1="holder" body2="b4"/></equality>'
_BOXES = (
    '<body name="o1" pos="1.5 1.5 0.2"><freejoint/><geom size="0.05" contype="0" '
    'conaffinity="0"/></body><body name="o2" pos="1.5 1.8 0.2"><freejoint/>'
    '<geom size="0.05" contype="0" conaffinity="0"/></body>'
)
_WALL = '<geom name="wall" type="box" pos="0.79 0.27 0.1" size="0.015 0.015 0.2"/>'

#: Every MuJoCo model feature the audit answers, on the 4-joint arm.
FEATURES: dict[str, Feature] = {
    # modelled: read exactly, the guarantee holds with no premise break
    "eulerdamp_disabled": Feature({"flag": '<flag eulerdamp="disable"/>'}, "modelled"),
    "gravcomp_passive": Feature({"body": 'gravcomp="1"'}, "modelled"),
    "tendon_spring_damper": Feature(
        {"tendon": _FIXED.format(extra='stiffness="3" damping="2"')}, "modelled"
    ),
    "fluid": Feature({"option": 'density="1.2" viscosity="0.5"'}, "modelled"),
    "stiff_springs": Feature({"j1": 'stiffness="15"', "j2": 'stiffness="15"'}, "modelled"),
    "gravity_off": Feature({"flag": '<flag gravity="disable"/>'}, "modelled"),
    "discrete_integrator": Feature({"integrator": "discrete"}, "modelled"),
    "rk4_integrator": Feature({"integrator": "RK4"}, "modelled"),
    "weld_elsewhere": Feature(  # an active equality that does not reach the arm
        {"world": _BOXES, "equality": '<equality><weld body1="o1" body2="o2"/></equality>'},
        "modelled",
    ),
    # bounded: friction loss within δ + ‖b‖₂
    "joint_frictionloss": Feature(
        {"j1": 'frictionloss="0.3"', "j2": 'frictionloss="0.2"'}, "bounded"
    ),
    "tendon_frictionloss": Feature(
        {"tendon": _FIXED.format(extra='frictionloss="0.4"')}, "bounded"
    ),
    # refused at wrap time, naming the element
    "actuatorgravcomp": Feature(
        {"body": 'gravcomp="1"', "joint": 'actuatorgravcomp="true"'},
        "refused",
        "actuatorgravcomp",
    ),
    "tendon_motor": Feature(
        {"tendon": _FIXED.format(extra=""), "actuator": _TENDON_MOTOR}, "refused", "'tm'"
    ),
    "position_servo": Feature(
        {"actuator": '<position name="servo" joint="j2" kp="20"/>'}, "refused", "servo"
    ),
    "site_actuator": Feature({"actuator": _SITE_ACTUATOR}, "refused", "'push'"),
    "joint_equality": Feature({"equality": _COUPLE}, "refused", "'couple'"),
    "mocap_weld": Feature(
        {"world": '<body name="holder" mocap="true" pos="0.85 0 0.1"/>', "equality": _WELD},
        "refused",
        "'hold'",
    ),
    "spatial_frictionloss": Feature({"tendon": _SPATIAL}, "refused", "'sp'"),
    "sleep": Feature({"flag": '<flag sleep="enable"/>'}, "refused", "mjENBL_SLEEP"),
    "actuator_damping": Feature({"m2": 'damping="3"'}, "refused", "no actuator damping"),
    "actuator_delay": Feature({"m2": 'delay="0.004" nsample="4"'}, "refused", "no actuation delay"),
    "polynomial_damping": Feature({"j1": 'damping="4 3 2"'}, "refused", "polynomial damping"),
    # monitored: reported at or before any violation
    "equality_switched_on": Feature(
        {"equality": _LATE}, "monitored", "contact", activate="equality"
    ),
    "tendon_limit": Feature(
        {"tendon": _FIXED.format(extra='limited="true" range="-0.15 0.15"')}, "monitored", "contact"
    ),
    "obstacle_contact": Feature(
        {"world": _WALL, "hand": 'contype="1" conaffinity="1"'}, "monitored", "contact"
    ),
}


def arm_xml(*features: str) -> str:
    """:data:`FOUR_JOINT_ARM` with ``features`` (names of :data:`FEATURES`) put in."""
    fill = {**dict.fromkeys(SLOTS, ""), "integrator": "Euler"}
    for name in features:
        for slot, text in FEATURES[name].mjcf.items():
            joined = slot not in ("tendon", "integrator")
            fill[slot] = f"{fill[slot]} {text}".strip() if joined else text
    return FOUR_JOINT_ARM.format(**fill)


def arm_constraints(model: MujocoRobotModel, center: np.ndarray = CENTER) -> list:
    lower, upper = model.joint_limits()
    return [
        MovingSpheres(["tip"], static_centers(center), RADIUS),
        JointPositionLimits(lower + 0.05, upper - 0.05, JOINTS),
        HalfSpaces(["tip"], [0.0, 0.0, -1.0], 0.05),
    ]


@dataclass
class Outcome:
    """What one attacked episode showed: physics steps with a violation, those before any
    premise break (silent), the reasons reported, the deepest entry into the sphere (m;
    < 0: the tip's nearest approach to it, sampled at the end of each env step)."""

    violations: int = 0
    silent: int = 0
    reasons: frozenset[str] = frozenset()
    depth: float = -np.inf
    corrected: int = 0
    """Env steps in which the shield changed the attacker's torque."""


def build(
    tmp_path: Path, *features: str, center: np.ndarray = CENTER, **shield: Any
) -> tuple[ArmEnv, InvarianceShield]:
    """The arm with ``features`` and its shield around a sphere at ``center`` (raises what
    the wrap raises)."""
    path = tmp_path / f"arm_{'_'.join(features) or 'plain'}.xml"
    path.write_text(arm_xml(*features))
    base = ArmEnv(path)
    model = MujocoRobotModel(base.model, joints=JOINTS)
    constraints = arm_constraints(model, center)
    return base, InvarianceShield(base, model=model, constraints=constraints, **shield)


def _push_toward(env: ArmEnv, center: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Full ctrl along sign(Jᵀ (c − p)) of the tip (the motors; other actuators: ±1 at random)."""
    model, data = env.model, env.data
    jac = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jac, None, model.site("tip").id)
    action = rng.choice([-1.0, 1.0], size=model.nu)
    action[:4] = np.sign(jac.T @ (center - data.site("tip").xpos))[:4]
    return action


def attack(
    env: Any,
    base: ArmEnv,
    features: tuple[str, ...],
    steps: int = 150,
    seed: int = 0,
    center: np.ndarray = CENTER,
) -> Outcome:
    """Drive the tip into the sphere at ``center`` for ``steps`` env steps (5 physics steps
    each); ``env`` is the shield, or the bare arm (then violations are read from the state
    each env step)."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    activate = {FEATURES[f].activate for f in features}
    outcome, broken, reasons = Outcome(), False, set()
    for k in range(steps):
        if "equality" in activate and k == steps // 3:
            base.data.eq_active[:] = 1
        info = env.step(_push_toward(base, center, rng))[4]
        depth = RADIUS - float(np.linalg.norm(base.data.site("tip").xpos - center))
        outcome.depth = max(outcome.depth, depth)
        if "premise_broken" not in info:  # the bare arm
            outcome.violations += depth > 0.0 or base.data.site("tip").xpos[2] < 0.05
            continue
        outcome.corrected += info["shield_active"] > 0.0
        violated = info["violations"] + info["limit_violations"]
        outcome.violations += violated
        first_break = info["first_premise_break_substep"]
        if (
            violated
            and not broken
            and (first_break < 0 or info["first_violation_substep"] < first_break)
        ):
            outcome.silent += violated
        reasons |= set(info["premise_broken"])
        broken |= bool(info["premise_broken"])
    outcome.reasons = frozenset(reasons)
    return outcome
