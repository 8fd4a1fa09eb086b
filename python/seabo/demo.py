"""``python -m seabo.demo``: seabo's main job end to end, offline, on data it makes itself.

1. Rolls out scripted HalfCheetah-v5 gaits (open-loop sine oscillators, no downloaded
   weights) in Gymnasium MuJoCo and writes two Minari datasets:
   ``seabo-demo/halfcheetah/expert-v0`` (the forward gait) and ``seabo-demo/halfcheetah/mixed-v0``
   (a noisy forward gait, the same gait run backwards, and random actions: an unlabeled
   dataset of mixed quality).
2. Relabels ``mixed-v0`` with SEABO rewards from one expert episode (``seabo annotate``) and
   reports how they agree with the true rewards (``seabo info --expert --plot``).
3. Trains, with seabo's Rust IQL, IQL on the SEABO rewards, IQL on the true rewards, and
   behaviour cloning (`algo="bc"`: TD3+BC's actor on the squared error to the dataset's
   actions), evaluates each in HalfCheetah-v5, and prints a table of normalized scores
   (0 = random actions, 100 = the scripted expert) with the time each took; writes
   ``learning_curves.png`` and ``seabo_vs_true.png``.

Usage: python -m seabo.demo [--out DIR] [--quick] [--steps N] [--seed S]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ENV_ID = "HalfCheetah-v5"
EXPERT_ID = "seabo-demo/halfcheetah/expert-v0"
MIXED_ID = "seabo-demo/halfcheetah/mixed-v0"
LABELED_ID = "seabo-demo/halfcheetah/mixed-seabo-v0"

# A forward-running HalfCheetah gait: joint j follows AMPLITUDE[j] * sin(2 pi FREQUENCY t + PHASE[j])
# (found by a small random search over oscillators; about 2.3 m/s).
AMPLITUDE = np.array([0.67, 0.42, 0.56, 0.68, 0.64, 0.69])
PHASE = np.array([1.35, 2.8, 0.34, 5.09, 3.68, 5.82])
FREQUENCY = 4.0  # Hz
HIDDEN_SIZE = 128
DISCOUNT = 0.95


def gait(t: int, dt: float, direction: float = 1.0) -> np.ndarray:
    """The scripted gait's action at step ``t``; ``direction=-1`` runs it backwards in time."""
    return np.clip(AMPLITUDE * np.sin(direction * 2 * np.pi * FREQUENCY * t * dt + PHASE), -1, 1)


def rollout(env, behaviour: str, seed: int, rng: np.random.Generator, steps: int, episode_id: int = 0):
    """One episode of ``behaviour`` (forward, noisy, backward, random) as an EpisodeBuffer."""
    from minari.data_collector.episode_buffer import EpisodeBuffer

    dt = env.unwrapped.dt
    obs, _ = env.reset(seed=seed)
    O, A, R, TE, TR = [obs], [], [], [], []
    for t in range(steps):
        if behaviour == "random":
            action = rng.uniform(-1, 1, size=6)
        elif behaviour == "backward":
            action = gait(t, dt, -1.0)
        else:
            action = gait(t, dt) + (0.1 * rng.normal(size=6) if behaviour == "noisy" else 0.0)
        action = np.clip(action, -1, 1).astype(np.float32)
        obs, r, term, trunc, _ = env.step(action)
        trunc = trunc or t == steps - 1
        O.append(obs)
        A.append(action)
        R.append(r)
        TE.append(term)
        TR.append(trunc)
        if term or trunc:
            break
    return EpisodeBuffer(
        id=episode_id,
        seed=seed,
        observations=np.array(O),
        actions=np.array(A),
        rewards=np.array(R),
        terminations=np.array(TE),
        truncations=np.array(TR),
        infos={},
    )


def make_datasets(mixture: dict[str, int], episode_steps: int, seed: int) -> dict[str, float]:
    """Writes the expert and mixed datasets; returns the reference scores (random, expert)."""
    import gymnasium as gym
    import minari
    from tqdm import tqdm

    env = gym.make(ENV_ID)
    rng = np.random.default_rng(seed)
    plan = [behaviour for behaviour, n in mixture.items() for _ in range(n)]
    bar = tqdm(total=2 + 5 + len(plan), desc="episodes", unit="ep")

    def roll(behaviour, episode_seed, episode_id=0):
        b = rollout(env, behaviour, episode_seed, rng, episode_steps, episode_id)
        bar.update()
        return b

    expert = [roll("forward", seed + i, i) for i in range(2)]
    random_returns = [float(np.sum(roll("random", seed + 100 + i).rewards)) for i in range(5)]
    mixed = [roll(behaviour, seed + 1000 + i, i) for i, behaviour in enumerate(plan)]
    bar.close()
    ref = {
        "ref_min_score": float(np.mean(random_returns)),
        "ref_max_score": float(np.mean([np.sum(b.rewards) for b in expert])),
    }
    common = dict(
        env=ENV_ID,
        author="seabo demo",
        author_email="none@example.org",
        code_permalink="python -m seabo.demo",
        algorithm_name="scripted sine gaits",
        **ref,
    )
    for dataset_id, buffers, what in [
        (EXPERT_ID, expert, "the forward gait"),
        (MIXED_ID, mixed, f"episodes {mixture} (noisy = forward + N(0, 0.1))"),
    ]:
        minari.create_dataset_from_buffers(
            dataset_id=dataset_id, buffer=buffers, description=f"scripted {ENV_ID}: {what}", **common
        )
    return ref


