"""Benchmark: `seabo annotate` on a 1M-step Minari dataset (read, search, write a new dataset)
next to the time Minari's own Python loader takes just to read the same dataset.

    python benchmarks/bench_annotate.py [--steps 1000000] [--format hdf5|arrow] [--repeat 3]

Builds the big dataset from ../shared/minari's Hopper medium-v0 episodes (repeated) in a
temporary MINARI_DATASETS_PATH; the expert is expert-v0's best episode. Target: ratio <= 2.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

import h5py

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1] / "tests"))
from _seabo_cli import SHARED, seabo_bin  # noqa: E402


def build_big(root: pathlib.Path, steps: int) -> str:
    src_dir = SHARED / "seabo-bench/hopper/medium-v0/data"
    out_dir = root / "bench/hopper/big-v0/data"
    out_dir.mkdir(parents=True)
    meta = json.loads((src_dir / "metadata.json").read_text())
    total_eps = total_steps = 0
    with (
        h5py.File(src_dir / "main_data.hdf5", "r") as src,
        h5py.File(out_dir / "main_data.hdf5", "w", track_order=True) as dst,
    ):
        n_src = len(src.keys())
        while total_steps < steps:
            g = src[f"episode_{total_eps % n_src}"]
            src.copy(g, dst, name=f"episode_{total_eps}")
            dst[f"episode_{total_eps}"].attrs["id"] = total_eps
            total_steps += int(g.attrs["total_steps"])
            total_eps += 1
    meta.update(dataset_id="bench/hopper/big-v0", total_episodes=total_eps, total_steps=total_steps)
    (out_dir / "metadata.json").write_text(json.dumps(meta))
    shutil.copytree(SHARED / "seabo-bench/hopper/expert-v0", root / "bench/hopper/expert-v0")
    m = json.loads((root / "bench/hopper/expert-v0/data/metadata.json").read_text())
    (root / "bench/hopper/expert-v0/data").chmod(0o755)
    (root / "bench/hopper/expert-v0/data/metadata.json").chmod(0o644)
    m["dataset_id"] = "bench/hopper/expert-v0"
    (root / "bench/hopper/expert-v0/data/metadata.json").write_text(json.dumps(m))
    return "bench/hopper/big-v0"


def minari_read(dataset_id: str) -> float:
    """Seconds for Minari to open the dataset and read every episode's arrays."""
    code = (
        f"import time, minari; t = time.perf_counter(); ds = minari.load_dataset({dataset_id!r}); n = 0\n"
        "for e in ds.iterate_episodes(): n += len(e.rewards) + e.observations.size + e.actions.size\n"
        "print(time.perf_counter() - t)"
    )
    out = subprocess.run([sys.executable, "-c", code], env=os.environ, capture_output=True, text=True, check=True)
    return float(out.stdout.strip())


def seabo_annotate(dataset_id: str, fmt: str | None) -> tuple[float, dict]:
    out_id = "bench/hopper/big-seabo-v0"
    args = [
        seabo_bin(),
        "annotate",
        dataset_id,
        "--expert",
        "bench/hopper/expert-v0",
        "--out",
        out_id,
        "--force",
        "--json",
    ]
    if fmt:
        args += ["--format", fmt]
    t = time.perf_counter()
    p = subprocess.run(args, env=os.environ, capture_output=True, text=True, check=True)
    return time.perf_counter() - t, json.loads(p.stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--format", choices=["hdf5", "arrow"], default="hdf5", help="storage of the big dataset")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(dir=os.environ.get("BENCH_TMP")) as tmp:
        root = pathlib.Path(tmp)
        os.environ["MINARI_DATASETS_PATH"] = str(root)
        big = build_big(root, a.steps)
        if a.format == "arrow":
            subprocess.run(
                [seabo_bin(), "convert", big, "--format", "arrow", "--out", "bench/hopper/big-arrow-v0", "--quiet"],
                check=True,
            )
            big = "bench/hopper/big-arrow-v0"
        reads = [minari_read(big) for _ in range(a.repeat)]
        runs = [seabo_annotate(big, None) for _ in range(a.repeat)]
        rep = runs[-1][1]
        t_read, t_seabo = statistics.median(reads), statistics.median(r[0] for r in runs)
        print(
            f"dataset: {big} ({a.format}), {rep['episodes']} episodes, {rep['steps']} steps; "
            f"expert {rep['expert']['transitions']} transitions; {os.cpu_count()} CPUs"
        )
        times = ", ".join(f"{x:.2f}" for x in reads)
        print(f"{'minari.load_dataset + iterate_episodes (read only)':<55} {t_read:8.2f} s  (runs: {times})")
        times = ", ".join(f"{r[0]:.2f}" for r in runs)
        print(f"{'seabo annotate (read + search + write new dataset)':<55} {t_seabo:8.2f} s  (runs: {times})")
        print(f"ratio seabo / minari-read: {t_seabo / t_read:.2f}  (target <= 2)")


if __name__ == "__main__":
    main()
