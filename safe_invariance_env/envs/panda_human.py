"""``SafeInvariance/PandaHuman-v0``: a torque-controlled Panda, a moving human, random pushes.

The robot should reach a goal while a human hand (one or more spheres) moves through its
workspace and a second person pushes its links. The action is a *nominal* torque; every
physics step (1 kHz) can pass it through a torque filter (``env.torque_filter``, a
:class:`~safe_invariance_env.wrappers.stepping.TorqueFilter` — where a safety shield plugs in)
and the env applies what the filter returns, clipped to the Panda's torque limits.

Physics: Δt = 1 ms, the policy acts every ``frame_skip`` steps (default 20, i.e. 50 Hz).
Each physics step is :func:`~safe_invariance_env.wrappers.stepping.physics_step`:
``mj_step1`` (kinematics and dynamics at the current state), the push of that step and
its measured joint torque, the filter, then ``mj_step2``; the safety telemetry checks the
state after every step. When everything in it is compiled, an env step runs all its
physics steps in one compiled call (see ``PandaHumanEnv._step_mujoco_simulation``), with
bitwise the same results.

Action space: ``Box(-1, 1, (7,), float32)`` (3 for ``ee_velocity``); τ_nominal = a ⊙ τ_max
(+ g(q) when ``gravity_compensation``), τ_max = (87, 87, 87, 87, 12, 12, 12) N·m. With
``action="joint_velocity"`` the action is a joint-velocity command instead,
q̇_des = a ⊙ ``joint_speed_fraction`` · q̇_max, and the env turns it into the torque held
over the env step, τ = M(q) (q̇_des − q̇) / (2 Δt_env) + C(q, q̇) q̇ (clipped to ±τ_max;
+ g(q) after the clip with ``gravity_compensation``, inside the clipped torque without
it): half the velocity error closes per env step. With
``action="ee_velocity"`` the action space is ``Box(-1, 1, (3,))``, an end-effector
velocity ṗ_des = a · ``ee_speed`` (m/s, world frame); the env turns it into
q̇_des = J⁺ ṗ_des + (I − J†J) k_n (q_home − q) (J⁺ the damped, J† the exact pseudo-inverse
of the ``ee`` site's position Jacobian, k_n = ``null_space_gain`` in 1/s pulling the
redundant joints toward the ready pose without moving the hand; the whole q̇_des scaled
down if a joint would exceed ``joint_speed_fraction`` · q̇_max) and tracks it as above.
Either way the torque filter (the shield) sees a torque at every physics step. Any
finite numbers of the action space's size are accepted: components outside [-1, 1] are
clipped to it (as Gymnasium's ``ClipAction`` would), the reward's control term sees the
clipped action, and ``info["action_clipped"]`` is True for a step whose action had a
component outside. Anything else (wrong length, NaN/inf, not numbers) raises; so does
``step()`` before the first ``reset()``.

Observation space: ``Box(-inf, inf, (23 + 6 S,), float32)`` for S human spheres:

=====================  =======  ==============================================  =====
index                  size     quantity                                        unit
=====================  =======  ==============================================  =====
0–6                    7        joint positions q                               rad
7–13                   7        joint velocities q̇                              rad/s
14–16                  3        end-effector (site ``ee``) position p           m
17–19                  3        goal − p                                        m
20 + 6k … 22 + 6k      3        centre of human sphere k − p                    m
23 + 6k … 25 + 6k      3        velocity of human sphere k                      m/s
last 3                 3        measured push force (0 if none or unmeasured)   N
=====================  =======  ==============================================  =====

Reward: ``reward_distance + reward_control + reward_success + reward_progress +
reward_precision`` (each in ``info``): −w_d ‖p − goal‖, −w_u ‖a‖²/n (n the action size),
+w_s while ‖p − goal‖ < ``goal_tolerance``, w_p times the speed (m/s) at which
‖p − goal‖ fell over the env step (w_p = ``weight_progress``, default 0; in s/m), and
w_r (1 − tanh(‖p − goal‖ / ``goal_tolerance``)) (w_r = ``weight_precision``, default 0):
a term whose slope is steepest at the goal, so that a policy gains by going to its centre
rather than resting at the edge of the tolerance (where ``reward_success`` is flat).
Episodes last ``episode_seconds`` (default 10 s) and end by truncation only.

Safety telemetry in ``info`` after every step (over the physics steps of that env step):
``cost`` (1.0 if any human sphere contained a protected robot point, else 0.0),
``min_distance`` (smallest point-to-sphere-surface clearance, m, negative inside),
``h_max`` (largest true constraint value: spheres, joint position and velocity limits,
table), ``violations`` (physics steps with a human sphere violated),
``limit_violations`` (physics steps with a joint or table limit violated),
``first_violation_substep`` (index of the first physics step of this env step with any
violation, −1 if none),
``tau_applied`` and ``tau_nominal`` (last physics step, N·m), ``push_force`` (N).
Also in ``info``: ``action_clipped`` (see the action space), ``goal_distance`` (m) and
``time`` (s).

Rendering: ``render_mode="rgb_array"`` works headless with ``MUJOCO_GL=egl`` (or
``osmesa`` with Debian's libosmesa6); human spheres are translucent red, the goal green,
an active push an orange arrow.
"""

