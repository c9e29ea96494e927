"""Constraint library: each object maps (robot state, t) to rows y, ẏ and y^(r) = c q̈ + d."""

from safe_invariance_env.constraints.base import (
    Constraint,
    ConstraintRows,
    ConstraintSet,
    Disturbance,
    KinematicRows,
    constraint_rows,
    required_points,
)
from safe_invariance_env.constraints.cartesian import (
    Box,
    CartesianSpeedLimit,
    HalfSpaces,
    InsideCylinder,
)
from safe_invariance_env.constraints.custom import FunctionConstraint
from safe_invariance_env.constraints.joint_limits import JointPositionLimits, JointVelocityLimits
from safe_invariance_env.constraints.motions import CircularMotion, StaticCenters
from safe_invariance_env.constraints.sphere import MovingSpheres, static_centers

__all__ = [
    "Box",
    "CartesianSpeedLimit",
    "CircularMotion",
    "Constraint",
    "ConstraintRows",
    "ConstraintSet",
    "Disturbance",
    "FunctionConstraint",
    "HalfSpaces",
    "InsideCylinder",
    "JointPositionLimits",
    "JointVelocityLimits",
    "KinematicRows",
    "MovingSpheres",
    "StaticCenters",
    "constraint_rows",
    "required_points",
    "static_centers",
]
