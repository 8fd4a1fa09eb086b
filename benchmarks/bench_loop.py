#!/usr/bin/env python3
"""What the training loop costs: `seabo train`'s gradient steps per second beside the pure update's
(`bench_update`, the learner alone on batches it holds) for each learner, in one run, with the
ratio, and PyTorch's update where bench_update.py has a peer.

    MINARI_DATASETS_PATH=../shared/minari python benchmarks/bench_loop.py
        [--learners iql,td3bc,bc,rebrac,cql,demodice,td7]
        [--reps 3] [--threads 2] [--scale 1.0] [--no-torch] [--seabo EXE] [--update-exe EXE]

`seabo train` runs on the shared Hopper data (`seabo-bench/hopper/medium-v0` with SEABO rewards
from `seabo-bench/hopper/expert-v0`; BC without them; DemoDICE on that expert's demonstrations),
evaluation off (`--no-eval`), one checkpoint at the end.
Its rate is the difference of two runs, `(long - short) / (t_long - t_short)` in wall-clock time
of the whole command, so loading, relabelling, start-up and the final checkpoint cancel out:
what is left is every step of the loop (sampling, the update, logging, the progress bar). Beside
it, the update alone twice: on 16 batches held in cache, and on batches drawn from a dataset of
medium-v0's size (the loop's sampling without the rest of the loop), which separates the cost of
sampling from a dataset that does not fit in cache from the loop's own. Each repetition times
the updates, the short and the long run back to back; the best repetition of each is reported,
with the load average around the run. Builds `seabo` and the `bench_update` example
of this checkout with cargo (`--seabo` and `--update-exe` time other executables instead, e.g.
ones built from an earlier commit).
"""

import argparse
import json
import os
import pathlib
import platform
import subprocess
import tempfile
import time

from bench_update import BATCH, ROOT, TITLES, build, rust, torch_rate

LEARNERS = ["iql", "td3bc", "bc", "rebrac", "cql", "demodice", "td7"]
TITLES = {**TITLES, "bc": "BC"}
BATCH = {**BATCH, "bc": 256}
# (short, long) run lengths: about 3 s and 25-35 s of steps on 2 Zen 1 cores.
STEPS = {
    "iql": (500, 3500),
    "td3bc": (500, 3500),
    "bc": (1000, 9000),
    "rebrac": (100, 800),
    "cql": (20, 140),
    "demodice": (60, 700),
    "td7": (60, 700),
}
# Timed steps of the update alone (a few seconds' worth).
UPDATE_STEPS = {"rebrac": 60, "cql": 40, "demodice": 80, "td7": 80}
DATASET, EXPERT = "seabo-bench/hopper/medium-v0", "seabo-bench/hopper/expert-v0"
# Transitions of DATASET (`seabo info`).
DATASET_ROWS = 200_066


def build_seabo():
    """The `seabo` binary of this checkout, built."""
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "seabo-cli"], cwd=ROOT, check=True)
    return target / "release" / "seabo"


def train_seconds(seabo, learner, steps, threads, tmp):
    """Wall-clock seconds of one `seabo train` of `steps` steps, and the steps/s it reports."""
    out = pathlib.Path(tmp) / f"{learner}-{steps}-{time.monotonic_ns()}"
    # BC trains on no rewards and takes no expert
    expert = [] if learner == "bc" else ["--expert", EXPERT]
    cmd = [str(seabo), "train", DATASET, *expert, "--algo", learner, "--out", str(out)]
    cmd += ["--steps", str(steps), "--checkpoint-every", "0", "--no-eval", "--json"]
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    t = time.perf_counter()
    r = subprocess.run(cmd, env=env, check=False, capture_output=True, text=True)
    secs = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{r.stderr.strip()}")
    return secs, json.loads(r.stdout.strip().splitlines()[-1])["steps_per_second"]


