"""PandaHuman-v0 throughput, unshielded vs shielded, measured interleaved in one run.

    .venv/bin/python benchmarks/bench_env.py [--steps 1000] [--rounds 3]

Random actions; each round times ``--steps`` env steps (20 physics steps each) of both
variants back to back, so machine load affects both alike. Also prints a bare ``mj_step``
of the same model, the physics floor.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import mujoco
import numpy as np

from safe_invariance_env import InvarianceShield


def steps_per_second(env: gym.Env, steps: int, rng: np.random.Generator) -> float:
    env.reset(seed=int(rng.integers(1000)))
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 7))
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000, help="env steps per round")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    raw = gym.make("SafeInvariance/PandaHuman-v0")
    shielded = InvarianceShield(gym.make("SafeInvariance/PandaHuman-v0"))
    rng = np.random.default_rng(0)
    rates: dict[str, list[float]] = {"unshielded": [], "shielded": []}
    for _ in range(args.rounds):
        rates["unshielded"].append(steps_per_second(raw, args.steps, rng))
        rates["shielded"].append(steps_per_second(shielded, args.steps, rng))
    model = raw.unwrapped.model
    data = mujoco.MjData(model)
    count = 20 * args.steps
    start = time.perf_counter()
    for _ in range(count):
        mujoco.mj_step(model, data)
    bare = (time.perf_counter() - start) / count
    for name, values in rates.items():
        print(
            f"{name:>10}: {np.median(values):7.0f} env steps/s "
            f"({1e6 / (20 * np.median(values)):6.1f} µs per physics step)"
        )
    ratio = np.median(rates["shielded"]) / np.median(rates["unshielded"])
    print(f"shielded / unshielded throughput: {ratio:.2f}; bare mj_step {bare * 1e6:.1f} µs")


if __name__ == "__main__":
    main()
