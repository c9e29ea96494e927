"""Every setting of a shield, declared and validated once: :class:`ShieldSettings`.

The same object configures a :class:`~safe_invariance_env.shield.TorqueShield`, the
:class:`~safe_invariance_env.wrappers.InvarianceShield` wrapper, the ``shield:`` section
of a YAML config and ``--set shield.KEY=VALUE`` on a command line, so adding a setting
is one field here (with its check in :meth:`ShieldSettings.__post_init__`) and its test.

What is not a setting but an object of the caller's — the robot model, the constraints,
a Theorem 3 row, an ``on_infeasible`` observer — stays an argument of its own.
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, get_args

from safe_invariance_env.constraints.base import require_gamma
from safe_invariance_env.core.invariance import EXACT_CHAIN_ITERATIONS, MODES, Mode, Plant
from safe_invariance_env.core.solvers import DEFAULT_SOLVER, get_solver
from safe_invariance_env.core.validation import (
    FieldCheck,
    require_vector,
)
from safe_invariance_env.errors import InvalidInputError, InvalidTypeError, UnknownNameError
from safe_invariance_env.shield.backends import BACKENDS
from safe_invariance_env.shield.model_error import ModelError

#: The discretisations a shield can assume (``core.invariance.Plant``).
PLANTS: tuple[str, ...] = get_args(Plant)

GammaOverride = float | Mapping[str, float] | None
"""γ for every row (a real number < 0), or constraint kind → γ, overriding the constraints' own."""