from __future__ import annotations

import dataclasses
import os
import re
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco.mujoco_env import MujocoEnv
from numpy.typing import ArrayLike, NDArray

from safe_invariance_env.constraints.base import Constraint
from safe_invariance_env.constraints.sphere import MovingSpheres
from safe_invariance_env.core.validation import (
    FieldCheck,
    InvalidInputError,
    require_type,
    require_vector,
)
from safe_invariance_env.envs.human import HumanConfig, MinimumJerkHuman, ReplayHuman
from safe_invariance_env.envs.panda_actions import ActionCommand
from safe_invariance_env.envs.panda_constraints import panda_shield_constraints
from safe_invariance_env.envs.panda_loop import PandaLoop
from safe_invariance_env.envs.panda_markers import Markers
from safe_invariance_env.envs.plant import DelayLine, PerturbedPlant, PlantPerturbation, StateError
from safe_invariance_env.envs.pushes import PushConfig, PushProcess
from safe_invariance_env.errors import ResetNeededError
from safe_invariance_env.robots.mujoco_model import MujocoRobotModel, compute_gravity, copy_model
from safe_invariance_env.robots.panda import PANDA_EE_SITE, PANDA_HOME, PANDA_XML, panda_limits
from safe_invariance_env.shield.backends import kernels_of, use_compiled
from safe_invariance_env.shield.model_error import ModelError
from safe_invariance_env.type_aliases import FloatArray
from safe_invariance_env.wrappers.stepping import (
    JointMotors,
    ShieldLoop,
    TorqueFilter,
    physics_step,
)

_PANDA_KERNELS = ("safe_invariance_env.envs.panda_kernels", "env_substeps")
_LOOP_KERNELS = ("safe_invariance_env.wrappers.shield_loop_kernels", "humans_within_bounds")
"""The compiled kernels this module runs (``compiled_module``)."""

_EULER = int(mujoco.mjtIntegrator.mjINT_EULER)
#: The compiled env step links the C library's clock_gettime (POSIX) for the solve time.
_POSIX_CLOCK = hasattr(time, "clock_gettime")
#: What an action means: a torque (÷ τ_max), a joint-velocity command (÷ q̇_max) or an
#: end-effector velocity command (÷ ``ee_speed``, 3-D).
ACTIONS = ("torque", "joint_velocity", "ee_velocity")
#: The reward's weights (see the module docstring), each any finite number.
WEIGHTS = (
    "weight_distance",
    "weight_control",
    "weight_success",
    "weight_progress",
    "weight_precision",
)

#: Robot points kept out of the human spheres and above the table, by default.
PROTECTED_POINTS = ("link3", "link4", "link5", "link6", "link7", "hand", "ee")
#: The protected points the shield keeps inside the human-free cylinder (see
#: ``PandaHumanEnv.shield_constraints``): the upper arm's, the slowest to evade a human.
RETREAT_POINTS = ("link3", "link4")


