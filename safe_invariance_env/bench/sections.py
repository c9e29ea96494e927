"""The measurements, one function per section of ``python -m safe_invariance_env.bench``.

Every function returns plain dicts (they go into bench.json as they are). Times are
wall-clock on this machine: absolute values vary with the machine and its load; the
ratios measured within one run are what to compare.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from safe_invariance_env.bench.setups import (
    TWO_LINK_XML,
    BareArm,
    panda_constraints,
    panda_shield,
)
from safe_invariance_env.bench.timing import clock, summary_us, time_calls
from safe_invariance_env.constraints import ConstraintSet
from safe_invariance_env.core.solvers import solve_torque_problem
from safe_invariance_env.core.torque_problem import TorqueProblem, assemble_unchecked
from safe_invariance_env.envs.invariance_shield import InvarianceShield
from safe_invariance_env.envs.panda_human import PandaHumanEnv
from safe_invariance_env.envs.stepping import JointMotors, physics_step
from safe_invariance_env.robots.mujoco_model import compute_dynamics
from safe_invariance_env.robots.panda import PANDA_XML
from safe_invariance_env.shield.torque_shield import TorqueShield
from safe_invariance_env.type_aliases import FloatArray

ENV_ID = "SafeInvariance/PandaHuman-v0"
#: Physics steps run before a cell's timing starts (one env step).
WARMUP_STEPS = 20


class _Recorder:
    """Collects the two timed parts of each shielded physics step, and a few problems."""

    def __init__(self, keep: int = 0, warmup: int = 0) -> None:
        self.warmup = warmup  # first calls not recorded (caches, first-call costs)
        self.model: list[float] = []
        self.shield: list[float] = []
        self.corrected = self.infeasible = 0
        self.keep = keep
        self.problems: list[TorqueProblem] = []

    def add(self, model_s: float, shield_s: float, step: Any, bounds: tuple) -> None:
        if self.warmup:
            self.warmup -= 1
            return
        self.model.append(model_s)
        self.shield.append(shield_s)
        self.corrected += step.corrected
        self.infeasible += not step.feasible
        if len(self.problems) < self.keep and len(self.shield) % 5 == 0:
            rows, control = step.rows, step.control
            self.problems.append(
                assemble_unchecked(rows.a, rows.b, control.z_max, step.tau_nominal, *bounds)
            )

    def result(self, **labels: Any) -> dict[str, Any]:
        steps = len(self.shield)
        return {
            **labels,
            "model": summary_us(self.model),
            "shield": summary_us(self.shield),
            "total": summary_us(np.add(self.model, self.shield)),
            "corrected_fraction": self.corrected / steps,
            "infeasible_fraction": self.infeasible / steps,
        }


def panda_points(rows: int) -> tuple[str, ...]:
    """Robot points the ``rows``-row Panda set needs."""
    env = gym.make(ENV_ID).unwrapped
    points = ConstraintSet(panda_constraints(env, rows)).points
    env.close()
    return points


def _bounds(shield: TorqueShield) -> tuple[FloatArray, FloatArray]:
    lower, upper = shield.controller.tau_min, shield.controller.tau_max
    return np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)


def shield_cells(solvers: Sequence[str]) -> list[tuple[str, str]]:
    """The (backend, solver) pairs section 1 measures: the compiled backend with its own QP,
    and the numpy reference with every solver."""
    return [("compiled", "active_set"), *(("numpy", solver) for solver in solvers)]


def shield_calls(
    rows_list: Sequence[int],
    solvers: Sequence[str],
    physics_steps: int,
    keep_problems: int,
    seed: int = 0,
) -> tuple[list[dict[str, Any]], dict[int, list[TorqueProblem]]]:
    """Section 1: MjData → τ_c on PandaHuman, rows × (backend, solver).

    The env runs with random actions; its torque filter calls ``TorqueShield.from_data``
    (model read, rows, pseudo-input bounds, torque problem). ``model`` is the model read
    alone, timed just before on the same data (numpy: ``evaluate_data``; compiled: the
    read kernel) and ``shield`` the rest; ``total`` is the whole ``from_data`` call. Every
    cell starts from the same reset; its first WARMUP_STEPS calls are not timed. Also
    returns up to ``keep_problems`` torque problems per row count (from the numpy
    ``active_set`` run) for the peer comparison.
    """
    env = gym.make(ENV_ID).unwrapped
    assert isinstance(env, PandaHumanEnv)
    robot = env.robot_model()
    results, problems = [], {}
    for rows in rows_list:
        for backend, solver in shield_cells(solvers):
            shield = panda_shield(env, panda_constraints(env, rows), solver, backend)
            keep = keep_problems if (backend, solver) == ("numpy", "active_set") else 0
            recorder = _Recorder(keep, WARMUP_STEPS)
            read = _model_read(shield, robot)

            def timed_shield(
                model, data, tau_nominal, tau_ext, shield=shield, recorder=recorder, read=read
            ):
                start = clock()
                read(data)
                middle = clock()
                step = shield.from_data(data, tau_nominal, tau_ext)
                call, model_read = clock() - middle, middle - start
                recorder.add(model_read, call - model_read, step, _bounds(shield))
                return step.tau

            env.torque_filter = timed_shield
            _run_env(env, physics_steps + WARMUP_STEPS, seed)
            env.torque_filter = None
            results.append(
                recorder.result(robot="panda", dof=7, rows=rows, solver=solver, backend=backend)
            )
            if recorder.problems:
                problems[rows] = recorder.problems
    env.close()
    return results, problems


def _model_read(shield: TorqueShield, robot: Any) -> Any:
    """The model read of ``shield``'s backend alone: data ↦ None."""
    points = shield.points
    compiled = shield._compiled
    if compiled is None:
        return lambda data: robot.evaluate_data(data, points)
    from safe_invariance_env.shield.compiled import kernels

    def read(data: mujoco.MjData) -> None:
        handles, views = compiled._mujoco_views(data)
        kernels.read_mujoco(handles, views, compiled.spec, compiled.consts, compiled.work)

    return read


