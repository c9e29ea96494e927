"""Unshielded PandaHuman-v0 throughput with random actions, beside raw mj_step.

    .venv/bin/python benchmarks/bench_env.py [--steps 2000]

Reports env steps per second (20 physics steps each by default) and the cost of one
physics step inside the env against a bare ``mj_step`` of the same model.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import mujoco
import numpy as np

import safe_invariance_env  # noqa: F401  (registers the env)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="env steps to time")
    args = parser.parse_args()
    env = gym.make("SafeInvariance/PandaHuman-v0")
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(args.steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 7))
        if terminated or truncated:
            env.reset()
    elapsed = time.perf_counter() - start
    frame_skip = env.unwrapped.frame_skip
    model, data = env.unwrapped.model, mujoco.MjData(env.unwrapped.model)
    count = args.steps * frame_skip
    raw_start = time.perf_counter()
    for _ in range(count):
        mujoco.mj_step(model, data)
    raw = time.perf_counter() - raw_start
    print(f"env steps/s (unshielded, random actions): {args.steps / elapsed:8.0f}")
    print(
        f"physics step in the env: {elapsed / count * 1e6:6.1f} µs; bare mj_step: "
        f"{raw / count * 1e6:5.1f} µs"
    )


if __name__ == "__main__":
    main()