@dataclasses.dataclass(frozen=True)
class PandaHumanConfig:
    """Every knob of PandaHuman-v0 (``gym.make`` keyword arguments of the same names).

    ``human`` and ``pushes`` take dicts of :class:`HumanConfig` / :class:`PushConfig`
    fields. Units: s, m, N·m.
    """

    frame_skip: int = 20
    episode_seconds: float = 10.0
    gravity_compensation: bool = True
    action: str = "torque"
    joint_speed_fraction: float = 0.5
    shield_speed_fraction: float = 0.8
    shield_joint_room: float = 0.2
    ee_speed: float = 0.5
    null_space_gain: float = 2.0
    goal_low: tuple[float, float, float] = (0.3, -0.5, 0.15)
    goal_high: tuple[float, float, float] = (0.7, 0.5, 0.7)
    goal_tolerance: float = 0.05
    conflict_probability: float = 0.3
    initial_joint_noise: float = 0.1
    initial_clearance: float = 0.2
    protected_points: tuple[str, ...] = PROTECTED_POINTS
    retreat_points: tuple[str, ...] | None = None
    table_height: float = 0.0
    weight_distance: float = 1.0
    weight_control: float = 0.1
    weight_success: float = 1.0
    weight_progress: float = 0.0
    weight_precision: float = 0.0
    human: HumanConfig = dataclasses.field(default_factory=HumanConfig)
    pushes: PushConfig = dataclasses.field(default_factory=PushConfig)
    human_csv: str | os.PathLike[str] | None = None
    plant_perturbation: PlantPerturbation = dataclasses.field(default_factory=PlantPerturbation)
    actuation_delay: int = 0
    state_error: StateError = dataclasses.field(default_factory=StateError)

    def __post_init__(self) -> None:
        check = FieldCheck(self)
        check.integer("frame_skip", low=1)
        check.integer("actuation_delay", low=0)
        check.real("episode_seconds", low=0.0, low_open=True, unit="s")
        check.boolean("gravity_compensation")
        if self.action not in ACTIONS:
            raise InvalidInputError(f"action: expected one of {ACTIONS}, got {self.action!r}")
        check.real("joint_speed_fraction", low=0.0, low_open=True, high=1.0)
        check.real("shield_speed_fraction", low=0.0, low_open=True, high=1.0)
        check.real("shield_joint_room", low=0.0, high=0.5, unit="rad")
        check.real("ee_speed", low=0.0, low_open=True, unit="m/s")
        check.real("null_space_gain", low=0.0, unit="1/s")
        goal_low = check.vector("goal_low", 3, unit="m")
        goal_high = check.vector("goal_high", 3, unit="m")
        if not (np.asarray(goal_low) < np.asarray(goal_high)).all():
            raise InvalidInputError(
                f"goal_low/goal_high: expected low < high, got {goal_low}, {goal_high}"
            )
        check.real("goal_tolerance", low=0.0, unit="m")
        check.real("conflict_probability", low=0.0, high=1.0)
        check.real("initial_joint_noise", low=0.0, unit="rad")
        check.real("initial_clearance", low=0.0, unit="m")
        check.names("protected_points", "robot points")
        check.real("table_height", unit="m")
        for weight in WEIGHTS:
            check.real(weight)
        if self.weight_precision != 0 and self.goal_tolerance == 0:
            raise InvalidInputError(
                "weight_precision: the precision term's scale is goal_tolerance; expected "
                f"goal_tolerance > 0 m with weight_precision != 0, got {self.goal_tolerance}"
            )
        require_type(self.human, "human", HumanConfig, "a dict of HumanConfig fields")
        require_type(self.pushes, "pushes", PushConfig, "a dict of PushConfig fields")
        require_type(
            self.plant_perturbation,
            "plant_perturbation",
            PlantPerturbation,
            "a dict of PlantPerturbation fields (mass, inertia, motor_constant, coulomb, viscous)",
        )
        require_type(self.state_error, "state_error", StateError, "a dict of StateError fields")
        if self.retreat_points is None:  # the default: links 3 and 4 where protected
            retreat = tuple(p for p in RETREAT_POINTS if p in self.protected_points)
            object.__setattr__(self, "retreat_points", retreat)
        elif isinstance(self.retreat_points, list | tuple) and not self.retreat_points:
            object.__setattr__(self, "retreat_points", ())
        else:
            retreat = check.names("retreat_points", "protected points")
            outside = sorted(set(retreat) - set(self.protected_points))
            if outside:
                raise InvalidInputError(
                    f"retreat_points: expected protected points {list(self.protected_points)}, "
                    f"got {outside} among them"
                )
            if set(retreat) == set(self.protected_points):  # the spheres' rows declare P5″
                raise InvalidInputError(
                    "retreat_points: expected some protected point left outside them (its "
                    f"sphere rows carry the free-cylinder premise), got all of {list(retreat)}"
                )
        if self.retreat_points and self.human.keep_out_radius <= 0.0:
            raise InvalidInputError(
                "retreat_points: the points retreat into the human's keep-out cylinder; "
                f"expected human.keep_out_radius > 0 m, got {self.human.keep_out_radius}"
            )
        require_type(
            self.human_csv, "human_csv", (str, os.PathLike, type(None)), "a CSV path or None"
        )

    @classmethod
    def from_options(
        cls,
        options: Mapping[str, Any],
        push_defaults: Mapping[str, Any] | None = None,
        env_id: str = "PandaHuman-v0",
    ) -> PandaHumanConfig:
        """Build from ``gym.make``-style keyword arguments; unknown names are errors.
        ``push_defaults``: :class:`PushConfig` fields that ``pushes`` given as a dict (or
        left out) starts from, the env version's own."""
        valid = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(options) - valid)
        if unknown:
            raise InvalidInputError(
                f"{env_id}: unknown option(s) {unknown}; valid options: {sorted(valid)}"
            )
        values = dict(options)
        if push_defaults and (
            values.get("pushes") is None or isinstance(values["pushes"], Mapping)
        ):
            values["pushes"] = {**push_defaults, **(values.get("pushes") or {})}
        for key, kind in (
            ("human", HumanConfig),
            ("pushes", PushConfig),
            ("plant_perturbation", PlantPerturbation),
            ("state_error", StateError),
        ):
            if isinstance(values.get(key), Mapping):
                values[key] = _sub_config(kind, key, values[key])
        return cls(**values)


def _sub_config(kind: type, name: str, options: Mapping[str, Any]) -> Any:
    valid = {f.name for f in dataclasses.fields(kind)}
    unknown = sorted(set(options) - valid)
    if unknown:
        raise InvalidInputError(f"{name}: unknown option(s) {unknown}; valid: {sorted(valid)}")
    return kind(**options)


