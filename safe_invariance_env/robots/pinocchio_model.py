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

import copy
import functools
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any
from xml.etree import ElementTree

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
        #: The description file, when the model was read from one (``from_file``): its
        #: links give :meth:`body_terms` one part per link, not per merged joint body.
        self._source: Path | None = None

    @classmethod
    def from_file(cls, path: str | Path) -> PinocchioRobotModel:
        """Load a ``.urdf`` or MuJoCo ``.xml`` (MJCF) file."""
        file = Path(path)
        if not file.is_file():
            raise MissingFileError(f"robot description not found: {file}")
        if file.suffix.lower() == ".urdf":
            robot = cls(pin.buildModelFromUrdf(str(file)))
        elif file.suffix.lower() in (".xml", ".mjcf"):
            robot = cls(pin.buildModelFromMJCF(str(file)))
        else:
            raise InvalidInputError(
                f"path: expected a .urdf or .xml (MJCF) file, got {file.name!r}"
            )
        robot._source = file
        return robot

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
        """Names of the body parts :meth:`body_terms` splits M and the bias into: for a
        model read from a file, ``"<link>.mass"`` (its mass at its centre of mass) and
        ``"<link>.inertia"`` (its rotational inertia about it) of every link a joint
        moves; for a ``pin.Model`` given as it is, ``"<joint>.mass"`` and
        ``"<joint>.inertia"`` of each joint's body, into which Pinocchio merged the links
        welded to it (its rotational part then holds their parallel-axis inertia, which
        scales with their masses: docs/guarantee.md P1′)."""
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
        """Per part: (name, a model holding only that part's mass or inertia)."""
        if self._source is not None:
            return _link_parts(self._source, self.model.names)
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


#: Per description format: the link element, its inertial element, and how to read and
#: zero a mass and a rotational inertia there.
_ZERO_MJCF_INERTIA = {"fullinertia": "0 0 0 0 0 0", "diaginertia": "0 0 0"}
_URDF_INERTIA = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def _link_parts(
    source: Path, joint_names: Sequence[str]
) -> list[tuple[str, tuple[pin.Model, pin.Data]]]:
    """One model per link part, read from ``source`` with every other link's inertial
    parameters zeroed (and this link's mass, or its rotational inertia): Pinocchio merges
    welded links only after reading them, so each model's bodies hold that part alone.
    Links fixed to the world (no joint moves them) are left out."""
    urdf = source.suffix.lower() == ".urdf"
    tree = ElementTree.parse(source)
    links = [
        element
        for element in tree.iter("link" if urdf else "body")
        if element.find("inertial") is not None
    ]
    parts = []
    for index, link in enumerate(links):
        name = link.get("name") or f"link{index}"
        for part in ("mass", "inertia"):
            variant = copy.deepcopy(tree)
            chosen = [e for e in variant.iter("link" if urdf else "body")
                      if e.find("inertial") is not None][index]  # fmt: skip
            for element in variant.iter("inertial"):
                _zero_inertial(element, urdf, mass=True, rotation=True)
            _restore_inertial(chosen.find("inertial"), link.find("inertial"), urdf, part)
            model = _model_from(variant, source, urdf)
            if tuple(model.names) != tuple(joint_names):
                raise InvalidInputError(
                    f"{source.name}: the model read again for link {name!r} has other joints"
                )
            if not any(model.inertias[j].mass or np.any(model.inertias[j].inertia)
                       for j in range(1, model.njoints)):  # fmt: skip
                continue  # fixed to the world
            model.armature[:] = 0.0  # the motors' inertia is no body's
            parts.append((f"{name}.{part}", (model, model.createData())))
    return parts


def _zero_inertial(element: ElementTree.Element, urdf: bool, mass: bool, rotation: bool) -> None:
    if urdf:
        if mass and element.find("mass") is not None:
            element.find("mass").set("value", "0")  # type: ignore[union-attr]
        inertia = element.find("inertia")
        if rotation and inertia is not None:
            for key in _URDF_INERTIA:
                inertia.set(key, "0")
        return
    if mass:
        element.set("mass", "0")
    if rotation:
        for key, zero in _ZERO_MJCF_INERTIA.items():
            if element.get(key) is not None:
                element.set(key, zero)


def _restore_inertial(
    target: ElementTree.Element | None,
    original: ElementTree.Element | None,
    urdf: bool,
    part: str,
) -> None:
    """Copy ``original``'s mass (``part`` "mass") or rotational inertia into ``target``."""
    assert target is not None and original is not None
    if urdf:
        child = "mass" if part == "mass" else "inertia"
        target.remove(target.find(child))  # type: ignore[arg-type]
        target.append(copy.deepcopy(original.find(child)))  # type: ignore[arg-type]
        return
    keys = ("mass",) if part == "mass" else tuple(_ZERO_MJCF_INERTIA)
    for key in keys:
        if original.get(key) is not None:
            target.set(key, original.get(key))  # type: ignore[arg-type]


def _model_from(tree: ElementTree.ElementTree[Any], source: Path, urdf: bool) -> pin.Model:
    """The Pinocchio model of a description tree (an MJCF one is written next to a
    temporary copy, so that its relative paths are resolved as the original's)."""
    root = tree.getroot()
    assert root is not None
    text = ElementTree.tostring(root, encoding="unicode")
    if urdf:
        return pin.buildModelFromXML(text)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / source.name
        path.write_text(text)
        return pin.buildModelFromMJCF(str(path))
