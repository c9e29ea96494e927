"""The measurements, one function per section of ``python -m safe_invariance_env.bench``.

Every function returns plain dicts (they go into bench.json as they are). Times are
wall-clock on this machine: absolute values vary with the machine and its load; the
ratios measured within one run are what to compare.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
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
from safe_invariance_env.core.solvers import TorqueSolution, solve_torque_problem
from safe_invariance_env.core.torque_problem import TorqueProblem, assemble_unchecked
from safe_invariance_env.envs.panda_human import PandaHumanEnv
from safe_invariance_env.robots.mujoco_model import MujocoRobotModel, compute_dynamics
from safe_invariance_env.robots.panda import PANDA_XML
from safe_invariance_env.shield.torque_shield import TorqueShield
from safe_invariance_env.type_aliases import FloatArray
from safe_invariance_env.wrappers.invariance_shield import InvarianceShield
from safe_invariance_env.wrappers.latency import merged
from safe_invariance_env.wrappers.stepping import JointMotors, TorqueFilter, physics_step

ENV_ID = "SafeInvariance/PandaHuman-v1"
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
    assert isinstance(env, PandaHumanEnv)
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
        assert compiled._handles is not None  # a MujocoRobotModel's shield
        handles, views = compiled._handles.live(data)
        kernels.read_mujoco(handles, views, compiled.spec, compiled.consts, compiled.work)

    return read


def _run_env(env: gym.Env, env_steps: int, seed: int, per_physics: bool = True) -> float:
    """Random actions for ``env_steps`` env steps (physics steps if per_physics); steps/s."""
    base = env.unwrapped
    assert isinstance(base, PandaHumanEnv)
    steps = max(1, env_steps // base.frame_skip) if per_physics else env_steps
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    start = clock()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1.0, 1.0, 7))
        if terminated or truncated:
            env.reset()
    return steps / (clock() - start)


def _point_targets(
    m: mujoco.MjModel, data: mujoco.MjData, points: Sequence[str]
) -> list[tuple[int, FloatArray]]:
    """Per point (a site or a body of ``m``): its body id and its live position in ``data``
    (a view of ``site_xpos`` or ``xpos``, m)."""
    sites = {m.site(i).name: i for i in range(m.nsite)}
    targets = []
    for name in points:
        if name in sites:
            targets.append((int(m.site_bodyid[sites[name]]), data.site_xpos[sites[name]]))
        else:
            body = m.body(name).id
            targets.append((body, data.xpos[body]))
    return targets


class _StateProbe:
    """Random Panda states on a fresh MjData of the env's model, and the calls section 2
    times on them (each ``call(i)`` for the i-th state): MuJoCo's own computation and read
    of the shield's quantities, and physics steps."""

    def __init__(self, env: PandaHumanEnv, points: Sequence[str], repeats: int, seed: int) -> None:
        m = self.m = env.model
        self.data = mujoco.MjData(m)
        self.repeats = repeats
        rng = np.random.default_rng(seed)
        self.qs = env.data.qpos[:7] + rng.normal(scale=0.3, size=(repeats, 7))  # rad
        self.qdots = rng.normal(size=(repeats, 7))  # rad/s
        self.mass, self.bias = np.zeros((m.nv, m.nv)), np.zeros(m.nv)
        self.jac, self.jac_dot = np.zeros((3, m.nv)), np.zeros((3, m.nv))
        self.targets = _point_targets(m, self.data, points)

    def set_state(self, i: int) -> None:
        """(q, q̇) of the Panda's joints from the i-th random state."""
        self.data.qpos[:7], self.data.qvel[:7] = self.qs[i], self.qdots[i]

    def read(self, i: int) -> None:
        """M, C q̇ + g and J, J̇ q̇ of every point, read from what MuJoCo computed."""
        m, data, jac, jac_dot = self.m, self.data, self.jac, self.jac_dot
        mujoco.mj_fullM(m, data, self.mass)
        np.subtract(data.qfrc_bias, data.qfrc_passive, out=self.bias)
        for body, point in self.targets:
            mujoco.mj_jac(m, data, jac, None, point, body)
            mujoco.mj_jacDot(m, data, jac_dot, None, point, body)
            jac_dot @ data.qvel

    def compute(self, i: int) -> None:
        """The quantities of :meth:`read` computed from the i-th state."""
        self.set_state(i)
        compute_dynamics(self.m, self.data)
        self.read(i)

    def step(self, i: int) -> None:
        """One ``mj_step``; every 20th call restarts from a random state (keeps it bounded)."""
        mujoco.mj_step(self.m, self.data)
        if i % 20 == 19:
            self.set_state(i)

    def stepping(
        self, ctrl: FloatArray, motors: JointMotors, torque_filter: TorqueFilter | None
    ) -> Callable[[int], None]:
        """``call(i)``: one :func:`physics_step` through ``torque_filter``, restarting from a
        random state every 20th call."""
        m, data = self.m, self.data

        def run(i: int) -> None:
            physics_step(m, data, ctrl, motors, torque_filter)
            if i % 20 == 19:
                self.set_state(i)

        return run