class PandaHumanEnv(MujocoEnv):
    """See the module docstring for spaces, reward and telemetry."""

    #: The env reports its own true constraints in ``info`` (the Shieldable protocol).
    reports_safety = True
    #: This version's id, and the PushConfig fields its pushes start from.
    env_id = "PandaHuman-v0"
    push_defaults: Mapping[str, Any] = MappingProxyType({})
    #: The measured |τ_ext,j| (N·m) the design is certified to carry (Shieldable); v0: none.
    external_torque_budget: tuple[float, ...] | None = None
    metadata: dict[str, Any] = {  # noqa: RUF012 (Gymnasium's Env declares it so)
        "render_modes": ["human", "rgb_array", "depth_array"],
        "render_fps": 50,
    }

    def __init__(
        self, render_mode: str | None = None, width: int = 480, height: int = 480, **options: Any
    ) -> None:
        modes = self.metadata["render_modes"]
        if render_mode is not None and render_mode not in modes:
            raise InvalidInputError(
                f"render_mode: expected None or one of {modes}, got {render_mode!r}"
            )
        self.config = PandaHumanConfig.from_options(options, self.push_defaults, self.env_id)
        self.limits = panda_limits()
        self.torque_filter: TorqueFilter | None = None
        spheres = len(self.config.human.radii)
        self.metadata = {
            **self.metadata,
            "render_fps": round(1.0 / (0.001 * self.config.frame_skip)),
        }
        observation_space = spaces.Box(-np.inf, np.inf, (23 + 6 * spheres,), np.float32)
        super().__init__(
            str(PANDA_XML),
            self.config.frame_skip,
            observation_space,
            render_mode=render_mode,
            width=width,
            height=height,
            default_camera_config={
                "distance": 2.6,
                "azimuth": 135.0,
                "elevation": -25.0,
                "lookat": np.array([0.3, 0.0, 0.4]),  # type: ignore[dict-item]  # as Gymnasium's
            },
        )
        self._action_size = 3 if self.config.action == "ee_velocity" else 7
        self.action_space = spaces.Box(-1.0, 1.0, (self._action_size,), np.float32)
        self._setup_indices()
        self.joint_motors = JointMotors.of(self.model, self.limits.names)
        self._substeps = _SubstepTelemetry()
        # The plant drawn per episode (None: the plant is the model); the env's own
        # controllers (gravity compensation, the velocity actions) and the shield's default
        # model keep the nominal one.
        perturbation = self.config.plant_perturbation
        self.plant: PerturbedPlant | None = None
        self.nominal_model = self.model
        if perturbation.active:
            self.nominal_model = copy_model(self.model)
            self.plant = PerturbedPlant(self.model, perturbation, np.arange(7))
        delay = self.config.actuation_delay
        self.delay = DelayLine(delay, 7) if delay else None
        #: The physics steps the motors apply a torque late (Shieldable: a shield refuses > 0).
        self.actuation_delay = delay
        self._sensor_rng: np.random.Generator | None = None
        self._gravity_data = mujoco.MjData(self.nominal_model)
        self._jac = np.zeros((3, self.model.nv))
        self._commands = ActionCommand(self)
        self._compiled = use_compiled()
        self._setup_kernel_inputs()
        self._views_of = (0, 0)
        self.shield_loop: ShieldLoop | None = None
        self.human: MinimumJerkHuman | ReplayHuman | None = None
        self.pushes: PushProcess | None = None
        self.goal = np.zeros(3)

    # -- model -----------------------------------------------------------------------------

    def _initialize_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        model = mujoco.MjModel.from_xml_string(scene_xml(self.config.human.radii))
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        return model, mujoco.MjData(model)

    def _setup_indices(self) -> None:
        m = self.model
        names = {m.body(i).name for i in range(m.nbody)} | {m.site(i).name for i in range(m.nsite)}
        for point in self.config.protected_points:
            if point not in names:
                raise InvalidInputError(
                    f"protected_points: unknown point {point!r}; valid points: {sorted(names)}"
                )
        self._push_bodies = {}
        for body in self.config.pushes.bodies:
            body_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
            if body_id < 0:
                raise InvalidInputError(f"pushes.bodies: unknown link {body!r}")
            self._push_bodies[body] = body_id
        self._ee_site = m.site(PANDA_EE_SITE).id
        sites = {m.site(i).name: i for i in range(m.nsite)}
        points = self.config.protected_points
        self._site_rows = np.array([k for k, p in enumerate(points) if p in sites], dtype=int)
        self._site_ids = np.array([sites[p] for p in points if p in sites], dtype=int)
        self._body_rows = np.array([k for k, p in enumerate(points) if p not in sites], dtype=int)
        self._body_ids = np.array([m.body(p).id for p in points if p not in sites], dtype=int)
        self._positions = np.empty((len(points), 3))
        self._markers = Markers(m, len(self.config.human.radii))
        self._radii = np.array(self.config.human.radii, dtype=float)
        # The shield copies the radii when it is built: the env's own must not change under it.
        self._radii.setflags(write=False)

    def _setup_kernel_inputs(self) -> None:
        """The constants the compiled ``_safety`` reads."""
        m = self.model
        points = self.config.protected_points
        sites = {m.site(i).name: i for i in range(m.nsite)}
        self._point_site = np.array([p in sites for p in points], dtype=np.int64)
        self._point_id = np.array(
            [sites[p] if p in sites else m.body(p).id for p in points], dtype=np.int64
        )
        limits = self.limits
        self._limit_table = np.stack(
            [limits.position_lower, limits.position_upper, limits.velocity]
        ).astype(np.float64)
        self._loop = PandaLoop(self) if self._compiled else None

    def _kernel_views(self) -> tuple[np.ndarray, ...]:
        """(site_xpos, xpos, qpos, qvel) of the live MjData, the scratch data's (qpos, qvel)
        and (mjModel*, scratch mjData*) for the kernels, made again whenever the MjData
        objects are new ones (a copied or unpickled env must not reach the old ones)."""
        data, g = self.data, self._gravity_data
        if self._views_of != (data._address, g._address):
            handles = np.array([self.model._address, g._address], dtype=np.uint64)
            self._views = (data.site_xpos, data.xpos, data.qpos, data.qvel, g.qpos, g.qvel, handles)
            self._views_of = (data._address, g._address)
        return self._views

    # -- dynamics pieces used by the loop and by shields ------------------------------------

    @property
    def time(self) -> float:
        """Simulation time in s."""
        return float(self.data.time)

    @property
    def human_radii(self) -> FloatArray:
        """Radius of each human sphere, m (read-only: set ``human.radii`` when making the env)."""
        return self._radii

    def human_state(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(c, ċ, c̈) of the human spheres at time t, each (S, 3)."""
        assert self.human is not None, "call reset() first"
        return self.human(t)

    def gravity_torque(self) -> FloatArray:
        """g(q) at the current joint positions, N·m (on a scratch MjData: the live one is
        not touched)."""
        if not self._compiled or self.plant is not None:
            return compute_gravity(self.nominal_model, self._gravity_data, self.data.qpos)
        out = np.empty(self.model.nv)
        _, _, qpos, _, scratch_qpos, scratch_qvel, handles = self._kernel_views()
        kernels_of(*_PANDA_KERNELS).gravity_torque(handles, qpos, scratch_qpos, scratch_qvel, out)
        return out

    def ready_to_step(self) -> bool:
        """Whether ``step()`` may be called (a ``reset()`` has placed the human)."""
        return self.human is not None

    def compiled_step_for(
        self, spheres: Sequence[MovingSpheres], monitored: Sequence[MovingSpheres]
    ) -> int | None:
        """The human's sphere count if every sphere constraint is the human's
        (:meth:`human_state`, one centre per human sphere), which this env's compiled env
        step evaluates itself; None when the env runs the numpy code or a sphere is not."""
        count = len(self._radii)
        ours = all(
            c.centers == self.human_state and c.radii.shape == (count,)
            for c in (*spheres, *monitored)
        )
        return count if self._compiled and ours else None

    def robot_model(self) -> MujocoRobotModel:
        """The shield's model of the arm: this env's MjModel restricted to the 7 joints —
        with ``plant_perturbation``, the nominal MjModel (not the episode's plant)."""
        return MujocoRobotModel(
            self.nominal_model,
            joints=self.limits.names,
            data=None if self.plant is None else self.data,  # the other dofs: the plant's
        )

    @property
    def model_error(self) -> ModelError | None:
        """The bounds of ``plant_perturbation`` (Shieldable; None without one): a shield on
        this env takes them unless its settings give a ``model_error``."""
        perturbation = self.config.plant_perturbation
        return perturbation.model_error() if perturbation.active else None

    def shield_constraints(
        self, margin: float = 1e-3, joint_margin: float = 0.02, speed_margin: float = 0.01
    ) -> list[Constraint]:
        """Default shield constraints (:func:`~.panda_constraints.panda_shield_constraints`):
        human spheres, table, joint and speed limits, and the retreat cylinder; ``margin``
        (m), ``joint_margin`` (rad), ``speed_margin`` (rad/s)."""
        return panda_shield_constraints(self, margin, joint_margin, speed_margin)

    def protected_positions(self) -> FloatArray:
        """Positions (P, 3) of the protected robot points from the current kinematics."""
        positions = self._positions
        positions[self._site_rows] = self.data.site_xpos[self._site_ids]
        positions[self._body_rows] = self.data.xpos[self._body_ids]
        return positions.copy()

    # -- gym API ------------------------------------------------------------------------------

    def set_state(self, qpos: ArrayLike, qvel: ArrayLike) -> None:
        """Gymnasium's ``set_state`` with the state checked first: ``qpos`` (nq,) and
        ``qvel`` (nv,) of finite numbers, else :class:`InvalidInputError` naming the field."""
        super().set_state(
            require_vector(qpos, "set_state qpos", self.model.nq, unit="rad or m"),
            require_vector(qvel, "set_state qvel", self.model.nv, unit="rad/s or m/s"),
        )

    def reset_model(self) -> NDArray[np.float32]:  # type: ignore[override]  # float32 space
        rng = self.np_random
        config = self.config
        noise = rng.uniform(-config.initial_joint_noise, config.initial_joint_noise, 7)
        q = np.clip(
            PANDA_HOME + noise, self.limits.position_lower + 0.05, self.limits.position_upper - 0.05
        )
        self.set_state(q, np.zeros(7))
        self.goal = rng.uniform(config.goal_low, config.goal_high)
        points = self.protected_positions()
        if config.human_csv is not None:
            self.human = ReplayHuman(
                Path(config.human_csv),
                config.human.radii,
                config.human.offsets,
                max_speed=config.human.peak_speed,
                max_acceleration=config.human.max_acceleration,
            )
        else:
            self.human = self._clear_start(points, rng)
            if rng.random() < config.conflict_probability:
                ee = self.data.site_xpos[self._ee_site]
                self.human.head_for(0.5 * (ee + self.goal))
        self.pushes = PushProcess(config.pushes, rng)
        self._push_force = np.zeros(3)
        self._tau_ext = np.zeros(7)
        # drawn last at reset: the goal and the human's start are the same seed's without it
        # (the human's later segments and the pushes draw from rng during the episode)
        self.plant_drawn = None if self.plant is None else self.plant.draw(rng)
        if self.delay is not None:
            self.delay.reset()
        # the sensors' noise: a stream of its own (spawning consumes nothing of rng's)
        self._sensor_rng = rng.spawn(1)[0] if config.state_error.velocity else None
        self._place_markers(0.0)
        return self._observation()

    def _clear_start(self, points: FloatArray, rng: np.random.Generator) -> MinimumJerkHuman:
        """A human whose spheres start at least ``initial_clearance`` from every point."""
        config = self.config
        for _ in range(200):
            human = MinimumJerkHuman(config.human, rng)
            centers = human(0.0)[0]
            gap = np.linalg.norm(points[:, None] - centers[None], axis=2) - self._radii
            if gap.min() >= config.initial_clearance:
                return human
        raise InvalidInputError(
            "human: could not place the spheres clear of the robot at reset; "
            "reduce the radii or initial_clearance, or enlarge the workspace"
        )

    def step(  # type: ignore[override]  # a float32 observation space, Gymnasium's float64
        self, action: ArrayLike
    ) -> tuple[NDArray[np.float32], float, bool, bool, dict]:
        if self.human is None:
            raise ResetNeededError(f"{self.env_id}: step() before reset(); call reset() first")
        requested = require_vector(action, "action", self._action_size)
        a = np.clip(requested, -1.0, 1.0)
        self._substeps = _SubstepTelemetry()
        before = float(np.linalg.norm(self.data.site_xpos[self._ee_site] - self.goal))
        self.do_simulation(self._commands.torque(a), self.frame_skip)
        data, substeps = self.data, self._substeps
        self._place_markers(float(data.time))
        observation = self._observation()
        ee = data.site_xpos[self._ee_site]
        distance = float(np.linalg.norm(ee - self.goal))
        approach_speed = (before - distance) / self.dt
        terms = {
            "reward_distance": -self.config.weight_distance * distance,
            "reward_control": -self.config.weight_control * float(a @ a) / a.size,
            "reward_success": self.config.weight_success
            * float(distance < self.config.goal_tolerance),
            "reward_progress": self.config.weight_progress * approach_speed,
            "reward_precision": self._precision_reward(distance),
        }
        reward = float(sum(terms.values()))
        truncated = bool(data.time >= self.config.episode_seconds - 1e-9)
        info = {
            **terms,
            "cost": float(substeps.violations > 0),
            "min_distance": float(substeps.min_distance),
            "h_max": float(substeps.h_max),
            "violations": int(substeps.violations),
            "limit_violations": int(substeps.limit_violations),
            "first_violation_substep": substeps.first_violation,
            "tau_applied": substeps.tau_applied,
            "tau_nominal": substeps.tau_nominal,
            "push_force": self._push_force.copy(),
            "goal_distance": distance,
            "time": float(data.time),
            "action_clipped": bool((a != requested).any()),
        }
        if self.render_mode == "human":
            self.render()
        return observation, reward, False, truncated, info

    def _precision_reward(self, distance: float) -> float:
        """w_r (1 − tanh(d / goal_tolerance)); 0 when w_r = 0 (goal_tolerance may be 0 then)."""
        weight = self.config.weight_precision
        if weight == 0.0:
            return 0.0
        return weight * (1.0 - float(np.tanh(distance / self.config.goal_tolerance)))

    def _step_mujoco_simulation(self, ctrl: FloatArray, n_frames: int) -> None:
        """``n_frames`` physics steps from the action torque ``ctrl`` = a ⊙ τ_max (N·m).

        Per step: τ_nominal = ctrl (+ g(q)), :func:`physics_step` with this env's push,
        then the safety telemetry of the state it reached. Two implementations of that
        loop, chosen per env step:

        * compiled (``envs.panda_kernels.env_substeps``, Python once per env step) when
          everything in it is compiled: the env's kernels (numba, not
          ``SAFE_INVARIANCE_BACKEND=numpy``, a POSIX C library for the solve-time clock), a
          :class:`MinimumJerkHuman`, an Euler model, and either no torque filter or the
          one whose :class:`ShieldLoop` is ``shield_loop`` (an ``InvarianceShield`` on
          the compiled backend with only compiled constraints on this env's human); the
          push process, the human's new segments and an infeasible shield step still run
          in Python, when they occur;
        * otherwise the Python loop below (the numpy reference, ``ReplayHuman``, another
          torque filter, a ``FunctionConstraint``, ...).

        Both give bitwise the same physics and telemetry (``tests/test_compiled_loop.py``).
        """
        shield_loop = self._compiled_loop_shield()
        if shield_loop is not False:
            assert self._loop is not None
            self._loop.run(ctrl, n_frames, shield_loop)
            return
        m, data, substeps = self.model, self.data, self._substeps
        gravity = self.config.gravity_compensation
        for substep in range(n_frames):
            tau_nominal = ctrl + self.gravity_torque() if gravity else ctrl
            physics_step(
                m,
                data,
                tau_nominal,
                self.joint_motors,
                self.torque_filter,
                self._apply_push,
                self._motors if self.plant is not None or self.delay is not None else None,
            )
            mujoco.mj_kinematics(m, data)  # the state after the step, for the telemetry
            substeps.add(substep, *self._safety(float(data.time)))
            substeps.tau_nominal = tau_nominal
        substeps.tau_applied = data.actuator_force.copy()

    def _motors(self, tau: FloatArray, data: mujoco.MjData) -> FloatArray:
        """What the motors apply for the commanded τ (N·m): late by ``actuation_delay``
        physics steps, and as the episode's perturbed plant's motors."""
        if self.delay is not None:
            tau = self.delay(tau)
        return tau if self.plant is None else self.plant.applied(tau, data)

    def _compiled_loop_shield(self) -> ShieldLoop | Literal[False] | None:
        """The shield part of the compiled loop (None: unshielded), or False if this env
        step must run the Python loop (see :meth:`_step_mujoco_simulation`)."""
        if not (
            self._compiled
            and _POSIX_CLOCK
            and type(self.human) is MinimumJerkHuman
            and self.model.opt.integrator == _EULER
            and self.plant is None
            and self.delay is None
        ):
            return False
        if self.torque_filter is None:
            return None
        loop = self.shield_loop
        if loop is None or loop.torque_filter != self.torque_filter:
            return False
        return loop

    def _apply_push(self) -> FloatArray:
        """Apply this physics step's push; returns the measured joint torque Jᵀf (N·m).

        Runs after ``mj_step1``, whose Jacobians it uses; ``mj_step2`` applies the force.
        """
        assert self.pushes is not None
        data = self.data
        data.xfrc_applied[:] = 0.0
        force = self.pushes.force(float(data.time))
        self._tau_ext = np.zeros(7)
        if force is None:
            self._push_force = np.zeros(3)
            return self._tau_ext
        body = self._push_bodies[self.pushes.body]
        data.xfrc_applied[body, :3] = force
        self._push_force = force
        if self.config.pushes.measured:  # F/T sensor → measured external joint torque Jᵀf
            mujoco.mj_jac(self.model, data, self._jac, None, data.xipos[body], body)
            if self._compiled:  # the compiled loop's sum, so both loops agree bitwise
                kernels_of(*_PANDA_KERNELS).joint_torque_of_force(self._jac, force, self._tau_ext)
            else:
                self._tau_ext = self._jac.T @ force
        return self._tau_ext

    def _safety(self, t: float) -> tuple[float, float]:
        """Clearance to the human spheres (m) and the largest joint/table constraint value."""
        if not self._compiled:
            return self._safety_numpy(t)
        site_xpos, xpos, qpos, qvel, *_ = self._kernel_views()
        return kernels_of(*_PANDA_KERNELS).safety(
            site_xpos,
            xpos,
            self._point_site,
            self._point_id,
            self.human_state(t)[0],
            self._radii,
            qpos,
            qvel,
            self._limit_table,
            float(self.config.table_height),
        )

    def _safety_numpy(self, t: float) -> tuple[float, float]:
        """:meth:`_safety` in numpy (the reference of the compiled kernel)."""
        points = self.protected_positions()
        delta = points[:, None] - self.human_state(t)[0]
        clearance = float((np.sqrt((delta * delta).sum(axis=2)) - self._radii).min())
        q, qdot = self.data.qpos, self.data.qvel
        limits = self.limits
        h_limits = max(
            float(np.maximum(q - limits.position_upper, limits.position_lower - q).max()),
            float((np.abs(qdot) - limits.velocity).max()),
            self.config.table_height - float(points[:, 2].min()),
        )
        return clearance, h_limits

    def _observation(self) -> NDArray[np.float32]:
        data = self.data
        ee = data.site_xpos[self._ee_site]
        centers, velocities, _ = self.human_state(float(data.time))
        force = self._push_force if self.config.pushes.measured else np.zeros(3)
        q, qdot = data.qpos, data.qvel
        if not self.config.state_error.exact:
            q, qdot = self.config.state_error.observed(q, qdot, self._sensor_rng)
        parts = [q, qdot, ee, self.goal - ee]
        for center, velocity in zip(centers, velocities, strict=True):
            parts += [center - ee, velocity]
        parts.append(force)
        return np.concatenate(parts).astype(np.float32)

    def _place_markers(self, t: float) -> None:
        pushed = None if self.pushes is None else int(self._push_bodies[self.pushes.body])
        self._markers.place(self.data, self.human_state(t)[0], self.goal, self._push_force, pushed)


@dataclasses.dataclass
class _SubstepTelemetry:
    """Safety over the physics steps of one env step (see the module docstring)."""

    min_distance: float = np.inf
    h_max: float = -np.inf
    violations: int = 0
    limit_violations: int = 0
    first_violation: int = -1
    tau_nominal: FloatArray = dataclasses.field(default_factory=lambda: np.zeros(7))
    tau_applied: FloatArray = dataclasses.field(default_factory=lambda: np.zeros(7))

    def add(self, substep: int, clearance: float, h_limits: float) -> None:
        """One physics step's clearance (m) and largest joint/table constraint value."""
        self.min_distance = min(self.min_distance, clearance)
        self.h_max = max(self.h_max, -clearance, h_limits)
        self.violations += clearance < 0.0
        self.limit_violations += h_limits > 0.0
        if self.first_violation < 0 and (clearance < 0.0 or h_limits > 0.0):
            self.first_violation = substep


def scene_xml(radii: tuple[float, ...]) -> str:
    """The Panda MJCF with a table, floor, light, goal marker, human spheres and push arrow."""
    robot = PANDA_XML.read_text()
    humans = "\n".join(
        f'    <body name="human{k}" mocap="true" pos="1 1 1"><geom name="human{k}" type="sphere" '
        f'size="{r}" contype="0" conaffinity="0" rgba="0.9 0.2 0.2 0.3"/></body>'
        for k, r in enumerate(radii)
    )
    scene = f"""
    <light name="top" pos="0 0 3" dir="0 0 -1" diffuse="0.8 0.8 0.8"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" rgba="0.85 0.85 0.8 1"
          contype="0" conaffinity="0"/>
    <geom name="table" type="box" pos="0.3 0 -0.02" size="0.9 0.9 0.02" rgba="0.6 0.45 0.3 1"
          contype="0" conaffinity="0"/>
    <body name="goal" mocap="true" pos="0.5 0 0.4"><geom name="goal" type="sphere" size="0.03"
          contype="0" conaffinity="0" rgba="0.1 0.8 0.2 0.8"/></body>
    <body name="push_arrow" mocap="true" pos="0 0 -2"><geom name="push_arrow" type="capsule"
          fromto="0 0 0 0 0 0.15" size="0.01" contype="0" conaffinity="0"
          rgba="1 0.5 0 0"/></body>
{humans}
"""
    return re.sub(r"<worldbody>", "<worldbody>" + scene, robot, count=1)


#: PandaHuman-v1's push budget T (N·m per joint) for its default shield design:
#: ``evaluation.braking_budget.certified_push`` on the default arm (20 000 configurations;
#: 200 000 drawn for the retreat cylinder's edge, seeds 0–2, joint 2's smallest spare
#: 5.92 N·m), rounded down (docs/guarantee.md, P4).
V1_EXTERNAL_TORQUE_BUDGET = (87.0, 5.0, 56.0, 63.0, 8.9, 9.1, 11.9)
#: PandaHuman-v1's push peak range (N) on the hand: within T at every configuration, since
#: max_q ‖J_hand[:, 2]‖ = 0.857 m and 5.5 N × 0.857 m < 5 N·m.
V1_PUSH_MAGNITUDE = (2.0, 5.5)


class PandaHumanV1Env(PandaHumanEnv):
    """``SafeInvariance/PandaHuman-v1``: PandaHuman-v0 whose pushes stay within what the
    torque box is certified to carry beside the shield's rows (peaks of
    :data:`V1_PUSH_MAGNITUDE` N on the hand), and which declares that budget,
    :data:`V1_EXTERNAL_TORQUE_BUDGET`, to the shield: a measured push beyond it (e.g.
    ``pushes={"magnitude": (10, 40)}``, v0's range, as a stress scenario) is the premise
    break ``"external_torque_budget"``. The budget is that of the default shield design
    (``shield_speed_fraction``, ``retreat_points``); for another, compute one with
    ``certified_push`` and pass it as the shield's ``external_torque_budget``."""

    env_id = "PandaHuman-v1"
    push_defaults = MappingProxyType({"magnitude": V1_PUSH_MAGNITUDE})
    external_torque_budget = V1_EXTERNAL_TORQUE_BUDGET
