"""The paper's Examples 1–3 (Sec. III-B and IV-B), simulated on the math core.

Examples 2 and 3: decoupled integrators ẋ = u, x ∈ R², constraint
h(x, t) = 9 + cos(2πt) − x₁ ≤ 0 (r = 1, z = ḣ = −u₁ − 2π sin 2πt), x(0) = [11, −85],
V_max = 2700, α = 35. Example 2 uses u_no = [−0.1x₁, x₁ − 0.1x₂] and V = xᵀPx,
P = [[51, 5], [5, 1]]; Example 3 uses u_no = −0.1x and V = xᵀx.

Each run holds u constant over one sample Δt (zero-order hold) and integrates ẋ = u
exactly, as a digital controller would. The paper states no γ for this r = 1 row; we
use γ = −1 (it only acts once h > 0, which the sampled law never lets happen).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import numpy as np

from safe_invariance_env.core.boundedness import lyapunov_row
from safe_invariance_env.core.controller import InvarianceController
from safe_invariance_env.core.invariance import Mode
from safe_invariance_env.errors import InfeasibleProblemError, InvalidInputError
from safe_invariance_env.type_aliases import FloatArray

Variant = Literal["nominal", "invariance", "theorem3"]
VARIANTS: tuple[Variant, ...] = ("nominal", "invariance", "theorem3")

X0 = np.array([11.0, -85.0])
V_MAX = 2700.0
ALPHA = 35.0
GAMMA = -1.0
#: |d/dt (−2π sin 2πt)| ≤ 4π²: how fast z = ḣ drifts while u is held (sampled mode).
CONSTRAINT_DRIFT = 4.0 * np.pi**2


@dataclass(frozen=True)
class IntegratorExample:
    """One of Examples 2/3: nominal law u_no(x) = K x and Lyapunov matrix P (V = xᵀPx)."""

    name: str
    gain: FloatArray
    lyapunov_matrix: FloatArray

    def nominal(self, x: FloatArray) -> FloatArray:
        """u_no(x)."""
        return self.gain @ x

    def lyapunov(self, x: FloatArray) -> FloatArray:
        """V(x) = xᵀPx for a (..., 2) array of states."""
        return np.einsum("...i,ij,...j->...", x, self.lyapunov_matrix, x)


EXAMPLE2 = IntegratorExample(
    "Example 2",
    gain=np.array([[-0.1, 0.0], [1.0, -0.1]]),
    lyapunov_matrix=np.array([[51.0, 5.0], [5.0, 1.0]]),
)
EXAMPLE3 = IntegratorExample(
    "Example 3", gain=np.array([[-0.1, 0.0], [0.0, -0.1]]), lyapunov_matrix=np.eye(2)
)


def constraint(t: FloatArray | float, x1: FloatArray | float) -> FloatArray:
    """h(x, t) = 9 + cos(2πt) − x₁ (negative when admissible)."""
    return 9.0 + np.cos(2.0 * np.pi * np.asarray(t)) - np.asarray(x1)


@dataclass(frozen=True)
class IntegratorRun:
    """Samples of one simulation: t (N+1,), x (N+1, 2), u (N, 2) held over [t_k, t_k+1)."""

    example: IntegratorExample
    variant: Variant
    mode: Mode
    dt: float
    t: FloatArray
    x: FloatArray
    u: FloatArray

    @property
    def V(self) -> FloatArray:
        """Lyapunov function at the samples."""
        return self.example.lyapunov(self.x)

    @property
    def h(self) -> FloatArray:
        """Constraint value at the samples."""
        return constraint(self.t, self.x[:, 0])

    def h_between_samples(self, points: int = 9) -> FloatArray:
        """(N, points) constraint values inside each hold interval, ends included."""
        s = np.linspace(0.0, self.dt, points)
        t = self.t[:-1, None] + s
        x1 = self.x[:-1, 0, None] + self.u[:, 0, None] * s
        return constraint(t, x1)

    def entry_index(self) -> int:
        """First sample with h ≤ 0 (0 when the run starts admissible)."""
        inside = np.flatnonzero(self.h <= 0.0)
        if inside.size == 0:
            raise InvalidInputError(f"{self.example.name}/{self.variant}: never entered h ≤ 0")
        return int(inside[0])


def simulate(
    example: IntegratorExample,
    variant: Variant,
    *,
    mode: Mode = "sampled",
    dt: float = 1e-3,
    duration: float = 60.0,
    x0: FloatArray = X0,
    solver: str = "active_set",
    progress: Callable[[int, int], None] | None = None,
) -> IntegratorRun:
    """Simulate ẋ = u under ``variant``: nominal only, (36) alone, or (36) + Theorem 3."""
    if variant not in VARIANTS:
        raise InvalidInputError(f"variant: expected one of {VARIANTS}, got {variant!r}")
    steps = round(duration / dt)
    controller = InvarianceController(
        GAMMA,
        relative_degree=1,
        mode=mode,
        dt=dt,
        solver=solver,
        drift=CONSTRAINT_DRIFT,
    )
    a = np.array([[-1.0, 0.0]])
    zero = np.zeros(2)
    eye = np.eye(2)
    t = np.arange(steps + 1, dtype=np.float64) * dt
    x = np.empty((steps + 1, 2))
    u = np.empty((steps, 2))
    x[0] = x0
    for k in range(steps):
        state = x[k]
        u_no = example.nominal(state)
        if variant == "nominal":
            u[k] = u_no
        else:
            extra = None
            if variant == "theorem3":
                # e = x_des − x = −x, V(e) = eᵀPe, ∂V/∂e = 2Pe; ẋ_des = 0, f = 0, G = I.
                extra = lyapunov_row(
                    dV_de=-2.0 * example.lyapunov_matrix @ state,
                    G=eye,
                    xdot_des_minus_f=zero,
                    V=float(example.lyapunov(state)),
                    V_max=V_MAX,
                    alpha=ALPHA,
                    tau_nominal=u_no,
                )
            phase = 2.0 * np.pi * t[k]
            y = np.array([9.0 + np.cos(phase) - state[0]])
            b = np.array([-2.0 * np.pi * np.sin(phase)])
            step = controller(y, zero[:1], a, b, u_no, extra_rows=extra)
            if not step.solution.feasible:
                raise InfeasibleProblemError(
                    f"{example.name}/{variant}: infeasible at t={t[k]:.3f} "
                    f"(rows {step.solution.unmet_rows.tolist()} short by "
                    f"{step.solution.shortfall.tolist()})"
                )
            u[k] = step.tau
        x[k + 1] = state + u[k] * dt
        if progress is not None and k % 1000 == 0:
            progress(k, steps)
    return IntegratorRun(example, variant, mode, dt, t, x, u)
