"""Ray's overhead in `seabo sweep`: the same grid of short training runs (1) one after another in
a plain Python loop of `seabo.train` calls, (2) through `seabo.sweep` on a local Ray cluster one
run at a time with every core (the loop's schedule, so the difference is Ray's own cost:
starting the cluster, workers, task dispatch, markers), and (3) through `seabo.sweep` with one
core per run, as many at once as there are cores (the default). Printed side by side.

    MINARI_DATASETS_PATH=../shared/minari python benchmarks/bench_sweep.py --steps 2000 --seeds 2

Needs Ray (pip install "seabo[sweep]") and the shared Hopper datasets.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--datasets", nargs="+", default=["seabo-bench/hopper/medium-v0", "seabo-bench/hopper/mixed-v0"])
    ap.add_argument("--expert", default="seabo-bench/hopper/expert-v0")
    ap.add_argument("--hidden-size", type=int, default=64)
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--eval-episodes", type=int, default=0, help="episodes of the one evaluation at the end (0: none)")
    ap.add_argument("--only", choices=["loop", "ray-serial", "ray-parallel"], nargs="+")
    ap.add_argument("--keep", help="keep the run directories here")
    a = ap.parse_args()

    cores = os.cpu_count() or 1
    os.environ.setdefault("RAYON_NUM_THREADS", str(cores))  # the loop's runs use every core
    import seabo
    from seabo.sweep import expand, sweep

    train = {"steps": a.steps, "hidden_size": a.hidden_size, "batch_size": a.batch_size, "checkpoint_every": 0}
    if a.eval_episodes:
        train.update(eval_every=0, eval_episodes=a.eval_episodes)
    else:
        train["no_eval"] = True
    spec = {
        "name": "bench",
        "seeds": a.seeds,
        "datasets": a.datasets,
        "train": train,
        "methods": {"iql": {}, "iql-seabo": {"expert": a.expert}},
    }
    points = expand(spec)
    root = Path(a.keep or tempfile.mkdtemp(prefix="bench_sweep_"))
    rows = []
    only = set(a.only or ["loop", "ray-serial", "ray-parallel"])

    if "loop" in only:
        t0 = time.time()
        for p in points:
            seabo.train(p["dataset"], out=root / "loop" / p["name"], quiet=True, **p["flags"])
        rows.append(("plain loop of seabo.train", f"1 x {cores} threads", time.time() - t0))
    if "ray-serial" in only:
        t0 = time.time()
        sweep(spec, out=root / "ray-serial", threads_per_run=cores, max_parallel=1, progress=False)
        rows.append(("seabo.sweep on Ray, one run at a time", f"1 x {cores} threads", time.time() - t0))
    if "ray-parallel" in only:
        t0 = time.time()
        sweep(spec, out=root / "ray-parallel", threads_per_run=1, progress=False)
        rows.append(("seabo.sweep on Ray (default)", f"{cores} x 1 thread", time.time() - t0))

    print(
        f"{len(points)} runs ({len(a.datasets)} datasets x 2 methods x {a.seeds} seeds), {a.steps} steps each, "
        f"hidden {a.hidden_size}, batch {a.batch_size}, {cores} cores, load average "
        f"{os.getloadavg()[0]:.1f}"
    )
    base = rows[0][2] if rows else 1.0
    print("| how | runs at once x threads | wall time (s) | vs the first row |")
    print("|---|---|---|---|")
    for how, par, t in rows:
        print(f"| {how} | {par} | {t:.1f} | {t / base:.2f}x |")
    if not a.keep:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
