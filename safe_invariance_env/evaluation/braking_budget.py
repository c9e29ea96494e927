"""How hard can each joint brake? The torque budget behind P4 for joint-limit rows.

With every joint braking at once, joint j needs |τ_j| = |Σ_l M̃_jl q̈_l + n_j| with
|q̈_l| = g_l, n = gravity + Coriolis (MuJoCo's ``qfrc_bias``) and M̃ = M + Δt D. In the
worst direction pattern that is Σ_l |M̃_jl| g_l + |g_j(q)| + |c_j(q, q̇)|. The uniform
deceleration joint j can then still give is

    g_avail,j(q, q̇) = (τ_max,j − |g_j(q)| − |c_j(q, q̇)|) / Σ_l |M̃_jl(q)|,

and joint-limit rows with a common γ = −g never ask more than the box there iff
g ≤ g_avail,j for every j (docs/guarantee.md §5). :func:`braking_budget` samples it over
configurations uniform in the joint box and speeds at a fraction of the limits with
random signs: a measurement over samples, not a bound over the whole box.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from safe_invariance_env.errors import ConfigError
from safe_invariance_env.type_aliases import FloatArray


@dataclass(frozen=True)
class BrakingBudget:
    """Per joint, over the samples: the largest gravity |g_j| and Coriolis |c_j| torques
    (N·m), and the smallest and 1st-percentile g_avail,j (rad/s²); ``failing`` is the
    fraction of samples where braking every joint at ``deceleration`` needs more than the
    box on some joint."""

    names: tuple[str, ...]
    gravity: FloatArray
    coriolis: FloatArray
    available_min: FloatArray
    available_p1: FloatArray
    deceleration: float
    failing: float


def braking_budget(
    model: mujoco.MjModel,
    joint_names: tuple[str, ...],
    lower: FloatArray,
    upper: FloatArray,
    speed_limits: FloatArray,
    torque_limits: FloatArray,
    *,
    samples: int = 4000,
    speed_fraction: float = 1.0,
    deceleration: float = 4.0,
    seed: int = 0,
) -> BrakingBudget:
    """:class:`BrakingBudget` of the joints ``joint_names`` (hinge or slide joints of
    ``model``) within [lower, upper] (rad), at speeds ±``speed_fraction`` · speed_limits."""
    if not isinstance(samples, int) or samples < 1:
        raise ConfigError(f"samples: expected an integer >= 1, got {samples!r}")
    if not 0.0 <= speed_fraction <= 1.0:
        raise ConfigError(f"speed_fraction: expected a number in [0, 1], got {speed_fraction!r}")
    if not deceleration > 0.0:
        raise ConfigError(f"deceleration: expected a number > 0 (rad/s²), got {deceleration!r}")
    qpos = np.array([model.jnt_qposadr[model.joint(name).id] for name in joint_names])
    dofs = np.array([model.jnt_dofadr[model.joint(name).id] for name in joint_names])
    data = mujoco.MjData(model)
    full = np.zeros((model.nv, model.nv))
    rng = np.random.default_rng(seed)
    gravity, coriolis, available, needs_more = [], [], [], 0
    for _ in range(samples):
        data.qpos[qpos] = rng.uniform(lower, upper)
        data.qvel[:] = 0.0
        mujoco.mj_forward(model, data)
        g = data.qfrc_bias[dofs].copy()  # at rest: gravity alone
        data.qvel[dofs] = rng.choice([-1.0, 1.0], dofs.size) * speed_fraction * speed_limits
        mujoco.mj_forward(model, data)
        c = data.qfrc_bias[dofs] - g
        mujoco.mj_fullM(model, data, full)
        inertia = full[np.ix_(dofs, dofs)] + model.opt.timestep * np.diag(model.dof_damping[dofs])
        row_sums = np.abs(inertia).sum(axis=1)
        left = torque_limits - np.abs(g) - np.abs(c)
        gravity.append(np.abs(g))
        coriolis.append(np.abs(c))
        available.append(left / row_sums)
        needs_more += bool((row_sums * deceleration > left).any())
    return BrakingBudget(
        names=tuple(joint_names),
        gravity=np.max(gravity, axis=0),
        coriolis=np.max(coriolis, axis=0),
        available_min=np.min(available, axis=0),
        available_p1=np.percentile(available, 1, axis=0),
        deceleration=float(deceleration),
        failing=needs_more / samples,
    )
