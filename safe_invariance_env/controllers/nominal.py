"""Nominal controllers for PandaHuman-v0: observation → action in [−1, 1]⁷.

Every controller is a plain callable ``controller(obs) -> action`` and answers SB3's
``predict(obs, state, episode_start, deterministic) -> (action, state)``, so evaluation
code treats hand-written controllers and trained policies alike. Batched observations
(N, obs_dim) give batched actions (N, 7).

They read only the observation (layout in :mod:`safe_invariance_env.envs.panda_human`):
q, q̇, the end-effector position p, goal − p, and per human sphere c − p and ċ. Controllers
that need kinematics (impedance, adversarial) evaluate their own copy of the shipped Panda
model at the observed q, q̇.

The env turns an action a into the nominal torque τ_no = a ⊙ τ_max (+ g(q) when
``gravity_compensation`` is on, the default); controllers that want a torque τ return
a = (τ − g)/τ_max, clipped to [−1, 1] (the torque limits).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from safe_invariance_env.core.validation import InvalidInputError
from safe_invariance_env.robots.mujoco_model import compute_gravity
from safe_invariance_env.robots.panda import PANDA_EE_SITE, PANDA_HOME, PANDA_XML, panda_limits
from safe_invariance_env.type_aliases import FloatArray

#: Observation layout of PandaHuman-v0 (see the env's module docstring).
Q, QDOT, EE, GOAL = slice(0, 7), slice(7, 14), slice(14, 17), slice(17, 20)
BASE_SIZE = 23  # q, q̇, p, goal − p and the 3 push-force entries; + 6 per human sphere


def human_offsets(obs: FloatArray) -> FloatArray:
    """Centre − p of every human sphere in a PandaHuman observation, (S, 3) m."""
    spheres = (obs.shape[-1] - BASE_SIZE) // 6
    return np.stack([obs[20 + 6 * k : 23 + 6 * k] for k in range(spheres)])


class NominalController:
    """Base class: subclasses implement :meth:`act` for one observation."""

    action_size = 7
    #: Physics steps per action this controller is designed for (None: the env's default).
    frame_skip: int | None = None

    def act(self, obs: FloatArray) -> FloatArray:
        raise NotImplementedError

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (random controllers reseed here)."""

    def __call__(self, obs: ArrayLike) -> FloatArray:
        batch = np.asarray(obs, dtype=np.float64)
        if batch.ndim not in (1, 2) or batch.shape[-1] < BASE_SIZE + 6:
            raise InvalidInputError(
                f"{type(self).__name__}: expected a PandaHuman observation of size 23 + 6·S "
                f"(or a batch of them), got shape {batch.shape}"
            )
        if not np.isfinite(batch).all():
            raise InvalidInputError(f"{type(self).__name__}: observation contains NaN or inf")
        if batch.ndim == 1:
            return np.clip(self.act(batch), -1.0, 1.0)
        return np.clip(np.stack([self.act(row) for row in batch]), -1.0, 1.0)

    def predict(
        self,
        observation: ArrayLike,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """SB3's policy interface: (action, recurrent state)."""
        return self(observation).astype(np.float32), state

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class ZeroController(NominalController):
    """a = 0: gravity compensation only (the arm floats where it is)."""

    def act(self, obs: FloatArray) -> FloatArray:
        return np.zeros(self.action_size)


class RandomController(NominalController):
    """a ~ U[−1, 1]⁷, i.e. uniformly random torques within the limits (plus gravity)."""

    def __init__(self, seed: int | None = None) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self._rng = np.random.default_rng(seed)

    def act(self, obs: FloatArray) -> FloatArray:
        return self._rng.uniform(-1.0, 1.0, self.action_size)


class _PandaKinematics:
    """The shipped Panda evaluated at observed (q, q̇): p, J of the ``ee`` site, bias, g."""

    def __init__(self) -> None:
        self.model = mujoco.MjModel.from_xml_path(str(PANDA_XML))
        self.data = mujoco.MjData(self.model)
        self.site = self.model.site(PANDA_EE_SITE).id
        self.jacobian = np.zeros((3, self.model.nv))
        self.bias = np.zeros(self.model.nv)
        self.gravity = np.zeros(self.model.nv)
        self.tau_max = panda_limits(self.model).torque

    def update(self, q: FloatArray, qdot: FloatArray) -> None:
        m, data = self.model, self.data
        compute_gravity(m, data, q, out=self.gravity)  # leaves data with the kinematics at q
        data.qvel[:] = qdot
        mujoco.mj_comVel(m, data)
        mujoco.mj_rne(m, data, 0, self.bias)  # C(q, q̇) q̇ + g(q)
        mujoco.mj_jacSite(m, data, self.jacobian, None, self.site)

    @property
    def position(self) -> FloatArray:
        return self.data.site_xpos[self.site]


class ImpedanceController(NominalController):
    """Task-space impedance control, eq. (7), holding a fixed p_des (or the goal).

    τ_no = Jᵀ (K_p (p_des − p) − D_p ṗ) + N (K_n (q_home − q) − D_n q̇) + C q̇ + g,
    with ṗ = J q̇ and N = I − Jᵀ (J Jᵀ)⁻¹ J.

    Defaults are Table I's K_p = 600 N/m·I₃ and D_p = 80 Ns/m·I₃, run at 1 kHz as in the
    paper (``frame_skip = 1``). Held for PandaHuman's default 20 ms, the sampled damping
    Jᵀ D_p J q̇ is too strong for the light wrist joints and the loop oscillates (measured:
    14–27 mm error, saturated torques; < 1 µm at 1 kHz, 0.84 mm at 100 Hz).

    For a constant p_des the M_p p̈_des and ṗ_des terms of (7) vanish; the f_ext term is
    left out (the Cartesian inertia is not shaped, so the push acts on the arm physically
    rather than being fed forward). The null-space term is ours: the Panda has 7 joints
    for a 3-D task and without it the elbow drifts; it acts only in the null space of J
    (K_n in N·m/rad, D_n in N·m·s/rad).

    Args:
        p_des: desired end-effector position (m); None tracks the goal in the observation.
        gravity_compensated: the env adds g(q) itself (PandaHuman's default), so the
            action omits it.
    """

    frame_skip = 1

    def __init__(
        self,
        p_des: ArrayLike | None = None,
        stiffness: float = 600.0,
        damping: float = 80.0,
        nullspace_stiffness: float = 10.0,
        nullspace_damping: float = 2.0,
        q_home: ArrayLike = PANDA_HOME,
        gravity_compensated: bool = True,
    ) -> None:
        gains = {
            "stiffness": stiffness,
            "damping": damping,
            "nullspace_stiffness": nullspace_stiffness,
            "nullspace_damping": nullspace_damping,
        }
        for name, value in gains.items():
            if not (np.isfinite(value) and value >= 0):
                raise InvalidInputError(f"impedance {name}: expected a gain >= 0, got {value!r}")
        self.p_des = None if p_des is None else _vector(p_des, 3, "p_des")
        self.q_home = _vector(q_home, 7, "q_home")
        self.stiffness, self.damping = float(stiffness), float(damping)
        self.nullspace_stiffness = float(nullspace_stiffness)
        self.nullspace_damping = float(nullspace_damping)
        self.gravity_compensated = gravity_compensated
        self._kinematics = _PandaKinematics()

    def torque(self, obs: FloatArray) -> FloatArray:
        """τ_no of eq. (7) (N·m) at the observed state."""
        q, qdot = obs[Q], obs[QDOT]
        kin = self._kinematics
        kin.update(q, qdot)
        jacobian = kin.jacobian
        p_des = self.p_des if self.p_des is not None else obs[EE] + obs[GOAL]
        force = self.stiffness * (p_des - kin.position) - self.damping * (jacobian @ qdot)
        joint = self.nullspace_stiffness * (self.q_home - q) - self.nullspace_damping * qdot
        task_part = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T, jacobian @ joint)
        return jacobian.T @ force + (joint - task_part) + kin.bias

    def act(self, obs: FloatArray) -> FloatArray:
        tau = self.torque(obs)
        if self.gravity_compensated:
            tau = tau - self._kinematics.gravity
        return tau / self._kinematics.tau_max

    def __repr__(self) -> str:
        target = "goal" if self.p_des is None else np.round(self.p_des, 3).tolist()
        return f"ImpedanceController(p_des={target}, K_p={self.stiffness}, D_p={self.damping})"


class AdversarialController(NominalController):
    """Full torque that drives the end effector straight at the nearest human sphere.

    a = sign(Jᵀ (c − p)/‖c − p‖): the worst case a learned policy could do to a human.
    """

    def __init__(self) -> None:
        self._kinematics = _PandaKinematics()

    def act(self, obs: FloatArray) -> FloatArray:
        offsets = human_offsets(obs)
        toward = offsets[np.argmin(np.linalg.norm(offsets, axis=1))]
        self._kinematics.update(obs[Q], obs[QDOT])
        torque = self._kinematics.jacobian.T @ (toward / max(np.linalg.norm(toward), 1e-9))
        return np.sign(torque)


def _vector(value: ArrayLike, size: int, name: str) -> FloatArray:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != (size,) or not np.isfinite(array).all():
        raise InvalidInputError(f"{name}: expected {size} finite numbers, got {value!r}")
    return array
