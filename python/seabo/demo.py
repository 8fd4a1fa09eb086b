"""``python -m seabo.demo``: seabo's main job end to end on data it makes itself, offline.

1. Rolls out a scripted Hopper-v5 balance controller (no downloaded weights) in Gymnasium MuJoCo and writes
   two Minari datasets under a temporary root: ``seabo-demo/hopper/expert-v0`` (the clean gait)
   and ``seabo-demo/hopper/mixed-v0`` (the gait with varied noise, plus random actions).
2. Relabels ``mixed-v0`` with SEABO rewards from the best expert episode (``seabo annotate``,
   the Rust pipeline) into ``seabo-demo/hopper/mixed-seabo-v0``.
3. Prints the summary and how SEABO rewards agree with the true ones (``seabo info --expert``).

Usage: python -m seabo.demo [--root DIR] [--episodes N] [--plot out.png]
"""

from __future__ import annotations

import argparse
import os
import tempfile

import numpy as np


def gait(t: int, obs: np.ndarray) -> np.ndarray:
    """A scripted balance controller: PD on the joint angles toward a slight forward lean,
    with torso-angle feedback on the thigh (obs[1] torso angle, obs[2:5] joints, obs[8:11] their rates)."""
    target = np.array([0.05, -0.1, 0.05]) + 0.05 * np.sin(2 * np.pi * t / 40.0)
    a = -2.0 * (obs[2:5] - target) - 0.2 * obs[8:11]
    a[0] -= 3.0 * obs[1] + 0.3 * obs[7]
    return np.clip(a, -1, 1)


def collect(dataset_id: str, episodes: int, noise_levels, seed: int):
    """Rolls out the controller (noise ``None`` = uniform random actions) and writes a Minari dataset."""
    import gymnasium as gym
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    env = gym.make("Hopper-v5")
    env.action_space.seed(seed)
    rng = np.random.default_rng(seed)
    buffers = []
    for ep in range(episodes):
        noise = noise_levels[ep % len(noise_levels)]
        obs, _ = env.reset(seed=seed + ep)
        O, A, R, TE, TR = [obs], [], [], [], []
        done, t = False, 0
        while not done:
            if noise is None:
                action = env.action_space.sample()
            else:
                action = np.clip(gait(t, obs) + noise * rng.normal(size=3), -1, 1).astype(np.float32)
            obs, r, term, trunc, _ = env.step(action)
            O.append(obs); A.append(action); R.append(r); TE.append(term); TR.append(trunc)
            done, t = term or trunc, t + 1
        buffers.append(EpisodeBuffer(id=ep, seed=seed + ep, observations=np.array(O), actions=np.array(A, np.float32),
                                     rewards=np.array(R), terminations=np.array(TE), truncations=np.array(TR), infos={}))
    return minari.create_dataset_from_buffers(
        dataset_id=dataset_id, buffer=buffers, env="Hopper-v5", algorithm_name="scripted balance controller",
        author="seabo demo", author_email="none@example.org", code_permalink="python -m seabo.demo",
        description=f"scripted Hopper-v5 controller, noise levels {noise_levels} (None = random actions)")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m seabo.demo", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--root", help="MINARI_DATASETS_PATH to write into (default: a temporary folder)")
    p.add_argument("--episodes", type=int, default=40, help="episodes of the mixed dataset (default 40)")
    p.add_argument("--plot", help="also draw SEABO vs true return per episode into this PNG")
    args = p.parse_args(argv)
    root = args.root or tempfile.mkdtemp(prefix="seabo-demo-")
    os.environ["MINARI_DATASETS_PATH"] = root
    from seabo import cli

    print(f"==> making datasets under {root}")
    collect("seabo-demo/hopper/expert-v0", 5, [0.0], seed=0)
    collect("seabo-demo/hopper/mixed-v0", args.episodes, [0.0, 0.1, 0.3, 0.6, None], seed=1000)
    print("==> seabo annotate seabo-demo/hopper/mixed-v0 --expert seabo-demo/hopper/expert-v0")
    code = cli.main(["annotate", "seabo-demo/hopper/mixed-v0", "--expert", "seabo-demo/hopper/expert-v0",
                     "--out", "seabo-demo/hopper/mixed-seabo-v0", "--force"])
    if code:
        return code
    print("==> seabo info seabo-demo/hopper/mixed-v0 --expert seabo-demo/hopper/expert-v0")
    info = ["info", "seabo-demo/hopper/mixed-v0", "--expert", "seabo-demo/hopper/expert-v0"]
    return cli.main(info + (["--plot", args.plot] if args.plot else []))


if __name__ == "__main__":
    raise SystemExit(main())
