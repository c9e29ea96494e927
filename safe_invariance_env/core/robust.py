"""Model error as a bound on the unmodelled torque (docs/guarantee.md, P1′).

The shield predicts one Euler step with its model, M̃ q̈ = τ + τ_ext − n (M̃ = M + Δt D).
A plant whose bodies' masses and rotational inertias differ by relative factors
|ε_b| ≤ η_b, whose motors apply τ_p with |τ_p,j − τ_j| ≤ κ_j |τ_j| + f̄_j (torque-constant
error κ, friction f̄ = Coulomb + viscous · |q̇|) and that measures the same τ_ext, moves as
M̃ q̈ = τ + τ_ext − n + τ_u with the unmodelled torque

    τ_u = (τ_p − τ) − e − E q̈,   E = Σ_b ε_b M_b,   e = Σ_b ε_b n_b,

M_b ⪰ 0 and n_b being body part b's share of M and n (its mass, or its rotational inertia:
``RobotModel.body_terms``). With ‖x‖_W = √(xᵀ M̃⁻¹ x) and −η M̃ ⪯ E ⪯ η M̃ (Σ_b M_b ⪯ M̃,
η = max η_b), ‖E x‖_W ≤ η ‖M̃ x‖_W. Two forms:

* for every τ of the box (:func:`model_error_over_box`): ‖E q̈‖_W ≤ η (‖τ + τ_ext − n‖_W +
  ‖τ_u‖_W), so ‖τ_u‖_W ≤ ρ = (A + Σ_b η_b ‖n_b‖_W + η B)/(1 − η), with A and B the largest
  ‖τ_p − τ‖_W and ‖τ + τ_ext − n‖_W over the boxes (exact, at a vertex);
* for the τ a step applies (:func:`model_error_at_torque`, what the exact chain checks):
  the model's q̈_m is known, so the ε_b act along known vectors g_b = n_b + M_b q̈_m and
  only E M̃⁻¹ τ_u, of ‖·‖_W ≤ η ‖τ_u‖_W, is left to a ball — an :class:`UnmodelledTorque`
  whose effect on a row is bounded term by term, much tighter on the rows of light joints.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from safe_invariance_env.type_aliases import FloatArray

#: Up to this many joints the box maxima enumerate the 2ⁿ vertices; beyond, they use the
#: triangle inequality ‖c‖_W + Σ_j r_j √(W_jj), still an upper bound.
EXACT_VERTEX_JOINTS = 12


def _vertices(n: int) -> FloatArray:
    """The 2ⁿ sign vectors (2ⁿ, n), cached per n."""
    cached = _VERTICES.get(n)
    if cached is None:
        cached = np.array(list(itertools.product((-1.0, 1.0), repeat=n)))
        _VERTICES[n] = cached
    return cached


_VERTICES: dict[int, FloatArray] = {}


def box_energy_max(weight: FloatArray, center: FloatArray, radius: FloatArray) -> float:
    """max √(xᵀ W x) over the box |x − center| ≤ radius (componentwise), W ⪰ 0 (n, n).

    Exact (the largest vertex) for n ≤ :data:`EXACT_VERTEX_JOINTS`, else the triangle
    bound; either way an upper bound on the norm of every x in the box.
    """
    n = center.shape[0]
    if not radius.any():
        return float(np.sqrt(max(float(center @ weight @ center), 0.0)))
    if n > EXACT_VERTEX_JOINTS:
        diagonal = np.sqrt(np.maximum(np.diag(weight), 0.0))
        own = float(np.sqrt(max(float(center @ weight @ center), 0.0)))
        return own + float(diagonal @ radius)
    points = center + _vertices(n) * radius
    energy = np.einsum("ij,jk,ik->i", points, weight, points)
    return float(np.sqrt(max(float(energy.max()), 0.0)))


def energy_norms(weight: FloatArray, vectors: FloatArray) -> FloatArray:
    """‖v‖_W = √(vᵀ W v) of each row v of ``vectors`` (k, n)."""
    energy = np.einsum("ij,jk,ik->i", vectors, weight, vectors)
    return np.sqrt(np.maximum(energy, 0.0))


@dataclass(frozen=True)
class UnmodelledTorque:
    """A set that holds τ_u: {u : |u_j| ≤ b_j} ⊕ {Σ_b ε_b g_b : |ε_b| ≤ η_b} ⊕
    {r : ‖r‖_W ≤ ``energy``}, with b = ``box``, g_b the rows of ``vectors`` and η_b
    ``errors``.

    What a row's input a τ (a = c M̃⁻¹) can gain from it is bounded term by term
    (:meth:`row_effect`), the box and the ε_b exactly, the ball by Cauchy–Schwarz in W:
    |a r| ≤ √(a M̃ aᵀ) ‖r‖_W. ``rho`` bounds ‖τ_u‖_W as a whole (the residual monitor's).

    Attributes:
        box: (n,), N·m. vectors: (k, n), N·m. errors: (k,). energy: N·m (M̃⁻¹ norm).
        mass: M̃ (n, n). rho: N·m (M̃⁻¹ norm).
    """

    box: FloatArray
    vectors: FloatArray
    errors: FloatArray
    energy: float
    mass: FloatArray
    rho: float

    def row_effect(self, a: FloatArray) -> FloatArray:
        """max |a_i τ_u| over the set, per row a_i of ``a`` (rows, n)."""
        out = np.abs(a) @ self.box
        if self.errors.size:
            out = out + np.abs(a @ self.vectors.T) @ self.errors
        if self.energy:
            spread = np.einsum("ij,jk,ik->i", a, self.mass, a)
            out = out + self.energy * np.sqrt(np.maximum(spread, 0.0))
        return out

    def block_effect(self, block: FloatArray) -> float:
        """max ‖A τ_u‖₂ over the set for a (3, n) block A (a point's motion, any direction)."""
        out = float(np.sqrt((block * block).sum(axis=0)) @ self.box)
        if self.errors.size:
            out += float(np.sqrt(((block @ self.vectors.T) ** 2).sum(axis=0)) @ self.errors)
        if self.energy:
            top = float(np.linalg.eigvalsh(block @ self.mass @ block.T)[-1])
            out += self.energy * float(np.sqrt(max(top, 0.0)))
        return out


def model_error_over_box(
    mass: FloatArray,
    mass_inverse: FloatArray,
    drive: FloatArray,
    tau_center: FloatArray,
    tau_radius: FloatArray,
    actuation_error: FloatArray,
    body_bias: FloatArray,
    body_errors: FloatArray,
) -> UnmodelledTorque:
    """τ_u for every torque of the box, as a ball ‖τ_u‖_W ≤ ρ (module docstring).

    Args:
        mass, mass_inverse: M̃ and W = M̃⁻¹ (n, n) of the shield's model at the state.
        drive: τ_ext − n (n,), N·m: the measured external torque minus the model's bias.
        tau_center, tau_radius: the torque box as centre ± radius (n,), N·m.
        actuation_error: per joint the largest |τ_p,j − τ_j| over the box (n,), N·m:
            κ_j max|τ_j| + f̄_j.
        body_bias: n_b (k, n), N·m: each body part's share of the bias at the state.
        body_errors: η_b (k,): each part's relative error bound, each < 1.
    """
    eta = float(body_errors.max(initial=0.0))
    spread = box_energy_max(mass_inverse, np.zeros_like(drive), actuation_error)
    bias = float(body_errors @ energy_norms(mass_inverse, body_bias)) if body_bias.size else 0.0
    inertial = eta * box_energy_max(mass_inverse, drive + tau_center, tau_radius) if eta else 0.0
    rho = (spread + bias + inertial) / (1.0 - eta)
    n = drive.shape[0]
    return UnmodelledTorque(np.zeros(n), np.zeros((0, n)), np.zeros(0), rho, mass, rho)


def model_error_at_torque(
    mass: FloatArray,
    mass_inverse: FloatArray,
    drive: FloatArray,
    tau: FloatArray,
    actuation_error: FloatArray,
    body_bias: FloatArray,
    body_mass: FloatArray,
    body_errors: FloatArray,
) -> UnmodelledTorque:
    """τ_u for the one torque τ (N·m) a step applies, term by term.

    With q̈_m = M̃⁻¹(τ + τ_ext − n) the model's acceleration, q̈ = q̈_m + M̃⁻¹ τ_u, so
    τ_u = (τ_p − τ) − Σ_b ε_b g_b − E M̃⁻¹ τ_u with g_b = n_b + M_b q̈_m: a box
    |τ_p,j − τ_j| ≤ ``actuation_error`` (per joint), the ε_b along known vectors, and a remainder of
    ‖·‖_W ≤ η ‖τ_u‖_W. Hence ‖τ_u‖_W ≤ ρ = (A + Σ_b η_b ‖g_b‖_W)/(1 − η).

    Args:
        body_mass: M_b (k, n, n): each part's share of M (the rest as in
            :func:`model_error_over_box`; ``actuation_error`` at τ: κ_j |τ_j| + f̄_j).
    """
    eta = float(body_errors.max(initial=0.0))
    acceleration = mass_inverse @ (tau + drive)
    vectors = body_bias + body_mass @ acceleration if body_bias.size else body_bias
    spread = box_energy_max(mass_inverse, np.zeros_like(drive), actuation_error)
    along = float(body_errors @ energy_norms(mass_inverse, vectors)) if vectors.size else 0.0
    rho = (spread + along) / (1.0 - eta)
    return UnmodelledTorque(actuation_error, vectors, body_errors, eta * rho, mass, rho)
