"""The benchmark's robots and constraint sets: the Panda of PandaHuman-v1 and a 2-DOF arm.

Row counts on the Panda (7 protected points, the env's moving human sphere):

* 1: the human sphere around the end effector;
* 10: the human sphere around the 7 points and the table for hand, ee and link7;
* 50: the env's 42 default rows (human sphere and table for 7 points, joint position and
  velocity limits) plus a wall at x = 1 m for the 7 points and the end-effector speed;
* 400: the 50-row set (less the wall) plus 51 static spheres (r = 0.08 m, scattered in a
  shell 0.9–1.3 m from the base, at the edge of the reach) around each of the 7 points.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from safe_invariance_env.bench.timing import clock
from safe_invariance_env.constraints import (
    CartesianSpeedLimit,
    Constraint,
    HalfSpaces,
    MovingSpheres,
)
from safe_invariance_env.constraints.sphere import static_centers
from safe_invariance_env.envs.panda_human import PandaHumanEnv
from safe_invariance_env.errors import InvalidInputError
from safe_invariance_env.robots.mujoco_model import MujocoRobotModel
from safe_invariance_env.shield.torque_shield import ShieldStep, TorqueShield
from safe_invariance_env.wrappers.stepping import PHYSICS_STEP_PLANT, JointMotors, physics_step

FloatArray = NDArray[np.float64]

TWO_LINK_XML: Path = Path(
    str(resources.files("safe_invariance_env.robots") / "assets" / "two_link.xml")
)
ROW_COUNTS = (1, 10, 50, 400)
#: Static sphere count per point in the 400-row set: 42 + 1 + 7 · 51 = 400.
_CLOUD_SPHERES = 51


def panda_constraints(env: PandaHumanEnv, rows: int, margin: float = 1e-3) -> list[Constraint]:
    """A constraint set with exactly ``rows`` rows on the env's Panda (see module doc)."""
    points = env.config.protected_points
    radii = env.human_radii + margin
    human = MovingSpheres(points, env.human_state, radii)
    table = -(env.config.table_height + margin)
    if rows == 1:
        chosen: list[Constraint] = [MovingSpheres(["ee"], env.human_state, radii)]
    elif rows == 10:
        chosen = [human, HalfSpaces(["link7", "hand", "ee"], [0.0, 0.0, -1.0], table)]
    elif rows in (50, 400):
        chosen = [*env.shield_constraints(margin), CartesianSpeedLimit("ee", 1.5)]
        if rows == 50:
            chosen.append(HalfSpaces(points, [1.0, 0.0, 0.0], 1.0))
        else:
            chosen.append(MovingSpheres(points, static_centers(_cloud()), [0.08] * _CLOUD_SPHERES))
    else:
        raise InvalidInputError(f"rows: expected one of {ROW_COUNTS}, got {rows}")
    count = sum(len(c.labels) for c in chosen)
    assert count == rows, f"{rows}-row set has {count} rows"
    return chosen


def _cloud() -> FloatArray:
    rng = np.random.default_rng(7)
    direction = rng.normal(size=(_CLOUD_SPHERES, 3))
    direction[:, 2] = np.abs(direction[:, 2])  # above the table
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return direction * rng.uniform(0.9, 1.3, (_CLOUD_SPHERES, 1)) + [0.0, 0.0, 0.3]


def panda_shield(
    env: PandaHumanEnv, constraints: Sequence[Constraint], solver: str, backend: str | None = None
) -> TorqueShield:
    """The shield InvarianceShield builds for PandaHuman, with other constraints/solver/backend."""
    tau_max = env.limits.torque
    return TorqueShield(
        env.robot_model(),
        constraints,
        tau_min=-tau_max,
        tau_max=tau_max,
        dt=float(env.model.opt.timestep),
        solver=solver,
        plant=PHYSICS_STEP_PLANT,
        backend=backend,
    )


@dataclass
class BareArm:
    """A MuJoCo arm without an env: model, data, robot model and torque limits."""

    model: mujoco.MjModel
    data: mujoco.MjData
    robot: MujocoRobotModel
    tau_max: FloatArray
    tip: str

    @classmethod
    def load(cls, path: Path, tip: str) -> BareArm:
        model = mujoco.MjModel.from_xml_path(str(path))
        tau_max = np.abs(model.actuator_ctrlrange[:, 1] * model.actuator_gear[:, 0])
        return cls(model, mujoco.MjData(model), MujocoRobotModel(model), tau_max, tip)

    def shield(self, constraints: Sequence[Constraint], solver: str) -> TorqueShield:
        return TorqueShield(
            self.robot,
            constraints,
            tau_min=-self.tau_max,
            tau_max=self.tau_max,
            dt=float(self.model.opt.timestep),
            solver=solver,
            plant=PHYSICS_STEP_PLANT,
        )

    def tip_spheres(self, count: int) -> list[Constraint]:
        """``count`` static spheres (r = 0.05 m) around the tip's start position, 0.15 m out."""
        mujoco.mj_forward(self.model, self.data)
        start = self.data.site_xpos[self.model.site(self.tip).id].copy()
        angle = np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)
        ring = np.stack([np.cos(angle), np.zeros(count), np.sin(angle)], axis=1)
        return [MovingSpheres([self.tip], static_centers(start + 0.15 * ring), [0.05] * count)]

    def run(
        self,
        shield: TorqueShield,
        steps: int,
        rng: np.random.Generator,
        record: Callable[[float, float, ShieldStep], None],
    ) -> None:
        """``steps`` physics steps, shielded, timing model read and shield call apart.

        The nominal torque is random (a third of the limits), held for 20 steps as a
        50 Hz policy would.
        """
        m, data = self.model, self.data
        mujoco.mj_resetData(m, data)
        robot, points = self.robot, shield.points
        motors = JointMotors.of(m, robot.joint_names)

        def timed_shield(
            model: mujoco.MjModel,
            data: mujoco.MjData,
            tau_nominal: FloatArray,
            tau_external: FloatArray | None,
        ) -> FloatArray:
            start = clock()
            state = robot.evaluate_data(data, points)
            middle = clock()
            step = shield.from_state(state, float(data.time), tau_nominal, tau_external)
            record(middle - start, clock() - middle, step)
            return step.tau

        ctrl = np.zeros(m.nu)
        for k in range(steps):
            if k % 20 == 0:
                ctrl = rng.uniform(-1.0, 1.0, m.nu) * self.tau_max / 3.0
            physics_step(m, data, ctrl, motors, timed_shield)
