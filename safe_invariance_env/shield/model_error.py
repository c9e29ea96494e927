"""How far the plant may differ from the shield's robot model: :class:`ModelError`, and the
per-state bound ρ on the unmodelled torque it implies (:class:`ModelErrorBound`).

The derivation is in ``core.robust`` and docs/guarantee.md (P1′): ρ bounds ‖τ_u‖ in the
norm of M̃⁻¹, and the rows and the exact chain carry it as they carry δ (P3).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from safe_invariance_env.core.robust import model_error_radius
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
    """ρ(state, τ_ext) for one shield: the bound on ‖τ_u‖ in the M̃⁻¹ norm that
    ``error`` implies over the torque box [``tau_min``, ``tau_max``] (N·m).

    Needs a robot model with ``body_parts`` and ``body_bias_terms`` (as
    ``MujocoRobotModel``'s) when the mass or inertia error is not 0.
    """

    def __init__(
        self, model: RobotModel, error: ModelError, tau_min: FloatArray, tau_max: FloatArray
    ) -> None:
        n = len(model.joint_names)
        self.error = error
        self.model = model
        self._center = 0.5 * (tau_max + tau_min)
        self._radius = 0.5 * (tau_max - tau_min)
        reach = np.maximum(np.abs(tau_min), np.abs(tau_max))
        self._coulomb = _per_joint(error.coulomb, "model_error.coulomb", n)
        self._viscous = _per_joint(error.viscous, "model_error.viscous", n)
        self._actuation = error.motor_constant * reach + self._coulomb
        self._body_errors = np.zeros(0)
        if error.bodies:
            parts = getattr(model, "body_parts", None)
            if parts is None:
                raise InvalidInputError(
                    f"model_error: mass={error.mass}, inertia={error.inertia} need the robot "
                    f"model's share of the bias per body (body_bias_terms, as "
                    f"MujocoRobotModel's); {type(model).__name__} gives none"
                )
            self._body_errors = np.array(
                [error.mass if p.endswith(".mass") else error.inertia for p in parts]
            )

    def __call__(self, state: RobotState, tau_external: FloatArray | None) -> float:
        """ρ (N·m, M̃⁻¹ norm) at ``state`` with the measured τ_ext (None: 0)."""
        drive = -state.bias if tau_external is None else tau_external - state.bias
        terms = (
            self.model.body_bias_terms(state.q, state.qdot)  # type: ignore[attr-defined]
            if self._body_errors.size
            else np.zeros((0, state.n))
        )
        actuation = self._actuation + self._viscous * np.abs(state.qdot)
        inverse = state.solve_mass(np.eye(state.n))
        return model_error_radius(
            inverse, drive, self._center, self._radius, actuation, terms, self._body_errors
        )


def _per_joint(value: float | tuple[float, ...], name: str, n: int) -> FloatArray:
    if np.ndim(value) == 0:
        return np.full(n, float(value))  # type: ignore[arg-type]
    return require_vector(value, name, n, low=0.0)
