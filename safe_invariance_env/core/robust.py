"""Model error as a bound on the unmodelled torque, in the norm the mass matrix induces.

The shield predicts one Euler step with its model, M̃ q̈ = τ + τ_ext − n (M̃ = M + Δt D).
A plant whose bodies' masses and rotational inertias differ by relative factors
|ε| ≤ η, whose motors apply τ_p with |τ_p,j − τ_j| ≤ κ_j |τ_j| + f̄_j (torque-constant
error κ, friction f̄ = Coulomb + viscous · |q̇|) and that measures the same τ_ext, moves as
M̃ q̈ = τ + τ_ext − n + τ_u with the unmodelled torque (docs/guarantee.md, P1′)

    τ_u = (τ_p − τ) − e − E q̈,   E = Σ_b ε_b M_b,   e = Σ_b ε_b n_b,

M_b ⪰ 0 and n_b being body part b's share of M and n (its mass, or its rotational inertia,
:meth:`RobotModel.body_bias_terms`). With ‖x‖_W = √(xᵀ M̃⁻¹ x) and −η M̃ ⪯ E ⪯ η M̃
(Σ_b M_b ⪯ M̃), ‖E q̈‖_W ≤ η ‖M̃ q̈‖_W ≤ η (‖τ + τ_ext − n‖_W + ‖τ_u‖_W), so

    ‖τ_u‖_W ≤ ρ = (A + Σ_b η_b ‖n_b‖_W + η B) / (1 − η),

A = max ‖τ_p − τ‖_W over the actuation box, B = max ‖τ + τ_ext − n‖_W over the torque box
(both exact: a convex function's maximum over a box is at a vertex). ρ depends only on the
state and τ_ext, not on the τ the shield picks, so the rows can carry it before the solve.
"""

from __future__ import annotations

import itertools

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


def model_error_radius(
    mass_inverse: FloatArray,
    drive: FloatArray,
    tau_center: FloatArray,
    tau_radius: FloatArray,
    actuation_error: FloatArray,
    body_terms: FloatArray,
    body_errors: FloatArray,
) -> float:
    """ρ (N·m in the M̃⁻¹ norm) bounding ‖τ_u‖_W at one state (module docstring).

    Args:
        mass_inverse: W = M̃⁻¹ (n, n) of the shield's model at the state.
        drive: τ_ext − n (n,), N·m: the measured external torque minus the model's bias.
        tau_center, tau_radius: the torque box as centre ± radius (n,), N·m.
        actuation_error: per joint the largest |τ_p,j − τ_j| over the box (n,), N·m:
            κ_j max|τ_j| + f̄_j.
        body_terms: n_b (k, n), N·m: each body part's share of the bias at the state.
        body_errors: η_b (k,): each part's relative error bound, each < 1.
    """
    eta = float(body_errors.max(initial=0.0))
    spread = box_energy_max(mass_inverse, np.zeros_like(drive), actuation_error)
    bias = float(body_errors @ energy_norms(mass_inverse, body_terms)) if body_terms.size else 0.0
    inertial = eta * box_energy_max(mass_inverse, drive + tau_center, tau_radius) if eta else 0.0
    return (spread + bias + inertial) / (1.0 - eta)
