"""Sphere centres whose motion compiled code can evaluate: static and circular.

A ``MovingSpheres``' ``centers`` is any callable t ↦ (c, ċ, c̈). These are callables too,
and they also describe themselves (:attr:`kind`, :meth:`parameters`), so that an env step
run in compiled code evaluates them there instead of returning to Python for every
physics step (``wrappers.arm_kernels``). Their Python call and the kernel give bitwise the
same centres: with numba, the call runs the kernel.

* :class:`StaticCenters` — c fixed, ċ = c̈ = 0;
* :class:`CircularMotion` — every centre circles in a horizontal plane:
  c(t) = c₀ + ρ (cos θ, sin θ, 0), θ = ωt + φ, so ċ = ρω (−sin θ, cos θ, 0) and
  c̈ = −ρω² (cos θ, sin θ, 0) (m, rad/s).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env._jit import kernel
from safe_invariance_env.core.validation import InvalidInputError, as_matrix, require_real
from safe_invariance_env.type_aliases import FloatArray

#: Motion kinds (``kind`` of each class), the order of :data:`COMPILED_MOTIONS`.
STATIC, CIRCULAR = 0, 1


@kernel
def motion_states(kind, parameters, t, out):
    """(c, ċ, c̈) at time t (s) of a motion of ``kind`` with ``parameters`` into ``out``
    (3, S, 3): static — the S centres; circular — the S centres c₀, then ρ, ω, φ."""
    count = out.shape[1]
    if kind == CIRCULAR:
        radius, omega = parameters[3 * count], parameters[3 * count + 1]
        angle = omega * t + parameters[3 * count + 2]
        cos, sin = np.cos(angle), np.sin(angle)
        for s in range(count):
            out[0, s, 0] = parameters[3 * s] + radius * cos
            out[0, s, 1] = parameters[3 * s + 1] + radius * sin
            out[0, s, 2] = parameters[3 * s + 2]
            out[1, s, 0] = -radius * omega * sin
            out[1, s, 1] = radius * omega * cos
            out[1, s, 2] = 0.0
            out[2, s, 0] = -radius * omega * omega * cos
            out[2, s, 1] = -radius * omega * omega * sin
            out[2, s, 2] = 0.0
        return
    for s in range(count):
        for j in range(3):
            out[0, s, j] = parameters[3 * s + j]
            out[1, s, j] = 0.0
            out[2, s, j] = 0.0


class _Motion:
    """A motion of S centres: callable t ↦ (c, ċ, c̈), each (S, 3), and its parameters."""

    kind: int

    def __init__(self, centers: ArrayLike, extra: tuple[float, ...]) -> None:
        c = as_matrix(np.atleast_2d(np.asarray(centers, dtype=np.float64)), "centers", cols=3)
        self._parameters = np.concatenate([c.ravel(), np.asarray(extra, dtype=np.float64)])
        self._parameters.flags.writeable = False
        self.count = c.shape[0]

    def parameters(self) -> FloatArray:
        """The motion's parameters as the kernel reads them (read-only)."""
        return self._parameters

    def __call__(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        out = np.empty((3, self.count, 3))
        motion_states(self.kind, self._parameters, float(t), out)
        return out[0], out[1], out[2]


class StaticCenters(_Motion):
    """Sphere centres that do not move: ``centers`` (S, 3) or one (3,), m."""

    kind = STATIC

    def __init__(self, centers: ArrayLike) -> None:
        super().__init__(centers, ())


class CircularMotion(_Motion):
    """Centres that circle horizontally: c(t) = c₀ + ρ (cos(ωt + φ), sin(ωt + φ), 0).

    Args:
        centers: c₀ of each sphere, (S, 3) or one (3,), m.
        radius: ρ > 0, m.
        omega: ω, rad/s (any finite value; negative circles clockwise).
        phase: φ at t = 0, rad.
    """

    kind = CIRCULAR

    def __init__(self, centers: ArrayLike, radius: float, omega: float, phase: float = 0.0) -> None:
        rho = require_real(radius, "radius", low=0.0, low_open=True, unit="m")
        w = require_real(omega, "omega", unit="rad/s")
        if w == 0.0:
            raise InvalidInputError("omega: expected a nonzero rate (rad/s); use StaticCenters")
        super().__init__(centers, (rho, w, require_real(phase, "phase", unit="rad")))


#: The motions compiled env steps evaluate, by kind.
COMPILED_MOTIONS: tuple[type[_Motion], ...] = (StaticCenters, CircularMotion)
