"""What MuJoCo applies to the controlled joints beyond the robot model, decided at wrap time.

The shield's rows predict q̈ from M̃ = M + Δt D (``MujocoRobotModel``), the bias
C q̇ + g − ``qfrc_passive`` and the joint motors' τ (``JointMotors``). Every other force
MuJoCo can put on a controlled degree of freedom is one of four things
(``docs/guarantee.md``, "What MuJoCo applies to the joints"):

* **modelled** — read exactly from the simulation (passive forces of every kind: joint
  and tendon springs and dampers, fluid, passive gravity compensation, flex elasticity;
  the implicit joint damping of Euler, or none when ``eulerdamp`` is disabled);
* **bounded** — friction loss: the constraint solver keeps each dry-friction force within
  its ``frictionloss``, so on the controlled dofs |τ_f,j| ≤ b_j (:func:`friction_bound`)
  and ‖τ_f‖₂ ≤ ‖b‖₂ enters P3's δ;
* **refused** here (:func:`refuse_unmodelled`), naming the element and what would be
  accepted: another actuator reaching the joints, gravity compensation routed through the
  actuators (``actuatorgravcomp``), an active equality constraint on the arm, friction
  loss on a spatial tendon over the arm, polynomial joint damping, sleeping islands (a
  motor's own damping or delay is refused with the motors, ``JointMotors.of``);
* **monitored** at every physics step (``wrappers.premises``): contacts, joint and tendon
  limits, equality constraints switched on at run time ("contact"), a step that does not
  end at q + Δt q̇⁺ ("integrator"), and — the general answer — the torque the step really
  applied against the one the shield predicted ("unmodelled_force"), which catches a
  feature nobody listed; bodies, joints or sites moved between env steps are a new start
  of the induction ("state_set").
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import NDArray

from safe_invariance_env.core.validation import InvalidInputError
from safe_invariance_env.type_aliases import FloatArray

_TRN = mujoco.mjtTrn
_EQ = mujoco.mjtEq
_WRAP = mujoco.mjtWrap
_DSBL = mujoco.mjtDisableBit


def moving_bodies(model: mujoco.MjModel, dofs: Sequence[int]) -> NDArray[np.bool_]:
    """Per body: whether it moves with a controlled dof (it or an ancestor owns one)."""
    chosen = {int(d) for d in dofs}
    moving = np.zeros(model.nbody, dtype=bool)
    for body in range(1, model.nbody):  # MuJoCo orders parents before their children
        start, count = int(model.body_dofadr[body]), int(model.body_dofnum[body])
        own = any(d in chosen for d in range(start, start + count))
        moving[body] = moving[model.body_parentid[body]] or own
    return moving


class _Reach:
    """Which model elements reach the controlled dofs, by the bodies and joints they touch."""

    def __init__(self, model: mujoco.MjModel, dofs: Sequence[int]) -> None:
        self.model = model
        self.dofs = {int(d) for d in dofs}
        self.moving = moving_bodies(model, dofs)

    def joint(self, joint: int) -> bool:
        if joint < 0:
            return False
        start = int(self.model.jnt_dofadr[joint])
        count = {0: 6, 1: 3}.get(int(self.model.jnt_type[joint]), 1)  # free, ball, 1-dof
        return any(d in self.dofs for d in range(start, start + count))

    def body(self, body: int) -> bool:
        return body >= 0 and bool(self.moving[body])

    def site(self, site: int) -> bool:
        return site >= 0 and self.body(int(self.model.site_bodyid[site]))

    def tendon(self, tendon: int) -> bool:
        m = self.model
        for k in range(int(m.tendon_adr[tendon]), int(m.tendon_adr[tendon] + m.tendon_num[tendon])):
            kind, obj = int(m.wrap_type[k]), int(m.wrap_objid[k])
            if kind == _WRAP.mjWRAP_JOINT and self.joint(obj):
                return True
            if kind == _WRAP.mjWRAP_SITE and self.site(obj):
                return True
            wraps_geom = kind in (_WRAP.mjWRAP_SPHERE, _WRAP.mjWRAP_CYLINDER) and obj >= 0
            if wraps_geom and self.body(int(m.geom_bodyid[obj])):
                return True
            if kind not in _KNOWN_WRAPS:
                return True  # a wrap this audit does not know: assume it reaches
        return False

    def fixed(self, tendon: int) -> bool:
        m = self.model
        start, count = int(m.tendon_adr[tendon]), int(m.tendon_num[tendon])
        return all(int(m.wrap_type[k]) == _WRAP.mjWRAP_JOINT for k in range(start, start + count))

    def flex(self, flex: int) -> bool:
        m = self.model
        start, count = int(m.flex_vertadr[flex]), int(m.flex_vertnum[flex])
        return any(self.body(int(m.flex_vertbodyid[v])) for v in range(start, start + count))


_KNOWN_WRAPS = (
    int(_WRAP.mjWRAP_NONE),
    int(_WRAP.mjWRAP_JOINT),
    int(_WRAP.mjWRAP_PULLEY),
    int(_WRAP.mjWRAP_SITE),
    int(_WRAP.mjWRAP_SPHERE),
    int(_WRAP.mjWRAP_CYLINDER),
)


def _name(model: mujoco.MjModel, kind: str, index: int) -> str:
    label = getattr(model, kind)(index).name
    return f"{kind} {label!r}" if label else f"{kind} #{index}"


def _actuator_reaches(reach: _Reach, actuator: int) -> bool:
    m = reach.model
    kind, first, second = int(m.actuator_trntype[actuator]), *map(int, m.actuator_trnid[actuator])
    if kind in (_TRN.mjTRN_JOINT, _TRN.mjTRN_JOINTINPARENT):
        return reach.joint(first)
    if kind == _TRN.mjTRN_TENDON:
        return reach.tendon(first)
    if kind == _TRN.mjTRN_SITE:
        return reach.site(first) or reach.site(second)
    if kind == _TRN.mjTRN_SLIDERCRANK:
        return reach.site(first) or reach.site(second)
    if kind == _TRN.mjTRN_BODY:
        return reach.body(first)
    return True  # a transmission this audit does not know: assume it reaches


def _equality_reaches(reach: _Reach, equality: int) -> bool:
    m = reach.model
    kind, first, second = (
        int(m.eq_type[equality]),
        int(m.eq_obj1id[equality]),
        int(m.eq_obj2id[equality]),
    )
    if kind == _EQ.mjEQ_JOINT:
        return reach.joint(first) or reach.joint(second)
    if kind == _EQ.mjEQ_TENDON:
        return reach.tendon(first) or (second >= 0 and reach.tendon(second))
    if kind in (_EQ.mjEQ_CONNECT, _EQ.mjEQ_WELD):
        if int(m.eq_objtype[equality]) == int(mujoco.mjtObj.mjOBJ_SITE):
            return reach.site(first) or reach.site(second)
        return reach.body(first) or reach.body(second)
    if kind == _EQ.mjEQ_DISTANCE:  # between two geoms
        return any(g >= 0 and reach.body(int(m.geom_bodyid[g])) for g in (first, second))
    if kind in (_EQ.mjEQ_FLEX, _EQ.mjEQ_FLEXVERT, _EQ.mjEQ_FLEXSTRAIN):
        return reach.flex(first)
    return True  # a type this audit does not know: assume it reaches


def refuse_unmodelled(
    model: mujoco.MjModel,
    dofs: Sequence[int],
    joint_names: Sequence[str],
    motors: Sequence[int],
) -> None:
    """Raise :class:`InvalidInputError` for a model feature that would put a force on the
    controlled ``dofs`` (of ``joint_names``) that the shield neither models nor bounds;
    ``motors`` are the actuator ids of the joints' own motors."""
    reach = _Reach(model, dofs)
    flags = int(model.opt.disableflags)
    if int(model.opt.enableflags) & int(mujoco.mjtEnableBit.mjENBL_SLEEP):
        raise InvalidInputError(
            "model.opt.enableflags: sleeping islands are enabled (mjENBL_SLEEP): MuJoCo would "
            "stop integrating an arm at rest, which the shield does not predict; expected "
            '<flag sleep="disable"/>'
        )
    own = {int(a) for a in motors}
    for actuator in range(model.nu):
        group = int(model.actuator_group[actuator])
        disabled = 0 <= group < 31 and int(model.opt.disableactuator) & (1 << group)
        if actuator in own or disabled or not _actuator_reaches(reach, actuator):
            continue
        raise InvalidInputError(
            f"{_name(model, 'actuator', actuator)} "
            f"({mujoco.mjtTrn(model.actuator_trntype[actuator]).name}) acts on the controlled "
            f"joints {list(joint_names)} besides their motors, and the shield does not model "
            "its force; expected only one <motor> per controlled joint there: remove it, "
            "move it to a joint the shield does not control, or put it in an actuator group "
            "disabled by <option actuatorgroupdisable=...>"
        )
    if not flags & (int(_DSBL.mjDSBL_EQUALITY) | int(_DSBL.mjDSBL_CONSTRAINT)):
        for equality in range(model.neq):
            if model.eq_active0[equality] and _equality_reaches(reach, equality):
                raise InvalidInputError(
                    f"{_name(model, 'equality', equality)} "
                    f"({mujoco.mjtEq(model.eq_type[equality]).name}) is active and constrains "
                    f"the controlled joints {list(joint_names)}: its force couples them in a "
                    "way the shield's model does not predict; expected it inactive at wrap "
                    'time (active="false"; switched on at run time it is reported as premise '
                    "'contact') or on joints the shield does not control"
                )
    poly = getattr(model, "dof_dampingpoly", None)
    for name, dof in zip(joint_names, dofs, strict=True):
        if poly is not None and np.any(poly[int(dof)] != 0.0):
            raise InvalidInputError(
                f"joint {name!r}: polynomial damping {poly[int(dof)].tolist()} (damping with "
                "more than one number) is not the linear damping D the shield's Euler plant "
                "M + Δt D predicts; expected one damping coefficient"
            )
    gravcomp = any(model.body_gravcomp[b] != 0.0 for b in range(model.nbody) if reach.moving[b])
    for name in joint_names:
        joint = model.joint(name).id
        if gravcomp and model.jnt_actgravcomp[joint]:
            raise InvalidInputError(
                f'joint {name!r}: actuatorgravcomp="true" routes gravity compensation '
                "through the actuators (qfrc_actuator), beside the motor the shield plans "
                'with; expected actuatorgravcomp="false": the same force is then a passive '
                "force, which the shield models"
            )
    friction_bound(model, dofs, joint_names)


