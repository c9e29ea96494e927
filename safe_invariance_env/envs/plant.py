"""A simulated robot that is not the shield's model: PandaHuman's ``plant_perturbation``,
``actuation_delay`` and ``state_error``.

A real arm's masses, inertias, friction and motor constants differ from its URDF's. With
``plant_perturbation`` the env draws, per episode from its seed, a plant within stated
relative ranges while the shield (and the env's own nominal controllers) keep the nominal
model — the real-robot situation of docs/guarantee.md P1′:

* every moving rigid body's mass and rotational inertia scaled by 1 + ε, ε ~ U(−η, η)
  each (``mass``, ``inertia``; centres of mass unchanged; links welded together, such as
  the Panda's hand on link 7, are one body and share their factors);
* each motor's torque constant scaled by 1 + ε_j, ε_j ~ U(−κ, κ) (``motor_constant``);
* joint friction f_j = f_c,j sign(q̇_j) + f_v,j q̇_j opposing the motion, f_c,j ~ U(0,
  ``coulomb``) N·m and f_v,j ~ U(0, ``viscous``) N·m·s/rad, taken at the physics step's
  start velocity.

The motors then apply τ_p = (1 + ε) ⊙ τ − f (clamped by their ranges) for the τ the shield
or the env asked for. :meth:`PlantPerturbation.model_error` is the bound to give the shield.

A delay (:class:`DelayLine`) and sensor errors (:class:`StateError`) are simulated too; the
shield covers neither (docs/guarantee.md §6): a shield refuses a delayed env, and the
sensor errors reach only the observation.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from safe_invariance_env.core.validation import FieldCheck
from safe_invariance_env.robots.mujoco_model import bodies_moved_by
from safe_invariance_env.shield.model_error import ModelError
from safe_invariance_env.type_aliases import FloatArray


@dataclass(frozen=True)
class PlantPerturbation:
    """Ranges of the per-episode plant (module docstring); all 0: the plant is the model.

    Attributes:
        mass, inertia, motor_constant: relative half-ranges η_m, η_I, κ in [0, 1).
        coulomb: largest Coulomb friction per joint, N·m (≥ 0).
        viscous: largest viscous friction per joint, N·m·s/rad (≥ 0).
    """

    mass: float = 0.0
    inertia: float = 0.0
    motor_constant: float = 0.0
    coulomb: float = 0.0
    viscous: float = 0.0

    def __post_init__(self) -> None:
        check = FieldCheck(self, "plant_perturbation.")
        for name in ("mass", "inertia", "motor_constant"):
            check.real(name, low=0.0, high=1.0, high_open=True)
        check.real("coulomb", low=0.0, unit="N·m")
        check.real("viscous", low=0.0, unit="N·m·s/rad")

    @property
    def active(self) -> bool:
        """Whether any range is non-zero."""
        return any((self.mass, self.inertia, self.motor_constant, self.coulomb, self.viscous))

    def model_error(self) -> ModelError:
        """The bounds every plant drawn from these ranges lies within."""
        return ModelError(
            mass=self.mass,
            inertia=self.inertia,
            motor_constant=self.motor_constant,
            coulomb=self.coulomb,
            viscous=self.viscous,
        )


class PerturbedPlant:
    """The plant of one env: its MjModel's bodies drawn anew per episode, and its motors.

    Args:
        model: the env's MjModel (the plant; changed in place by :meth:`draw`).
        ranges: the perturbation's ranges.
        dofs: the controlled joints' addresses in ``qvel``.
    """

    def __init__(self, model: mujoco.MjModel, ranges: PlantPerturbation, dofs: ArrayLike) -> None:
        self.model = model
        self.ranges = ranges
        self.dofs = np.asarray(dofs, dtype=np.intp)
        self.bodies = bodies_moved_by(model, self.dofs)
        # each body's rigid group: itself if a joint moves it, else its parent's (welded)
        group = np.arange(model.nbody)
        for body in self.bodies:
            if model.body_dofnum[body] == 0:
                group[body] = group[model.body_parentid[body]]
        roots = sorted({int(group[b]) for b in self.bodies})
        self._group = np.array([roots.index(int(group[b])) for b in self.bodies], dtype=np.intp)
        self._mass = model.body_mass[self.bodies].copy()
        self._inertia = model.body_inertia[self.bodies].copy()
        n = self.dofs.size
        self.gain, self.coulomb, self.viscous = np.ones(n), np.zeros(n), np.zeros(n)

    def draw(self, rng: np.random.Generator) -> dict[str, list[float]]:
        """Draw this episode's plant from ``rng``; returns what was drawn (for ``info``):
        the factors per rigid body (in the order of the moving bodies' first links)."""
        r, k, n = self.ranges, int(self._group.max(initial=-1)) + 1, self.dofs.size
        mass = 1.0 + rng.uniform(-r.mass, r.mass, k)
        inertia = 1.0 + rng.uniform(-r.inertia, r.inertia, k)
        self.model.body_mass[self.bodies] = self._mass * mass[self._group]
        self.model.body_inertia[self.bodies] = self._inertia * inertia[self._group, None]
        self.gain = 1.0 + rng.uniform(-r.motor_constant, r.motor_constant, n)
        self.coulomb = rng.uniform(0.0, r.coulomb, n)
        self.viscous = rng.uniform(0.0, r.viscous, n)
        return {
            "mass_factor": mass.tolist(),
            "inertia_factor": inertia.tolist(),
            "motor_gain": self.gain.tolist(),
            "coulomb": self.coulomb.tolist(),
            "viscous": self.viscous.tolist(),
        }

    def applied(self, tau: FloatArray, data: mujoco.MjData) -> FloatArray:
        """τ_p (N·m) the motors apply for the commanded τ at ``data``'s velocity."""
        qdot = data.qvel[self.dofs]
        return self.gain * tau - self.coulomb * np.sign(qdot) - self.viscous * qdot


@dataclass(frozen=True)
class StateError:
    """What the env's observation makes of the joint state (``state_error``): an encoder
    quantum and a bounded velocity-estimate error. Only the observation (the policy and the
    controllers that read it) sees it; the shield reads the simulator's state, exact.

    Attributes:
        position: rad (≥ 0): observed q is q rounded to a multiple of it (0: exact).
        velocity: rad/s (≥ 0): observed q̇ is q̇ + U(−velocity, velocity) per joint and env
            step, from the env's seed (0: exact).
    """

    position: float = 0.0
    velocity: float = 0.0

    def __post_init__(self) -> None:
        check = FieldCheck(self, "state_error.")
        check.real("position", low=0.0, unit="rad")
        check.real("velocity", low=0.0, unit="rad/s")

    @property
    def exact(self) -> bool:
        """Whether the observation reports the state as it is (no quantum, no noise)."""
        return not self.position and not self.velocity

    def observed(
        self, q: FloatArray, qdot: FloatArray, rng: np.random.Generator | None
    ) -> tuple[FloatArray, FloatArray]:
        """(q̂, q̂̇) the sensors report for the true (q, q̇); ``rng`` draws the velocity noise
        (needed only with ``velocity`` > 0)."""
        q_seen = q if not self.position else np.round(q / self.position) * self.position
        if not self.velocity:
            return q_seen, qdot
        assert rng is not None, "a velocity error needs its generator"
        return q_seen, qdot + rng.uniform(-self.velocity, self.velocity, qdot.shape)


class DelayLine:
    """The motors' actuation delay: each torque applied ``steps`` physics steps after it was
    commanded (zero torque before the first command reaches them)."""

    def __init__(self, steps: int, n: int) -> None:
        self.steps = steps
        self._queue = np.zeros((steps, n))
        self._next = 0

    def reset(self) -> None:
        """Empty the line (a new episode: nothing commanded yet)."""
        self._queue.fill(0.0)
        self._next = 0

    def __call__(self, tau: FloatArray) -> FloatArray:
        """The torque that reaches the motors now, ``tau`` being commanded now (N·m)."""
        out = self._queue[self._next].copy()
        self._queue[self._next] = tau
        self._next = (self._next + 1) % self.steps
        return out