def _run_env(env: gym.Env, env_steps: int, seed: int, per_physics: bool = True) -> float:
    """Random actions for ``env_steps`` env steps (physics steps if per_physics); steps/s."""
    base = env.unwrapped
    steps = max(1, env_steps // base.frame_skip) if per_physics else env_steps
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    start = clock()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1.0, 1.0, 7))
        if terminated or truncated:
            env.reset()
    return steps / (clock() - start)


def physical_limit(points: Sequence[str], repeats: int, seed: int = 0) -> dict[str, Any]:
    """Section 2: the unavoidable part, on the Panda of PandaHuman-v0.

    * ``mj_step``: one physics step of the env's model (what a simulator costs anyway);
    * ``backend_compute``: M, C q̇ + g and p, J, J̇q̇ of the shield's points computed from
      (q, q̇) by MuJoCo's own calls (:func:`compute_dynamics`, then fullM, jac, jacDot) —
      what a real robot's 1 kHz loop must pay;
    * ``backend_read``: the same quantities read after ``mj_step1`` (fullM, jac, jacDot),
      the least a shield inside a simulator must do;
    * ``evaluate_data``: our :meth:`MujocoRobotModel.evaluate_data` for the same points;
    * ``physics_step``: :func:`physics_step` unfiltered (``mj_step1`` + ``mj_step2``), and
      ``physics_step_shielded_<backend>``: with the env's default 42-row shield as filter;
    * ``env_physics_step_unshielded`` and ``env_physics_step_shielded``: one
      PandaHuman-v0 env step (random action) / its 20 physics steps, unshielded and in the
      default InvarianceShield, alternating: a physics step with everything the env and
      the shield do around it (the compiled env step when available).
    """
    env = gym.make(ENV_ID).unwrapped
    env.reset(seed=seed)
    m = env.model
    data = mujoco.MjData(m)
    rng = np.random.default_rng(seed)
    qs = env.data.qpos[:7] + rng.normal(scale=0.3, size=(repeats, 7))
    qdots = rng.normal(size=(repeats, 7))
    robot = env.robot_model()
    mass, bias = np.zeros((m.nv, m.nv)), np.zeros(m.nv)
    jac, jac_dot = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    sites = {m.site(i).name: i for i in range(m.nsite)}
    targets = []
    for name in points:
        if name in sites:
            targets.append((int(m.site_bodyid[sites[name]]), data.site_xpos[sites[name]]))
        else:
            body = m.body(name).id
            targets.append((body, data.xpos[body]))

    def set_state(i: int) -> None:
        data.qpos[:7], data.qvel[:7] = qs[i], qdots[i]

    def read(i: int) -> None:
        mujoco.mj_fullM(m, data, mass)
        np.subtract(data.qfrc_bias, data.qfrc_passive, out=bias)
        for body, point in targets:
            mujoco.mj_jac(m, data, jac, None, point, body)
            mujoco.mj_jacDot(m, data, jac_dot, None, point, body)
            jac_dot @ data.qvel

    def compute(i: int) -> None:
        set_state(i)
        compute_dynamics(m, data)
        read(i)

    def step(i: int) -> None:
        mujoco.mj_step(m, data)
        if i % 20 == 19:  # keep the state bounded: restart from a random one
            set_state(i)

    points_tuple = tuple(points)
    set_state(0)
    mujoco.mj_forward(m, data)
    result = {
        "points": list(points),
        "mj_step": summary_us(time_calls(step, repeats)),
        "backend_compute": summary_us(time_calls(compute, repeats)),
    }
    mujoco.mj_forward(m, data)
    result["backend_read"] = summary_us(time_calls(read, repeats))
    result["evaluate_data"] = summary_us(
        time_calls(lambda i: robot.evaluate_data(data, points_tuple), repeats)
    )
    motors = JointMotors.of(m, robot.joint_names)
    ctrl = np.zeros(m.nu)

    def stepping(torque_filter: Any) -> Any:
        def run(i: int) -> None:
            physics_step(m, data, ctrl, motors, torque_filter)
            if i % 20 == 19:
                set_state(i)

        return run

    shields = {
        backend: panda_shield(env, env.shield_constraints(), "active_set", backend)
        for backend in ("compiled", "numpy")
    }
    set_state(0)
    result["physics_step"] = summary_us(time_calls(stepping(None), repeats))
    for backend, shield in shields.items():
        set_state(0)
        filtered = stepping(
            lambda model, data, tau, external, shield=shield: (
                shield.from_data(data, tau, external).tau
            )
        )
        result[f"physics_step_shielded_{backend}"] = summary_us(time_calls(filtered, repeats))
    env.close()
    unshielded, shielded = _env_physics_steps(max(repeats // 20, 1), seed)
    result["env_physics_step_unshielded"] = summary_us(unshielded)
    result["env_physics_step_shielded"] = summary_us(shielded)
    return result


def _env_physics_steps(env_steps: int, seed: int) -> tuple[FloatArray, FloatArray]:
    """Per-physics-step wall time (s) of env steps, unshielded and shielded, alternating."""
    envs = [gym.make(ENV_ID), InvarianceShield(gym.make(ENV_ID))]
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (env_steps + 1, 7))
    times = np.empty((2, env_steps))
    for env in envs:
        env.reset(seed=seed)
        env.step(actions[-1])  # warm-up
    for i, action in enumerate(actions[:-1]):
        for j, env in enumerate(envs):
            start = clock()
            _, _, terminated, truncated, _ = env.step(action)
            times[j, i] = (clock() - start) / env.unwrapped.frame_skip
            if terminated or truncated:
                env.reset()
    for env in envs:
        env.close()
    return times[0], times[1]


def peer_comparison(
    problems: dict[int, list[TorqueProblem]],
    shield_results: Sequence[dict[str, Any]],
    rebuilt_calls: int,
) -> list[dict[str, Any]]:
    """Section 3: our torque-problem solve vs a cvxpy CBF-QP on the same recorded problems.

    ``ours_qp`` is :func:`solve_torque_problem` (active set) on each problem; the peer
    solves the same QP written the common way (:mod:`safe_invariance_env.bench.peer`).
    ``ours_shield`` (from item 1) is our whole shield call on that row set; the end-to-end
    ratio charges the peer our row computation too, so both sides do the same work.
    """
    from safe_invariance_env.bench import peer

    if not peer.available():
        return [{"skipped": "cvxpy not installed: pip install -e '.[bench]'"}]
    results = []
    for rows, recorded in problems.items():
        ours = [solve_torque_problem(p, "active_set").tau for p in recorded]
        ours_qp = summary_us(
            time_calls(
                lambda i, ps=recorded: solve_torque_problem(ps[i], "active_set"), len(recorded)
            )
        )
        shield = next(
            r
            for r in shield_results
            if r["rows"] == rows and (r["backend"], r["solver"]) == ("numpy", "active_set")
        )
        ours_call = shield["shield"]["median_us"]  # rows + bounds + QP
        entry: dict[str, Any] = {"rows": rows, "problems": len(recorded), "ours_qp": ours_qp}
        entry["ours_shield"] = {k: shield["shield"][k] for k in ("median_us", "p99_us")}
        for solver in peer.solvers():
            filt = peer.CvxpyCbfQp(rows, recorded[0].n, solver)
            taus = [filt.solve(p) for p in recorded]
            timing = summary_us(
                time_calls(lambda i, f=filt, ps=recorded: f.solve(ps[i]), len(recorded))
            )
            rebuilt = summary_us(
                time_calls(
                    lambda i, s=solver, ps=recorded: peer.solve_rebuilt(ps[i], s),
                    min(rebuilt_calls, len(recorded)),
                    warmup=2,
                )
            )
            diff = max(float(np.abs(a - b).max()) for a, b in zip(ours, taus, strict=True))
            entry[f"cvxpy_{solver.lower()}"] = {
                "dpp": timing,
                "rebuilt": rebuilt,
                "max_tau_difference": diff,
                "qp_ratio": timing["median_us"] / ours_qp["median_us"],
                # peer end to end = our rows + bounds (shield minus its QP) + its QP
                "shield_ratio": (ours_call - ours_qp["median_us"] + timing["median_us"])
                / ours_call,
            }
        results.append(entry)
    return results


def env_throughput(
    solvers: Sequence[str], rounds: int, env_steps: int, seed: int = 0, fast_rounds: int = 0
) -> dict[str, Any]:
    """Section 4a: PandaHuman-v0 env steps/s, unshielded and shielded per (backend, solver)
    (the default exact chain), and with the approximate chain on the default backend
    (``exact_chain=False``: what the exact check costs, docs/guarantee.md §4), interleaved
    (keys ``"unshielded"``, ``"<backend>:<solver>"`` and ``"compiled:approximate_chain"``).

    Each round runs every variant for ``env_steps`` env steps (20 physics steps each) back
    to back, so load on the machine affects all alike; then ``fast_rounds`` more rounds of
    the unshielded env and the compiled variants alone (a numpy round takes ~50× as long,
    and 5 rounds of the fast ones leave their ratio to the load bursts); medians over rounds.
    """
    variants: dict[str, gym.Env] = {"unshielded": gym.make(ENV_ID)}
    for backend, solver in shield_cells(solvers):
        variants[f"{backend}:{solver}"] = InvarianceShield(
            gym.make(ENV_ID), solver=solver, backend=backend
        )
    with warnings.catch_warnings():  # outside the guarantee on purpose: timed, not trusted
        warnings.filterwarnings("ignore", message="InvarianceShield: exact_chain is off")
        variants["compiled:approximate_chain"] = InvarianceShield(
            gym.make(ENV_ID), backend="compiled", exact_chain=False
        )
    rates: dict[str, list[float]] = {name: [] for name in variants}
    for env in variants.values():  # warm-up
        _run_env(env, 2, seed, per_physics=False)
    for k in range(rounds):
        for name, env in variants.items():
            rates[name].append(_run_env(env, env_steps, seed + k, per_physics=False))
    fast = [name for name in variants if not name.startswith("numpy:")]
    for k in range(rounds, rounds + fast_rounds):
        for name in fast:
            rates[name].append(_run_env(variants[name], env_steps, seed + k, per_physics=False))
    raw = float(np.median(rates["unshielded"]))
    result: dict[str, Any] = {
        "env_steps_per_round": env_steps,
        "rounds": rounds,
        "fast_rounds": fast_rounds,
    }
    for name, values in rates.items():
        median = float(np.median(values))
        result[name] = {
            "steps_per_s": median,
            "us_per_physics_step": 1e6 / (20 * median),
            "ratio_to_unshielded": median / raw,
            "all_rounds": values,
        }
    for env in variants.values():
        env.close()
    return result


def ppo_fps(timesteps: int, n_steps: int = 256, seed: int = 0) -> dict[str, Any]:
    """Section 4b: Stable-Baselines3 PPO training frames/s, without and with the shield.

    A short ``PPO("MlpPolicy").learn(timesteps)`` on CPU (rollouts of ``n_steps``,
    2 epochs), unshielded first, then shielded with the default backend and solver.
    """
    from stable_baselines3 import PPO

    result: dict[str, Any] = {"timesteps": timesteps}
    for name in ("unshielded", "shielded"):
        env = gym.make(ENV_ID)
        if name == "shielded":
            env = InvarianceShield(env)
        agent = PPO(
            "MlpPolicy",
            env,
            n_steps=n_steps,
            batch_size=min(64, n_steps),
            n_epochs=2,
            device="cpu",
            seed=seed,
        )
        start = clock()
        agent.learn(total_timesteps=timesteps)
        result[name] = {"fps": timesteps / (clock() - start)}
        env.close()
    result["ratio"] = result["shielded"]["fps"] / result["unshielded"]["fps"]
    return result


def dof_scaling(physics_steps: int, spheres: int, seed: int = 0) -> list[dict[str, Any]]:
    """Section 5b: the same constraint set (``spheres`` static spheres around the tip) on the
    2-DOF arm and on the 7-DOF Panda, without an env; model read and shield timed apart."""
    results = []
    for name, path, tip in (("two_link", TWO_LINK_XML, "tip"), ("panda", PANDA_XML, "ee")):
        arm = BareArm.load(path, tip)
        shield = arm.shield(arm.tip_spheres(spheres), "active_set")
        recorder = _Recorder(warmup=WARMUP_STEPS)
        bounds = _bounds(shield)

        def record(model_s: float, shield_s: float, step, recorder=recorder, bounds=bounds):
            recorder.add(model_s, shield_s, step, bounds)

        arm.run(shield, physics_steps + WARMUP_STEPS, np.random.default_rng(seed), record)
        results.append(
            recorder.result(robot=name, dof=arm.model.nv, rows=spheres, solver="active_set")
        )
    return results
