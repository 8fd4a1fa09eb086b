"""Benchmark: steps per second of SEABO-Hopper next to plain Hopper-v5, random actions, one run.

Usage: python benchmarks/bench_env.py [--steps 20000]
"""

import argparse
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from conftest import read_episodes, transitions  # noqa: E402

import seabo  # noqa: E402,F401
from seabo.wrappers import Expert  # noqa: E402


def block_rate(env, actions):
    """Steps per second over one block of actions (resetting when an episode ends)."""
    t = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return len(actions) / (time.perf_counter() - t)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=20_000, help="steps per environment in all")
    p.add_argument("--blocks", type=int, default=20, help="alternating blocks; the best block of each counts")
    args = p.parse_args()
    eps = read_episodes("seabo-bench/hopper/expert-v0")
    expert = Expert(*transitions([max(eps, key=lambda e: e["rewards"].sum())]))
    envs = {"Hopper-v5": gym.make("Hopper-v5"), "SEABO-Hopper (expert 1000)": gym.make("SEABO-Hopper", expert=expert)}
    best = dict.fromkeys(envs, 0.0)
    rng = np.random.default_rng(0)
    per_block = max(args.steps // args.blocks, 1)
    for env in envs.values():
        env.reset(seed=0)
    # Alternate the two in blocks so that load changes hit both alike; keep each one's best block.
    for _ in range(args.blocks):
        actions = rng.uniform(-1, 1, size=(per_block, 3)).astype(np.float32)
        for name, env in envs.items():
            best[name] = max(best[name], block_rate(env, actions))
    raw, wrapped = best.values()
    print(f"{'environment':<28} {'steps/s':>10} {'time per step':>14}   (best of {args.blocks} alternating blocks of {per_block})")
    for name, rate in best.items():
        print(f"{name:<28} {rate:10.0f} {1e6 / rate:11.1f} us")
    print(f"\nSEABO-Hopper step time / Hopper-v5 step time = {raw / wrapped:.3f} (target <= 1.05)")


if __name__ == "__main__":
    main()