def loop_rate(seabo, learner, threads, scale, tmp):
    """`seabo train`'s steps/s from a short and a long run (their difference), and the long run's own figure."""
    short, long = (2 * max(1, round(n * scale / 2)) for n in STEPS[learner])
    t_short, _ = train_seconds(seabo, learner, short, threads, tmp)
    t_long, reported = train_seconds(seabo, learner, long, threads, tmp)
    return (long - short) / (t_long - t_short), reported


def measure(a, seabo, exe):
    """{learner: (best update steps/s, best update-on-sampled-batches steps/s, best loop steps/s,
    best in-process steps/s, every loop figure)}."""
    found = {k: ([], [], [], []) for k in a.learners}
    with tempfile.TemporaryDirectory(prefix="bench-loop-") as tmp:
        for _ in range(a.reps):
            for k in a.learners:
                update, sampled, loop, reported = found[k]
                steps = UPDATE_STEPS.get(k, 300)
                update.append(rust(exe, k, steps, a.threads, BATCH[k], 1, "fused")[0])
                sampled.append(rust(exe, k, steps, a.threads, BATCH[k], 1, "fused", rows=DATASET_ROWS)[0])
                lr, rep = loop_rate(seabo, k, a.threads, a.scale, tmp)
                loop.append(lr)
                reported.append(rep)
    return {k: (max(u), max(s), max(lo), max(r), lo) for k, (u, s, lo, r) in found.items()}


def cpu_model():
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--learners", default=",".join(LEARNERS), help="comma list of " + ", ".join(LEARNERS))
    ap.add_argument("--reps", type=int, default=3, help="repetitions; the best of each figure is reported")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--scale", type=float, default=1.0, help="multiply the run lengths (500 and 3500 steps for IQL)")
    ap.add_argument("--no-torch", action="store_true", help="leave out the PyTorch peers")
    ap.add_argument("--seabo", type=pathlib.Path, metavar="EXE", help="time this seabo executable's train")
    ap.add_argument("--update-exe", type=pathlib.Path, metavar="EXE", help="time this bench_update binary")
    a = ap.parse_args()
    a.learners = [k for k in a.learners.split(",") if k]
    bad = [k for k in a.learners if k not in LEARNERS]
    if bad:
        ap.error(f"--learners: unknown {', '.join(bad)} (choose from {', '.join(LEARNERS)})")
    for flag, exe in (("--seabo", a.seabo), ("--update-exe", a.update_exe)):
        if exe and not exe.is_file():
            ap.error(f"{flag} {exe}: no such file")
    if not os.environ.get("MINARI_DATASETS_PATH"):
        ap.error("set MINARI_DATASETS_PATH to the folder holding the seabo-bench/hopper datasets")
    exe = a.update_exe or build()
    seabo = a.seabo or build_seabo()
    load0 = os.getloadavg()[0]
    rows = measure(a, seabo, exe)
    torch = {}
    if not a.no_torch:
        torch = {k: torch_rate(k, UPDATE_STEPS.get(k, 300), a.threads, BATCH[k], 3)[0] for k in a.learners if k != "bc"}
    load1 = os.getloadavg()[0]
    print(
        f"Training loop against the update, Hopper medium + SEABO, {a.threads} thread(s), best of {a.reps};"
        f" {cpu_model()}; 1-min load average {load0:.2f} at the start, {load1:.2f} at the end"
    )
    cols = ["learner", "update (steps/s)", "update, sampled", "`seabo train` (steps/s)", "loop / update"]
    cols += ["loop / sampled", "in-process"]
    cols += ["every loop run", "PyTorch", "loop / PyTorch"]
    print("| " + " | ".join(cols) + " |")
    print("|---" * len(cols) + "|")
    for k, (u, sa, lo, rep, every) in rows.items():
        t = torch.get(k)
        peer = f"{t:.1f} | {lo / t:.2f}x" if t else "- | -"
        runs = ", ".join(f"{x:.1f}" for x in every)
        ratios = f"{lo / u:.3f} | {lo / sa:.3f}"
        print(f"| {TITLES[k]} | {u:.1f} | {sa:.1f} | {lo:.1f} | {ratios} | {rep:.1f} | {runs} | {peer} |")


if __name__ == "__main__":
    main()
