"""The boundedness row of Theorem 3.

For a nominal controller with Lyapunov function V(e) of the tracking error
e = x_des − x, Theorem 3 adds to (36) the row

    ∂V/∂e (ẋ_des − f(x) − G(x) τ_c) ≤ B_V̇,   B_V̇ = max(α (V_max − V(e)), V̇_no),

with V̇_no the same expression at τ_no. It is linear in τ_c:

    −(∂V/∂e G) τ_c ≤ B_V̇ − ∂V/∂e (ẋ_des − f).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env.core.torque_problem import LinearRows
from safe_invariance_env.core.validation import (
    InvalidInputError,
    as_matrix,
    as_vector,
    require_positive_scalar,
)


def lyapunov_row(
    dV_de: ArrayLike,
    G: ArrayLike,
    xdot_des_minus_f: ArrayLike,
    V: float,
    V_max: float,
    alpha: float,
    tau_nominal: ArrayLike,
) -> LinearRows:
    """One row G_V τ ≤ h_V enforcing V̇ ≤ max(α(V_max − V), V̇_no) (Theorem 3).

    Args:
        dV_de: (2n_q,) gradient ∂V/∂e at the current error (or (n_x,) for a generic system).
        G: (n_x, n_u) input matrix G(x) of the control-affine system (11).
        xdot_des_minus_f: (n_x,) ẋ_des − f(x).
        V: current value V(e) ≥ 0.
        V_max: level V_max > 0 that the error may grow to while a constraint is active.
        alpha: rate α > 0 (1/s).
        tau_nominal: (n_u,) nominal input τ_no.
    """
    gradient = as_vector(dV_de, "dV_de")
    n_x = gradient.shape[0]
    G_arr = as_matrix(G, "G", rows=n_x)
    drift = as_vector(xdot_des_minus_f, "xdot_des_minus_f", n_x)
    tau_no = as_vector(tau_nominal, "tau_nominal", G_arr.shape[1])
    value = float(V)
    if not np.isfinite(value) or value < 0.0:
        raise InvalidInputError(f"V: expected a finite Lyapunov value >= 0, got {V!r}")
    level = require_positive_scalar(V_max, "V_max")
    rate = require_positive_scalar(alpha, "alpha")
    input_gain = gradient @ G_arr
    free_rate = float(gradient @ drift)
    v_dot_nominal = free_rate - float(input_gain @ tau_no)
    bound = max(rate * (level - value), v_dot_nominal)
    return LinearRows(G=-input_gain[None, :], h=np.array([bound - free_rate]))
