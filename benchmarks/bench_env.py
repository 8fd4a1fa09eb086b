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


def steps_per_second(env, steps):
    env.action_space.seed(0)
    actions = [env.action_space.sample() for _ in range(steps)]
    env.reset(seed=0)
    t = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=20_000)
    args = p.parse_args()
    eps = read_episodes("seabo-bench/hopper/expert-v0")
    expert = Expert(*transitions([max(eps, key=lambda e: e["rewards"].sum())]))
    raw = steps_per_second(gym.make("Hopper-v5"), args.steps)
    wrapped = steps_per_second(gym.make("SEABO-Hopper", expert=expert), args.steps)
    print(f"{'environment':<28} {'steps/s':>10} {'time per step':>14}")
    print(f"{'Hopper-v5':<28} {raw:10.0f} {1e6 / raw:11.1f} us")
    print(f"{'SEABO-Hopper (expert 1000)':<28} {wrapped:10.0f} {1e6 / wrapped:11.1f} us")
    print(f"\nSEABO-Hopper step time / Hopper-v5 step time = {raw / wrapped:.3f} (target <= 1.05)")


if __name__ == "__main__":
    main()