def quiet_mujoco_deprecations() -> None:
    """HalfCheetah's model uses a compiler attribute MuJoCo 3.3+ deprecates; drop that one warning."""
    import mujoco

    mujoco.set_mju_user_warning(lambda msg: None if "deprecated" in msg else print("MuJoCo:", msg, file=sys.stderr))


def plot_curves(runs: dict, png: Path, title: str) -> None:
    """Normalized evaluation score against gradient steps, one line per method (name -> TrainResult)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name, run in runs.items():
        evals = run.metrics("eval")
        steps = [e["step"] for e in evals]
        mean = np.array([e["normalized_mean"] for e in evals])
        std = np.array([e["normalized_std"] for e in evals])
        ax.plot(steps, mean, marker="o", label=name)
        ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
    ax.axhline(100, color="grey", ls="--", lw=0.8)
    ax.axhline(0, color="grey", ls=":", lw=0.8)
    ax.set(xlabel="gradient steps", ylabel="normalized score (100 = expert, 0 = random)", title=title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m seabo.demo", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--out", help="folder for datasets, runs and plots (default: a new temporary folder)")
    p.add_argument("--quick", action="store_true", help="a smoke run of well under a minute (tiny data, 300 steps)")
    p.add_argument("--steps", type=int, help="gradient steps per method (default 10000; --quick: 300)")
    p.add_argument("--seed", type=int, default=0, help="seed of the data and the training runs (default 0)")
    args = p.parse_args(argv)
    out = Path(args.out or tempfile.mkdtemp(prefix="seabo-demo-")).resolve()
    out.mkdir(parents=True, exist_ok=True)
    os.environ["MINARI_DATASETS_PATH"] = str(out / "datasets")
    import seabo
    from seabo import cli

    quiet_mujoco_deprecations()
    quick = args.quick
    steps = args.steps or (300 if quick else 10_000)
    mixture = {"noisy": 1, "backward": 1, "random": 1} if quick else {"noisy": 4, "backward": 4, "random": 4}
    t0 = time.time()
    print(f"==> 1/4 making {EXPERT_ID} and {MIXED_ID} under {out / 'datasets'}", flush=True)
    ref = make_datasets(mixture, 200 if quick else 1000, args.seed)
    print(
        f"    reference returns: random {ref['ref_min_score']:.0f}, expert {ref['ref_max_score']:.0f} "
        f"({time.time() - t0:.0f} s)"
    )

    print(f"==> 2/4 seabo annotate {MIXED_ID} --expert {EXPERT_ID} --out {LABELED_ID}", flush=True)
    code = cli.main(["annotate", MIXED_ID, "--expert", EXPERT_ID, "--out", LABELED_ID, "--force"])
    if code:
        return code
    print(f"==> 3/4 seabo info {MIXED_ID} --expert {EXPERT_ID} --plot", flush=True)
    code = cli.main(["info", MIXED_ID, "--expert", EXPERT_ID, "--plot", str(out / "seabo_vs_true.png")])
    if code:
        return code

    print(f"==> 4/4 training {steps} steps each: IQL + SEABO, IQL + true rewards, BC", flush=True)
    # Smaller networks and a shorter horizon than the paper's (256 units, gamma 0.99) so that three
    # methods train in minutes on two cores; all three get the same settings.
    common = dict(
        steps=steps,
        seed=args.seed,
        eval_every=max(steps // 5, 1),
        eval_episodes=1 if quick else 5,
        checkpoint_every=0,
        hidden_size=HIDDEN_SIZE,
        normalize_states=True,
    )
    iql = dict(discount=DISCOUNT)
    methods = {"IQL + SEABO": dict(expert=EXPERT_ID, **iql), "IQL + true rewards": iql, "BC": dict(algo="bc")}
    rows, runs = [], {}
    for name, extra in methods.items():
        run_dir = out / "runs" / name.lower().replace(" + ", "-").replace(" ", "-")
        shutil.rmtree(run_dir, ignore_errors=True)
        t = time.time()
        print(f"--- {name}", flush=True)
        result = seabo.train(MIXED_ID, out=run_dir, **common, **extra)
        runs[name] = result
        e = result.last_eval
        rows.append((name, e["normalized_mean"], e["normalized_std"], e["return_mean"], time.time() - t))

    plot_curves(runs, out / "learning_curves.png", f"{ENV_ID}, mixed data, {steps} steps")
    print("\n| method | normalized score | return | time (s) |\n|---|---|---|---|")
    for name, n, s, r, secs in rows:
        print(f"| {name} | {n:.1f} ± {s:.1f} | {r:.0f} | {secs:.0f} |")
    (out / "results.json").write_text(
        json.dumps(
            {
                "steps": steps,
                "seed": args.seed,
                "reference": ref,
                "mixture": mixture,
                "results": [
                    dict(zip(["method", "normalized_mean", "normalized_std", "return_mean", "seconds"], r))
                    for r in rows
                ],
            },
            indent=2,
        )
    )
    print(f"\nplots: {out / 'seabo_vs_true.png'}, {out / 'learning_curves.png'}; results.json and runs/ in {out}")
    print(f"total {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
