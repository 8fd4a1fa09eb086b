"""Offline-to-online with no true reward anywhere: IQL trained offline on SEABO rewards (one
expert episode), then fine-tuned online in ``SEABO-Hopper`` (SEABO's reward from the same
expert), against the offline policy alone and against fine-tuning on Hopper's true reward. Every
policy is scored by the true return. Prints normalised scores (the last evaluation, and the mean
of the final 10 as the paper scores) with 95% stratified-bootstrap CIs (``seabo.stats``), wall
times and online steps/s, and draws the online learning curves.

Usage (the shared Hopper data; each run on one thread):
    python benchmarks/finetune_check.py --offline-steps 100000 --online-steps 50000 --seeds 0 1 2 \\
        --jobs 2 --out runs/finetune-check
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[2] / "shared" / "minari"
DATASET, EXPERT = "seabo-bench/hopper/medium-v0", "seabo-bench/hopper/expert-v0"
# the online envs: SEABO's reward from the run's expert, and Hopper's own
ONLINE_ENVS = ("SEABO-Hopper", "Hopper-v5")


def offline(out: Path, seed: int, steps: int) -> dict:
    import seabo

    run_dir = out / f"offline-seed{seed}"
    t0 = time.perf_counter()
    if not (run_dir / "run.json").exists():
        seabo.train(DATASET, expert=EXPERT, out=run_dir, steps=steps, seed=seed, eval_every=steps // 10, quiet=True)
    return {"run_dir": str(run_dir), "wall_s": time.perf_counter() - t0}


def online(run_dir: str, env: str, seed: int, steps: int) -> dict:
    import seabo

    out = Path(run_dir) / f"finetune-{env}"
    t0 = time.perf_counter()
    if not (out / "finetune.json").exists() or json.loads((out / "finetune.json").read_text())["status"] != "finished":
        resume = (out / "checkpoint.safetensors").exists()
        kw = {} if resume else {"steps": steps, "seed": seed, "eval_every": steps // 10}
        seabo.finetune(run_dir, env=None if resume else env, out=out, resume=resume, quiet=True, **kw)
    return {"out": str(out), "wall_s": time.perf_counter() - t0}


def evals(folder: Path) -> list[dict]:
    lines = [json.loads(x) for x in (folder / "metrics.jsonl").read_text().splitlines()]
    return [x for x in lines if x["kind"] == "eval"]


def final10(ev: list[dict]) -> float:
    """The mean normalised score of the final 10 evaluations."""
    return float(np.mean([e["normalized_mean"] for e in ev[-10:]]))


def summarize(out: Path, seeds: list[int]) -> None:
    from seabo import stats

    # each policy scored by its last evaluation and by the mean of its final 10 (the paper's)
    scorings = {"last": lambda ev: ev[-1]["normalized_mean"], "final-10 mean": final10}
    keys = ["offline (IQL + SEABO)", "+ online, SEABO reward", "+ online, true reward"]
    rows = {how: {k: [] for k in keys} for how in scorings}
    curves = {k: [] for k in keys[1:]}
    for seed in seeds:
        run_dir = out / f"offline-seed{seed}"
        runs = {keys[0]: evals(run_dir)}
        for env, key in zip(ONLINE_ENVS, keys[1:]):
            runs[key] = evals(run_dir / f"finetune-{env}")
            curves[key].append(
                [(0, runs[keys[0]][-1]["normalized_mean"])] + [(e["step"], e["normalized_mean"]) for e in runs[key]]
            )
        for how, f in scorings.items():
            for key, ev in runs.items():
                rows[how][key].append(f(ev))
    for how, table in rows.items():
        print(f"{'policy (' + how + ')':<34} {'normalized score, mean [95% CI]':>34}  per seed")
        for k, v in table.items():
            est, lo, hi = stats.interval(stats.mean, [np.array(v)], reps=10_000, seed=0)
            print(f"{k:<34} {est:>16.1f} [{lo:.1f}, {hi:.1f}]{'':>6}  {', '.join(f'{x:.1f}' for x in v)}")
    for env in ONLINE_ENVS:
        recs = [json.loads((out / f"offline-seed{s}" / f"finetune-{env}" / "finetune.json").read_text()) for s in seeds]
        sps = [r["online_step"] / r["wall_time_s"] for r in recs]
        wall = np.mean([r["wall_time_s"] for r in recs])
        print(f"online in {env}: {wall:.0f} s per run, {np.mean(sps):.0f} online steps/s")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for k, cs in curves.items():
        if not cs:
            continue
        steps = [s for s, _ in cs[0]]
        ys = np.array([[y for _, y in c] for c in cs])
        ax.plot(steps, ys.mean(0), marker="o", label=k)
        ax.fill_between(steps, ys.mean(0) - ys.std(0), ys.mean(0) + ys.std(0), alpha=0.2)
    off = np.array(rows["last"][keys[0]])
    ax.axhline(off.mean(), color="gray", ls="--", label="offline policy")
    ax.set_xlabel("online env steps")
    ax.set_ylabel("normalized score (true return)")
    ax.set_title(f"IQL + SEABO on Hopper medium, fine-tuned online ({len(seeds)} seeds)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "finetune_curves.png", dpi=100)
    print(f"curves: {out / 'finetune_curves.png'}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--offline-steps", type=int, default=100_000)
    p.add_argument("--online-steps", type=int, default=50_000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--jobs", type=int, default=2, help="runs in parallel (one thread each)")
    p.add_argument("--out", type=Path, default=Path("runs/finetune-check"))
    a = p.parse_args()
    os.environ.setdefault("MINARI_DATASETS_PATH", str(SHARED))
    os.environ.setdefault("RAYON_NUM_THREADS", "1")
    a.out.mkdir(parents=True, exist_ok=True)
    with ProcessPoolExecutor(a.jobs) as pool:
        # each seed's online runs start as soon as its offline run ends, so no worker idles
        pending = {pool.submit(offline, a.out, s, a.offline_steps): ("offline", s) for s in a.seeds}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                what, s = pending.pop(f)
                r = f.result()
                print(f"{what} seed {s}: {r['wall_s']:.0f} s", flush=True)
                if what == "offline":
                    for env in ONLINE_ENVS:
                        pending[pool.submit(online, r["run_dir"], env, s, a.online_steps)] = (f"online {env}", s)
    summarize(a.out, a.seeds)


if __name__ == "__main__":
    main()
