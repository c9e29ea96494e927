"""Robot model built by Pinocchio from a URDF or MJCF file (what a real robot would use).

Points are Pinocchio frames (bodies, MJCF sites, URDF links), by name. One call of
``computeAllTerms`` gives M (CRBA), the bias C q̇ + g (non-linear effects) and the joint
Jacobians; J̇q̇ of a point is its classical acceleration at q̈ = 0.

Only fixed-base models whose joints each have one degree of freedom are accepted (the
shield's state is (q, q̇) with q ∈ Rⁿ). For Gymnasium's MuJoCo envs prefer
:class:`~safe_invariance_env.robots.mujoco_model.MujocoRobotModel`: Pinocchio's MJCF
import does not reproduce MuJoCo's armature or geom-inferred inertia.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from safe_invariance_env.errors import InvalidInputError, MissingFileError
from safe_invariance_env.robots.model import (
    PointCurvature,
    RobotState,
    check_points,
    check_state,
)
from safe_invariance_env.type_aliases import FloatArray

_WORLD = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
#: Pinocchio's revolute joint models about a frame axis (the unaligned one is matched by name).
_REVOLUTE = frozenset(
    f"JointModel{kind}{axis}" for kind in ("R", "RUB") for axis in ("X", "Y", "Z")
)


class PinocchioRobotModel:
    """M(q), C q̇ + g and point kinematics from a Pinocchio model."""

    def __init__(self, model: pin.Model) -> None:
        if model.nq != model.nv:
            raise InvalidInputError(
                f"model: expected one degree of freedom per joint (nq == nv), got "
                f"nq={model.nq}, nv={model.nv} (free-flyer or ball joints are not supported)"
            )
        self.model = model
        self._data = model.createData()
        self._joint_names = tuple(model.names[1:])
        self._frames = {frame.name: i for i, frame in enumerate(model.frames)}
        self._point_names = tuple(self._frames)
        self._point_set = frozenset(self._point_names)

    @classmethod
    def from_file(cls, path: str | Path) -> PinocchioRobotModel:
        """Load a ``.urdf`` or MuJoCo ``.xml`` (MJCF) file."""
        file = Path(path)
        if not file.is_file():
            raise MissingFileError(f"robot description not found: {file}")
        if file.suffix.lower() == ".urdf":
            return cls(pin.buildModelFromUrdf(str(file)))
        if file.suffix.lower() in (".xml", ".mjcf"):
            return cls(pin.buildModelFromMJCF(str(file)))
        raise InvalidInputError(f"path: expected a .urdf or .xml (MJCF) file, got {file.name!r}")

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._joint_names

    @property
    def point_names(self) -> tuple[str, ...]:
        return self._point_names

    def point_curvature(self, points: Sequence[str]) -> dict[str, PointCurvature]:
        """:class:`PointCurvature` of each frame, from the origins of the revolute joints
        that move it (on their axes; read at the neutral configuration, as the chain
        lengths do not depend on q). Raises for a frame moved by a prismatic joint."""
        check_points(points, self._point_set, self._point_names)
        model, data = self.model, self.model.createData()
        pin.forwardKinematics(model, data, pin.neutral(model))
        pin.updateFramePlacements(model, data)
        bounds = {}
        for name in points:
            fid = self._frames[name]
            chain, joint = [], int(model.frames[fid].parentJoint)
            while joint > 0:
                kind = model.joints[joint].shortname()
                if not (kind in _REVOLUTE or "RevoluteUnaligned" in kind):
                    raise InvalidInputError(
                        f"point {name!r}: joint {model.names[joint]!r} ({kind}) is not "
                        "revolute; the curvature bound of P3 (disturbance_bound > 0) covers "
                        "points moved by revolute joints only"
                    )
                chain.append(joint)
                joint = int(model.parents[joint])
            chain.reverse()  # root first
            anchors = [data.oMi[j].translation for j in chain]
            columns = [int(model.idx_vs[j]) for j in chain]
            bounds[name] = PointCurvature.of_chain(
                anchors, data.oMf[fid].translation, columns, model.nv
            )
        return bounds

    @property
    def body_parts(self) -> tuple[str, ...]:
        """Names of the body parts :meth:`body_terms` splits M and the bias into:
        ``"<joint>.mass"`` and ``"<joint>.inertia"`` of the rigid body each joint moves
        (Pinocchio merges links welded together into the body of their joint)."""
        return tuple(name for name, _ in self._part_models)

    def body_terms(self, q: ArrayLike, qdot: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """(n_b (parts, n) in N·m, M_b (parts, n, n)): each part's share of C q̇ + g and of
        M at (q, q̇), in the order of :attr:`body_parts` (RNEA and CRBA on a copy of the
        model with only that part's mass at its centre of mass, or only its rotational
        inertia); they sum to the bias and to M."""
        q_arr, qdot_arr = check_state(q, qdot, self.model.nv)
        n, zero = self.model.nv, np.zeros(self.model.nv)
        parts = self._part_models
        bias, mass = np.empty((len(parts), n)), np.empty((len(parts), n, n))
        for row, (_, (model, data)) in enumerate(parts):
            bias[row] = pin.rnea(model, data, q_arr, qdot_arr, zero)
            upper = pin.crba(model, data, q_arr)
            mass[row] = np.triu(upper) + np.triu(upper, 1).T
        return bias, mass

    @functools.cached_property
    def _part_models(self) -> list[tuple[str, tuple[pin.Model, pin.Data]]]:
        """Per moving joint body: (name, a model copy with only its mass or its inertia)."""
        parts = []
        for joint in range(1, self.model.njoints):
            inertia = self.model.inertias[joint]
            lever = inertia.lever.copy()
            for part, piece in (
                ("mass", pin.Inertia(inertia.mass, lever, np.zeros((3, 3)))),
                ("inertia", pin.Inertia(0.0, lever, inertia.inertia.copy())),
            ):
                if not (piece.mass or np.any(piece.inertia)):
                    continue
                copy = pin.Model(self.model)
                for other in range(copy.njoints):
                    copy.inertias[other] = pin.Inertia.Zero()
                copy.armature[:] = 0.0  # the motors' inertia is no body's
                copy.inertias[joint] = piece
                parts.append((f"{self.model.names[joint]}.{part}", (copy, copy.createData())))
        return parts

    def evaluate(self, q: ArrayLike, qdot: ArrayLike, points: Sequence[str] = ()) -> RobotState:
        q_arr, qdot_arr = check_state(q, qdot, self.model.nv)
        check_points(points, self._point_set, self._point_names)
        model, data = self.model, self._data
        pin.computeAllTerms(model, data, q_arr, qdot_arr)  # also forward kinematics, a = 0
        if points:
            pin.computeJointJacobiansTimeVariation(model, data, q_arr, qdot_arr)
        mass = np.triu(data.M) + np.triu(data.M, 1).T
        k = len(points)
        positions = np.empty((k, 3))
        jacobians = np.empty((k, 3, model.nv))
        jdot_qdot = np.empty((k, 3))
        jacobian_dots = np.empty((k, 3, model.nv))
        for row, name in enumerate(points):
            fid = self._frames[name]
            positions[row] = pin.updateFramePlacement(model, data, fid).translation
            jacobians[row] = pin.getFrameJacobian(model, data, fid, _WORLD)[:3]
            jdot_qdot[row] = pin.getFrameClassicalAcceleration(model, data, fid, _WORLD).linear
            jacobian_dots[row] = pin.getFrameJacobianTimeVariation(model, data, fid, _WORLD)[:3]
        return RobotState(
            q=q_arr,
            qdot=qdot_arr,
            mass_matrix=mass,
            bias=data.nle.copy(),
            point_index={name: row for row, name in enumerate(points)},
            positions=positions,
            jacobians=jacobians,
            jdot_qdot=jdot_qdot,
            jacobian_dots=jacobian_dots,
        )