def _dynamics_costs(
    probe: _StateProbe, robot: MujocoRobotModel, points: Sequence[str]
) -> dict[str, Any]:
    """Per-call times (µs summaries) of ``mj_step``, ``backend_compute``, ``backend_read``
    and ``evaluate_data`` (see :func:`physical_limit`)."""
    m, data, repeats = probe.m, probe.data, probe.repeats
    points_tuple = tuple(points)
    probe.set_state(0)
    mujoco.mj_forward(m, data)
    result = {
        "points": list(points),
        "mj_step": summary_us(time_calls(probe.step, repeats)),
        "backend_compute": summary_us(time_calls(probe.compute, repeats)),
    }
    mujoco.mj_forward(m, data)
    result["backend_read"] = summary_us(time_calls(probe.read, repeats))
    result["evaluate_data"] = summary_us(
        time_calls(lambda i: robot.evaluate_data(data, points_tuple), repeats)
    )
    return result


def _shield_filter(shield: TorqueShield) -> TorqueFilter:
    """``shield`` as a torque filter: τ_c (N·m) of each physics step."""

    def shielded(
        model: mujoco.MjModel,
        data: mujoco.MjData,
        tau_nominal: FloatArray,
        tau_external: FloatArray | None,
    ) -> FloatArray:
        return shield.from_data(data, tau_nominal, tau_external).tau

    return shielded


def _physics_step_costs(
    probe: _StateProbe, env: PandaHumanEnv, robot: MujocoRobotModel
) -> dict[str, Any]:
    """Per-call times (µs summaries) of :func:`physics_step`, unfiltered
    (``physics_step``) and through the env's default shield on each backend
    (``physics_step_shielded_<backend>``)."""
    m, repeats = probe.m, probe.repeats
    motors = JointMotors.of(m, robot.joint_names)
    ctrl = np.zeros(m.nu)
    shields = {
        backend: panda_shield(env, env.shield_constraints(), "active_set", backend)
        for backend in ("compiled", "numpy")
    }
    probe.set_state(0)
    result = {"physics_step": summary_us(time_calls(probe.stepping(ctrl, motors, None), repeats))}
    for backend, shield in shields.items():
        probe.set_state(0)
        filtered = probe.stepping(ctrl, motors, _shield_filter(shield))
        result[f"physics_step_shielded_{backend}"] = summary_us(time_calls(filtered, repeats))
    return result