@dataclass(frozen=True)
class ShieldSettings:
    """The settings of one shield (units: m, N·m, s).

    Attributes:
        gamma: override of the constraints' own γ: one γ < 0 for every row (units y/s^r),
            or a mapping constraint kind → γ; None keeps each constraint's.
        mode: ``"sampled"`` (default: the zero-order-hold law, docs/guarantee.md §2) or
            ``"paper"`` (the continuous switching law (26)–(33)).
        solver: torque-problem solver (``core.solvers.available_solvers()``).
        margin: m added to an env's default keep-out spheres and table height (the true
            constraints in ``info`` stay without it); constraints passed explicitly are
            used as given.
        disturbance_bound: δ ≥ 0 on unmeasured external joint torque, ‖·‖₂ in N·m (P3).
        model_error: how far the plant may differ from the shield's model (a
            :class:`~safe_invariance_env.shield.model_error.ModelError` or a mapping of its
            fields: mass, inertia, motor_constant, coulomb, viscous); the rows then carry
            the bound ρ it implies at each state (docs/guarantee.md P1′). None: the model
            is the plant (P1).
        external_torque_budget: per controlled joint, the largest measured external torque
            |τ_ext,j| (N·m, > 0, inf: any) the torque box is certified to carry beside the
            rows (P4's push budget, ``evaluation.braking_budget.certified_push``); a larger
            one is the premise break ``"external_torque_budget"``. None: the env's own
            (``Shieldable.external_torque_budget``; PandaHuman-v1 declares one), else none.
        drift: ρ ≥ 0, bound on how fast each row's pseudo input changes within a step.
        torque_limits: symmetric torque bounds (N·m, finite, > 0, one per joint, at most
            the motors' limits); None: the motors' limits.
        plant: the discretisation the shield assumes; None: the stepping's own
            (``"semi_implicit_euler"`` under a wrapper, ``"continuous"`` for a bare
            TorqueShield).
        exact_chain: check every τ_c against the exact one-step chain of each row
            (docs/guarantee.md §4); None: on exactly where it applies (sampled law on the
            Euler plant).
        exact_chain_iterations: re-solves the exact-chain check may make, an integer ≥ 0.
        backend: ``"compiled"`` or ``"numpy"``; None: ``$SAFE_INVARIANCE_BACKEND``, else
            ``"compiled"``.
        timing: put the measured shield time per physics step into ``info``
            (``"solve_time_us"``); off by default, since a wall-clock time differs between
            two runs of the same seed (Gymnasium's determinism check).
    """

    gamma: GammaOverride = None
    mode: Mode = "sampled"
    solver: str = DEFAULT_SOLVER
    margin: float = 1e-3
    disturbance_bound: float = 0.0
    model_error: ModelError | None = None
    external_torque_budget: tuple[float, ...] | None = None
    drift: float = 0.0
    torque_limits: tuple[float, ...] | None = None
    plant: Plant | None = None
    exact_chain: bool | None = None
    exact_chain_iterations: int = EXACT_CHAIN_ITERATIONS
    backend: str | None = None
    timing: bool = False

    def __post_init__(self) -> None:
        check = FieldCheck(self)
        object.__setattr__(self, "gamma", _checked_gamma(self.gamma))
        _choice(self.mode, "mode", MODES)
        if not isinstance(self.solver, str):
            raise InvalidTypeError(f"solver: expected a solver name (str), got {self.solver!r}")
        get_solver(self.solver)  # an unknown name: SolverNotFoundError listing the installed
        check.real("margin", low=0.0, what="a distance", unit="m")
        check.real("disturbance_bound", low=0.0)
        object.__setattr__(self, "model_error", ModelError.of(self.model_error))
        check.real("drift", low=0.0)
        if self.external_torque_budget is not None:
            budget = require_vector(
                self.external_torque_budget,
                "external_torque_budget",
                low=0.0,
                low_open=True,
                finite=False,
                unit="N·m",
            )
            object.__setattr__(self, "external_torque_budget", tuple(budget.tolist()))
        if self.torque_limits is not None:
            limits = require_vector(
                self.torque_limits, "torque_limits", low=0.0, low_open=True, unit="N·m"
            )
            object.__setattr__(self, "torque_limits", tuple(limits.tolist()))
        if self.plant is not None:
            _choice(self.plant, "plant", PLANTS)
        if self.exact_chain is not None:
            check.boolean("exact_chain")
        check.integer("exact_chain_iterations", low=0)
        if self.backend is not None:
            _choice(self.backend, "backend", BACKENDS)
        check.boolean("timing")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Every setting's name, in declaration order."""
        return tuple(field.name for field in dataclasses.fields(cls))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], where: str = "shield") -> ShieldSettings:
        """Settings from a mapping (a YAML section, keyword arguments); an unknown key is an
        error that names it, ``where`` it was and the valid keys."""
        unknown = sorted(set(values) - set(cls.names()))
        if unknown:
            close = difflib.get_close_matches(str(unknown[0]), cls.names(), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise UnknownNameError(
                f"{where}: unknown setting(s) {unknown}{hint}; valid settings: {list(cls.names())}"
            )
        return cls(**dict(values))

    def replace(self, **changes: Any) -> ShieldSettings:
        """A copy with ``changes`` (checked as in :meth:`from_mapping`)."""
        return ShieldSettings.from_mapping({**self.as_dict(), **changes})

    def as_dict(self) -> dict[str, Any]:
        """The settings as plain values (lists for tuples), e.g. to write into a YAML file."""
        out = dataclasses.asdict(self)
        if out["torque_limits"] is not None:
            out["torque_limits"] = list(out["torque_limits"])
        if self.model_error is not None:
            out["model_error"] = self.model_error.as_dict()
        if isinstance(out["gamma"], Mapping):
            out["gamma"] = dict(out["gamma"])
        return out


def resolve_settings(
    settings: ShieldSettings | Mapping[str, Any] | None, overrides: Mapping[str, Any]
) -> ShieldSettings:
    """``settings`` (an object, a mapping or None for the defaults) with keyword
    ``overrides`` applied, every name and value checked."""
    if settings is None:
        base: dict[str, Any] = {}
    elif isinstance(settings, ShieldSettings):
        base = settings.as_dict()
    elif isinstance(settings, Mapping):
        base = dict(settings)
    else:
        raise InvalidTypeError(
            f"settings: expected a ShieldSettings, a mapping of settings or None, got "
            f"{type(settings).__name__}"
        )
    return ShieldSettings.from_mapping({**base, **overrides})


def _choice(value: object, name: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise InvalidInputError(f"{name}: expected one of {choices}, got {value!r}")


def _checked_gamma(gamma: object) -> GammaOverride:
    """None, one γ < 0, or a mapping kind → γ < 0 (kinds are checked by the shield, which
    knows its constraints)."""
    if gamma is None:
        return None
    if isinstance(gamma, Mapping):
        checked = {}
        for kind, value in gamma.items():
            if not isinstance(kind, str):
                raise InvalidTypeError(
                    f"gamma: expected constraint kinds (str) as keys, got {kind!r}"
                )
            checked[kind] = require_gamma(value, f"gamma[{kind!r}]")
        return checked
    return require_gamma(gamma, "gamma")
