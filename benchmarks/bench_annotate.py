"""Benchmark: `seabo annotate` on a 1M-step Minari dataset (read, search, write a new dataset)
next to the time Minari's own Python loader takes just to read the same dataset; and, with
--scale, its peak memory and wall time at several sizes (it streams the dataset in chunks).

    python benchmarks/bench_annotate.py [--steps 1000000] [--format hdf5|arrow] [--repeat 3]
    python benchmarks/bench_annotate.py --scale 1000000 10000000 [--format hdf5] [--tmp DIR]

Builds the big dataset from ../shared/minari's Hopper medium-v0 episodes (repeated) in a
temporary MINARI_DATASETS_PATH (under --tmp, default $BENCH_TMP or the system's temporary
folder; a 10M-step dataset and its annotated copy take about 3.5 GB); the expert is expert-v0's
best episode. Targets: ratio <= 2; at 10M steps a peak RSS under 1 GiB and ~10x the 1M time.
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


def annotate_args(dataset_id: str, fmt: str | None) -> list[str]:
    args = [
        seabo_bin(),
        "annotate",
        dataset_id,
        "--expert",
        "bench/hopper/expert-v0",
        "--out",
        "bench/hopper/big-seabo-v0",
        "--force",
        "--json",
    ]
    return args + (["--format", fmt] if fmt else [])


def seabo_annotate(dataset_id: str, fmt: str | None) -> tuple[float, dict]:
    t = time.perf_counter()
    p = subprocess.run(annotate_args(dataset_id, fmt), env=os.environ, capture_output=True, text=True, check=True)
    return time.perf_counter() - t, json.loads(p.stdout)


def measured(args: list[str]) -> tuple[float, int, str]:
    """Runs `args`; its wall time (s), its peak RSS (bytes, the child's own rusage) and stdout."""
    with tempfile.TemporaryFile("w+") as err:
        t = time.perf_counter()
        p = subprocess.Popen(args, env=os.environ, stdout=subprocess.PIPE, stderr=err, text=True)
        out = p.stdout.read()
        _, status, usage = os.wait4(p.pid, 0)  # not p.wait(): wait4 gives this child's own rusage
        wall = time.perf_counter() - t
        p.returncode = os.waitstatus_to_exitcode(status)
        if p.returncode != 0:
            err.seek(0)
            raise RuntimeError(f"{' '.join(args)} failed ({p.returncode}):\n{err.read()}")
    return wall, usage.ru_maxrss * 1024, out


def prepare(root: pathlib.Path, steps: int, fmt: str) -> str:
    """The big dataset of `steps` steps under `root`, in `fmt`."""
    big = build_big(root, steps)
    if fmt == "arrow":
        subprocess.run(
            [seabo_bin(), "convert", big, "--format", "arrow", "--out", "bench/hopper/big-arrow-v0", "--quiet"],
            check=True,
            stdout=subprocess.DEVNULL,
        )
        shutil.rmtree(root / big)
        big = "bench/hopper/big-arrow-v0"
    return big


def scale(sizes: list[int], fmt: str, tmp: str | None) -> None:
    """Peak RSS and wall time of `seabo annotate` at each size, one run each."""
    where = tmp or tempfile.gettempdir()
    need = 2 * max(sizes) * 180  # the source and its annotated copy, ~150-180 bytes per Hopper step
    free = shutil.disk_usage(where).free
    if free < need * 1.2:
        sys.exit(f"not enough disk under {where}: {free / 1e9:.1f} GB free, ~{need / 1e9:.1f} GB needed")
    print(f"seabo annotate, {fmt} source -> {fmt}, expert: 1 episode (1000 transitions); {os.cpu_count()} CPUs")
    print(f"{'steps':>10} {'episodes':>9} {'wall (s)':>9} {'s / 1M steps':>13} {'peak RSS (MiB)':>15}")
    rows = []
    for steps in sizes:
        with tempfile.TemporaryDirectory(dir=tmp) as d:
            root = pathlib.Path(d)
            os.environ["MINARI_DATASETS_PATH"] = str(root)
            big = prepare(root, steps, fmt)
            wall, rss, out = measured(annotate_args(big, None))
            rep = json.loads(out)
            rows.append((rep["steps"], wall))
            per = wall / rep["steps"] * 1e6
            print(f"{rep['steps']:>10} {rep['episodes']:>9} {wall:>9.2f} {per:>13.2f} {rss / 2**20:>15.0f}", flush=True)
    if len(rows) > 1:
        (s0, t0), (s1, t1) = rows[0], rows[-1]
        print(f"time ratio {t1 / t0:.2f} for {s1 / s0:.2f}x the steps")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1_000_000)
    ap.add_argument("--format", choices=["hdf5", "arrow"], default="hdf5", help="storage of the big dataset")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scale", type=int, nargs="+", metavar="STEPS", help="peak RSS and time at these sizes instead")
    ap.add_argument("--tmp", default=os.environ.get("BENCH_TMP"), help="where the datasets are built")
    a = ap.parse_args()
    if a.scale:
        return scale(a.scale, a.format, a.tmp)
    with tempfile.TemporaryDirectory(dir=a.tmp) as tmp:
        root = pathlib.Path(tmp)
        os.environ["MINARI_DATASETS_PATH"] = str(root)
        big = prepare(root, a.steps, a.format)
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