def physical_limit(points: Sequence[str], repeats: int, seed: int = 0) -> dict[str, Any]:
    """Section 2: the unavoidable part, on the Panda of PandaHuman-v1.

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
      PandaHuman-v1 env step (random action) / its 20 physics steps, unshielded and in the
      default InvarianceShield, alternating: a physics step with everything the env and
      the shield do around it (the compiled env step when available).
    """
    env = gym.make(ENV_ID).unwrapped
    assert isinstance(env, PandaHumanEnv)
    env.reset(seed=seed)
    probe = _StateProbe(env, points, repeats, seed)
    robot = env.robot_model()
    result = _dynamics_costs(probe, robot, points)
    result.update(_physics_step_costs(probe, env, robot))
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
    frame_skips = []
    for env in envs:
        base = env.unwrapped
        assert isinstance(base, PandaHumanEnv)
        frame_skips.append(base.frame_skip)
        env.reset(seed=seed)
        env.step(actions[-1])  # warm-up
    for i, action in enumerate(actions[:-1]):
        for j, env in enumerate(envs):
            start = clock()
            _, _, terminated, truncated, _ = env.step(action)
            times[j, i] = (clock() - start) / frame_skips[j]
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

        def ours_at(i: int, ps: list[TorqueProblem] = recorded) -> TorqueSolution:
            return solve_torque_problem(ps[i], "active_set")

        ours_qp = summary_us(time_calls(ours_at, len(recorded)))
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

            def peer_at(
                i: int, f: peer.CvxpyCbfQp = filt, ps: list[TorqueProblem] = recorded
            ) -> FloatArray:
                return f.solve(ps[i])

            def rebuilt_at(
                i: int, s: str = solver, ps: list[TorqueProblem] = recorded
            ) -> FloatArray:
                return peer.solve_rebuilt(ps[i], s)

            timing = summary_us(time_calls(peer_at, len(recorded)))
            rebuilt = summary_us(
                time_calls(rebuilt_at, min(rebuilt_calls, len(recorded)), warmup=2)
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
    """Section 4a: PandaHuman-v1 env steps/s, unshielded and shielded per (backend, solver)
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
        if isinstance(env, InvarianceShield):
            env.latency.clear()  # the tail of the timed rounds only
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
        env = variants[name]
        if isinstance(env, InvarianceShield):  # the shield's time per physics step, its tail
            result[name]["shield_latency"] = env.latency.summary()
    for env in variants.values():
        env.close()
    return result


def _run_pusher(env: gym.Env, env_steps: int, seed: int) -> float:
    """Random actions over Pusher-v5's whole control range for ``env_steps``; steps/s."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    start = clock()
    for _ in range(env_steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-2.0, 2.0, 7))
        if terminated or truncated:
            env.reset()
    return env_steps / (clock() - start)


def pusher_throughput(rounds: int, env_steps: int, seed: int = 0) -> dict[str, Any]:
    """Section 4c: Gymnasium's Pusher-v5 (an env we did not write) env steps/s, unshielded,
    shielded as ``envs.pusher.make_shielded_pusher`` builds it (every physics step of an
    env step in one compiled call), and that shield forced onto the Python loop (a compiled
    shield call per physics step), interleaved; medians over rounds."""
    from safe_invariance_env.envs.pusher import ArmInsideItsRows, make_shielded_pusher

    shielded, _ = make_shielded_pusher()
    python_loop, _ = make_shielded_pusher()
    python_loop._target.shield_loop = None
    variants = {
        "unshielded": ArmInsideItsRows(gym.make("Pusher-v5")),
        "compiled_loop": shielded,
        "python_loop": python_loop,
    }
    rates: dict[str, list[float]] = {name: [] for name in variants}
    for env in variants.values():  # warm-up
        _run_pusher(env, 5, seed)
    for k in range(rounds):
        for name, env in variants.items():
            rates[name].append(_run_pusher(env, env_steps, seed + k))
    raw = float(np.median(rates["unshielded"]))
    result: dict[str, Any] = {"env_steps_per_round": env_steps, "rounds": rounds}
    for name, values in rates.items():
        median = float(np.median(values))
        result[name] = {
            "steps_per_s": median,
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


def env_count_scaling(counts: Sequence[int], env_steps: int, seed: int = 0) -> list[dict[str, Any]]:
    """Section 5c: N shielded PandaHuman-v1 envs in one process (compiled backend), stepped
    round-robin for ``env_steps`` env steps each under random actions: the process's env
    steps/s and the shield's time per physics step over all N (p50 / p99 / max, the
    wrappers' :attr:`~InvarianceShield.latency`). Each env is its own MjData and workspace:
    what grows with N is their share of the caches, not the work per step."""
    results = []
    for count in counts:
        envs = [InvarianceShield(gym.make(ENV_ID), backend="compiled") for _ in range(count)]
        rngs = [np.random.default_rng(seed + i) for i in range(count)]
        for i, env in enumerate(envs):
            env.reset(seed=seed + i)
            env.step(rngs[i].uniform(-1.0, 1.0, 7))  # warm-up
            env.latency.clear()
        start = clock()
        for _ in range(env_steps):
            for env, rng in zip(envs, rngs, strict=True):
                _, _, terminated, truncated, _ = env.step(rng.uniform(-1.0, 1.0, 7))
                if terminated or truncated:
                    env.reset()
        seconds = clock() - start
        latency = merged(env.latency for env in envs).summary()
        results.append(
            {"envs": count, "steps_per_s": count * env_steps / seconds, "shield_latency": latency}
        )
        for env in envs:
            env.close()
    return results
