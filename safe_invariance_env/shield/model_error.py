"""How far the plant may differ from the shield's robot model: :class:`ModelError`, and the
unmodelled torque it allows at a state (:class:`ModelErrorBound`).

The derivation is in ``core.robust`` and docs/guarantee.md (P1′); the rows and the exact
chain carry the set's effect as they carry δ's (P3).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from safe_invariance_env.core.robust import (
    UnmodelledTorque,
    model_error_at_torque,
    model_error_over_box,
)
from safe_invariance_env.core.validation import FieldCheck, require_vector
from safe_invariance_env.errors import InvalidInputError, InvalidTypeError, UnknownNameError
from safe_invariance_env.robots.model import RobotModel, RobotState
from safe_invariance_env.type_aliases import FloatArray


@dataclass(frozen=True)
class ModelError:
    """Stated bounds on how the plant differs from the shield's model.

    Attributes:
        mass: η_m ∈ [0, 1): every moving body's mass is within (1 ± η_m) of the model's,
            its centre of mass where the model puts it.
        inertia: η_I ∈ [0, 1): every moving body's rotational inertia about its centre of
            mass is within (1 ± η_I) of the model's (a scaling, axes unchanged).
        motor_constant: κ ∈ [0, 1): each motor applies (1 + ε_j) τ_j with |ε_j| ≤ κ.
        coulomb: f_c ≥ 0 (N·m; one number, or one per controlled joint): unmodelled
            Coulomb friction, |f_c,j| at most this.
        viscous: f_v ≥ 0 (N·m·s/rad; one number or one per joint): unmodelled viscous
            friction, at most f_v,j |q̇_j| with q̇ the velocity at the physics step's start.
    """

    mass: float = 0.0
    inertia: float = 0.0
    motor_constant: float = 0.0
    coulomb: float | tuple[float, ...] = 0.0
    viscous: float | tuple[float, ...] = 0.0

    def __post_init__(self) -> None:
        check = FieldCheck(self, "model_error.")
        for name in ("mass", "inertia", "motor_constant"):
            check.real(name, low=0.0, high=1.0, high_open=True)
        for name, unit in (("coulomb", "N·m"), ("viscous", "N·m·s/rad")):
            value = getattr(self, name)
            if np.ndim(value) == 0:
                check.real(name, low=0.0, unit=unit)
            else:
                check.vector(name, low=0.0, unit=unit)

    @classmethod
    def of(cls, value: ModelError | Mapping[str, Any] | None) -> ModelError | None:
        """``value`` as a ModelError: an object, a mapping of its fields (a YAML section;
        unknown keys are errors naming the valid ones), or None."""
        if value is None or isinstance(value, ModelError):
            return value
        if not isinstance(value, Mapping):
            raise InvalidTypeError(
                "model_error: expected None, a ModelError or a mapping of its fields "
                f"(mass, inertia, motor_constant, coulomb, viscous), got {value!r}"
            )
        valid = tuple(field.name for field in dataclasses.fields(cls))
        unknown = sorted(set(value) - set(valid))
        if unknown:
            raise UnknownNameError(f"model_error: unknown field(s) {unknown}; valid: {list(valid)}")
        return cls(**dict(value))

    @property
    def bodies(self) -> float:
        """max(η_m, η_I): the relative error of every body's share of M (the Loewner bound)."""
        return max(self.mass, self.inertia)

    def as_dict(self) -> dict[str, Any]:
        """The fields as plain values (lists for tuples)."""
        return {
            name: list(value) if isinstance(value, tuple) else value
            for name, value in dataclasses.asdict(self).items()
        }


class ModelErrorBound:
    """The unmodelled torque ``error`` allows one shield's steps, as a set
    (``core.robust.UnmodelledTorque``): for a torque τ, or for every τ of the box
    [``tau_min``, ``tau_max``] (N·m).

    Needs a robot model with ``body_parts`` and ``body_terms`` (as ``MujocoRobotModel``'s
    and ``PinocchioRobotModel``'s) when the mass or inertia error is not 0.
    """

    def __init__(
        self, model: RobotModel, error: ModelError, tau_min: FloatArray, tau_max: FloatArray
    ) -> None:
        n = len(model.joint_names)
        self.error = error
        self.model = model
        self._center = 0.5 * (tau_max + tau_min)
        self._radius = 0.5 * (tau_max - tau_min)
        self._reach = np.maximum(np.abs(tau_min), np.abs(tau_max))
        self._coulomb = _per_joint(error.coulomb, "model_error.coulomb", n)
        self._viscous = _per_joint(error.viscous, "model_error.viscous", n)
        self._body_errors = np.zeros(0)
        self._terms_of: tuple[RobotState, tuple[FloatArray, FloatArray]] | None = None
        if error.bodies:
            parts = getattr(model, "body_parts", None)
            if parts is None:
                raise InvalidInputError(
                    f"model_error: mass={error.mass}, inertia={error.inertia} need the robot "
                    f"model's shares of M and the bias per body (body_terms, as "
                    f"MujocoRobotModel's); {type(model).__name__} gives none"
                )
            self._body_errors = np.array(
                [error.mass if p.endswith(".mass") else error.inertia for p in parts]
            )

    def __call__(
        self, state: RobotState, tau_external: FloatArray | None, tau: FloatArray | None = None
    ) -> UnmodelledTorque:
        """The set that holds τ_u at ``state`` with the measured τ_ext (N·m, None: 0): for
        the torque ``tau`` (N·m) the step applies, or, with None, for every torque of the
        box (``core.robust``)."""
        drive = -state.bias if tau_external is None else tau_external - state.bias
        motors = self._reach if tau is None else np.abs(tau)
        actuation = (
            self.error.motor_constant * motors + self._coulomb + self._viscous * np.abs(state.qdot)
        )
        bias, mass = self._body_terms(state)
        inverse = state.solve_mass(np.eye(state.n))
        errors = self._body_errors
        if tau is None:
            return model_error_over_box(
                state.mass_matrix, inverse, drive, self._center, self._radius, actuation,
                bias, errors,
            )  # fmt: skip
        return model_error_at_torque(
            state.mass_matrix, inverse, drive, tau, actuation, bias, mass, errors
        )

    def _body_terms(self, state: RobotState) -> tuple[FloatArray, FloatArray]:
        """(n_b, M_b) at ``state``, computed once per state."""
        if not self._body_errors.size:
            return np.zeros((0, state.n)), np.zeros((0, state.n, state.n))
        known = self._terms_of
        if known is None or known[0] is not state:
            terms = self.model.body_terms(state.q, state.qdot)  # type: ignore[attr-defined]
            known = self._terms_of = (state, terms)
        return known[1]


def _per_joint(value: float | tuple[float, ...], name: str, n: int) -> FloatArray:
    if np.ndim(value) == 0:
        return np.full(n, float(value))  # type: ignore[arg-type]
    return require_vector(value, name, n, low=0.0)