def friction_bound(
    model: mujoco.MjModel, dofs: Sequence[int], joint_names: Sequence[str] = ()
) -> FloatArray:
    """b (n,) in N·m: the largest dry-friction torque MuJoCo's solver can put on each
    controlled dof — its ``frictionloss`` plus Σ |coef| · ``frictionloss`` of the fixed
    tendons over it (0 with friction loss or constraints disabled).

    The solver keeps each friction-loss force within its ``frictionloss`` (a box
    constraint), and a fixed tendon passes its force f_t to dof j as coef_tj · f_t, so
    |τ_f,j| ≤ b_j and ‖τ_f‖₂ ≤ ‖b‖₂. A spatial tendon's moment arm changes with the pose:
    friction loss on one over the arm is refused.
    """
    dof_list = [int(d) for d in dofs]
    bound = np.zeros(len(dof_list))
    flags = int(model.opt.disableflags)
    if flags & (int(_DSBL.mjDSBL_FRICTIONLOSS) | int(_DSBL.mjDSBL_CONSTRAINT)):
        return bound
    bound += model.dof_frictionloss[dof_list]
    reach = _Reach(model, dof_list)
    for tendon in range(model.ntendon):
        loss = float(model.tendon_frictionloss[tendon])
        if loss == 0.0 or not reach.tendon(tendon):
            continue
        if not reach.fixed(tendon):
            raise InvalidInputError(
                f"{_name(model, 'tendon', tendon)}: friction loss {loss} on a spatial tendon "
                f"over the controlled joints {list(joint_names) or dof_list}: its moment arm "
                "changes with the pose, so the shield cannot bound its torque; expected "
                'frictionloss="0" there (joint frictionloss or a fixed tendon is bounded)'
            )
        m = model
        for k in range(int(m.tendon_adr[tendon]), int(m.tendon_adr[tendon] + m.tendon_num[tendon])):
            dof = int(m.jnt_dofadr[m.wrap_objid[k]])
            if dof in dof_list:
                bound[dof_list.index(dof)] += abs(float(m.wrap_prm[k])) * loss
    return bound
