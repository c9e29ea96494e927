"""Cost of evaluating the Panda model plus 10 constraint rows, against the back end's own calls.

    .venv/bin/python benchmarks/bench_model.py [--repeats 5000]

Rows: 3 robot points × 2 moving spheres (6 rows) and a table half-space for 4 points (4
rows), 4 distinct points. "Back end only" is the minimum the back end must do for the
same quantities (M, C q̇ + g, and p, J, J̇q̇ of the 4 points); "ours" is
``RobotModel.evaluate`` followed by ``constraint_rows`` (a = c M⁻¹, b). Medians in µs on
this machine; compare ratios.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import mujoco
import numpy as np
import pinocchio as pin

from safe_invariance_env.constraints import ConstraintSet, HalfSpaces, MovingSpheres
from safe_invariance_env.robots import PANDA_HOME, PANDA_XML, MujocoRobotModel, PinocchioRobotModel

POINTS = ["ee", "hand", "link6", "link4"]


def median_us(function: Callable[[int], object], repeats: int) -> float:
    times = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter()
        function(i)
        times[i] = time.perf_counter() - start
    return float(np.median(times) * 1e6)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5000)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    qs = PANDA_HOME + rng.normal(scale=0.3, size=(args.repeats, 7))
    qdots = rng.normal(size=(args.repeats, 7))
    centers = np.array([[0.5, 0.2, 0.4], [0.4, -0.3, 0.6]])
    motion = (centers, np.zeros((2, 3)), np.zeros((2, 3)))
    constraints = ConstraintSet(
        [
            MovingSpheres(POINTS[:3], lambda t: motion, [0.4, 0.15]),
            HalfSpaces(POINTS, [0.0, 0.0, -1.0], 0.0),
        ]
    )

    mj = mujoco.MjModel.from_xml_path(str(PANDA_XML))
    data = mujoco.MjData(mj)
    full_mass, bias = np.zeros((7, 7)), np.zeros(7)
    jac, jac_dot = np.zeros((3, 7)), np.zeros((3, 7))
    bodies = [int(mj.site_bodyid[mj.site("ee").id])] + [mj.body(n).id for n in POINTS[1:]]

    def mujoco_only(i: int) -> None:
        data.qpos[:], data.qvel[:] = qs[i], qdots[i]
        mujoco.mj_kinematics(mj, data)
        mujoco.mj_comPos(mj, data)
        mujoco.mj_crb(mj, data)
        mujoco.mj_comVel(mj, data)
        mujoco.mj_rne(mj, data, 0, bias)
        mujoco.mj_fullM(mj, data, full_mass)
        for body in bodies:
            point = data.xpos[body]
            mujoco.mj_jac(mj, data, jac, None, point, body)
            mujoco.mj_jacDot(mj, data, jac_dot, None, point, body)

    pm = pin.buildModelFromMJCF(str(PANDA_XML))
    pd = pm.createData()
    frames = [pm.getFrameId(n) for n in POINTS]
    world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def pinocchio_only(i: int) -> None:
        pin.computeAllTerms(pm, pd, qs[i], qdots[i])
        for fid in frames:
            pin.updateFramePlacement(pm, pd, fid)
            pin.getFrameJacobian(pm, pd, fid, world)
            pin.getFrameClassicalAcceleration(pm, pd, fid, world)

    backends = {
        "mujoco": (MujocoRobotModel(mj), mujoco_only),
        "pinocchio": (PinocchioRobotModel.from_file(PANDA_XML), pinocchio_only),
    }
    print(f"median µs, {args.repeats} random states, 10 rows on 4 points")
    print(f"{'back end':<10} {'back end only':>14} {'evaluate':>10} {'+ rows':>10} {'ratio':>7}")
    for name, (model, raw) in backends.items():
        raw_us = median_us(raw, args.repeats)
        eval_us = median_us(lambda i, m=model: m.evaluate(qs[i], qdots[i], POINTS), args.repeats)

        def ours(i: int, m=model) -> None:
            state = m.evaluate(qs[i], qdots[i], POINTS)
            constraints.rows(state, 0.0)

        total_us = median_us(ours, args.repeats)
        ratio = total_us / raw_us
        print(f"{name:<10} {raw_us:>14.1f} {eval_us:>10.1f} {total_us:>10.1f} {ratio:>7.2f}")


if __name__ == "__main__":
    main()
