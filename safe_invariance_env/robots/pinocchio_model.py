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
