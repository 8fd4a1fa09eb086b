#!/usr/bin/env python3
"""Gradient steps per second of one learner at Hopper shapes (obs 11, action 3, the learner's batch: 256, ReBRAC 1024,
DemoDICE and SMODICE 512, TD7 256):
seabo-learn (Rust; its fused backend and its burn-autodiff backend) next to a PyTorch
implementation of the same update, same number of threads, in one run.

    CARGO_TARGET_DIR=... python benchmarks/bench_update.py
        [--learner iql|td3bc|rebrac|cql|demodice|lobsdice|td7|smodice|dt] [--threads 2] [--baseline EXE]

The PyTorch peers: `iql_torch.py` (IQL written as CORL's `iql.py` is), `td3bc_torch.py` (the
TD3+BC authors' update), `rebrac_torch.py` (CORL's ReBRAC update in PyTorch), `cql_torch.py`
(CORL's CQL update, transcribed: 3 hidden layers of 256, 10 sampled actions) and `demodice_torch.py`
(the DemoDICE authors' update, transcribed: a cost, nu and the actor of 2 hidden layers of 256, with
union, expert and initial-state rows of the batch size each; LobsDICE: its cost on (s, s')) and `td7_torch.py`
(the TD7 authors' offline update, transcribed: the SALE encoder, twin critics and the actor, 256 wide, the
LAP priorities of each batch computed and returned) and `smodice_torch.py` (the SMODICE authors' update,
transcribed: the discriminator's rewards of the batch, the value and the tanh-Gaussian actor 256 wide, the
entropy coefficient, with initial-state rows of the batch size; the discriminator's own training, which runs
before the updates, is not timed) and `dt_torch.py` (the Decision Transformer authors' update, transcribed: 64
windows of 20 steps, 3 blocks 128 wide, torch's own dropout).
For TD3+BC, ReBRAC and TD7 every timed block has an even number of steps, so half of them also update the
actor (and, for TD3+BC and ReBRAC, the targets: policy delay 2; TD7's hard copies are every 250th step).
Builds the Rust side with `cargo build --release -p seabo-learn --example bench_update`.
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
TITLES = {
    "iql": "IQL",
    "td3bc": "TD3+BC",
    "rebrac": "ReBRAC",
    "cql": "CQL",
    "demodice": "DemoDICE",
    "lobsdice": "LobsDICE",
    "td7": "TD7",
    "smodice": "SMODICE",
    "dt": "Decision Transformer",
}
# Each learner's default minibatch (ReBRAC's authors train on 1024, DemoDICE's, LobsDICE's and SMODICE's on 512).
BATCH = {
    "iql": 256,
    "td3bc": 256,
    "rebrac": 1024,
    "cql": 256,
    "demodice": 512,
    "lobsdice": 512,
    "td7": 256,
    "smodice": 512,
    "dt": 64,
}


def build():
    """The bench_update example of this checkout, built."""
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    subprocess.run(
        ["cargo", "build", "--release", "-q", "-p", "seabo-learn", "--example", "bench_update"], cwd=ROOT, check=True
    )
    return target / "release" / "examples" / "bench_update"


def rust(exe, learner, steps, threads, batch, reps, backend, rows=0):
    """The best steps/s of `reps` runs of the bench_update example, and its name; with `rows`,
    each batch drawn from a dataset of that many rows (as `seabo train` samples), else the update
    alone on 16 batches held in cache."""
    env = dict(os.environ, RAYON_NUM_THREADS=str(threads))
    best = None
    for _ in range(reps):
        out = subprocess.run(
            [str(exe), learner, str(steps), str(batch), backend, "deterministic", str(rows)],
            env=env,
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        r = json.loads(out.strip().splitlines()[-1])
        best = r if best is None or r["steps_per_s"] > best["steps_per_s"] else best
    return best["steps_per_s"], best["impl"]


def torch_agent(learner):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    if learner == "td3bc":
        from td3bc_torch import TorchTD3BC

        return TorchTD3BC(11, 3)
    if learner == "rebrac":
        from rebrac_torch import TorchReBRAC

        return TorchReBRAC(11, 3)
    if learner == "cql":
        from cql_torch import TorchCQL

        return TorchCQL(11, 3)
    if learner in ("demodice", "lobsdice"):
        from demodice_torch import TorchDemoDICE

        return TorchDemoDICE(11, 3, cost_key="ss" if learner == "lobsdice" else "sa")
    if learner == "td7":
        from td7_torch import TorchTD7

        return TorchTD7(11, 3)  # the authors' defaults
    if learner == "smodice":
        from smodice_torch import TorchSMODICE

        return TorchSMODICE(11, 3)  # the authors' defaults
    if learner == "dt":
        from dt_torch import TorchDT

        return TorchDT(11, 3)  # the authors' defaults
    from iql_torch import TorchIQL

    return TorchIQL(11, 3)


def demodice_batch(batch, g):
    """A DemoDICE batch: union, expert and initial-state rows, as `TorchDemoDICE.update` reads."""
    import torch

    from demodice_torch import BATCH_KEYS

    return {k: torch.rand(batch, 3 if k.endswith("actions") else 11, generator=g) * 2 - 1 for k in BATCH_KEYS}


def td7_batch(batch, g):
    """A TD7 batch as `TorchTD7.update` reads it (the rows of the other learners' batches)."""
    import torch

    return {
        "observations": torch.rand(batch, 11, generator=g) * 2 - 1,
        "actions": torch.rand(batch, 3, generator=g) * 2 - 1,
        "rewards": torch.rand(batch, 1, generator=g),
        "next_observations": torch.rand(batch, 11, generator=g) * 2 - 1,
        "not_done": torch.ones(batch, 1),
    }


def smodice_batch(batch, g):
    """A SMODICE batch as `TorchSMODICE.update` reads it: rows and as many initial states."""
    import torch

    return {
        "observations": torch.rand(batch, 11, generator=g) * 2 - 1,
        "actions": torch.rand(batch, 3, generator=g) * 2 - 1,
        "next_observations": torch.rand(batch, 11, generator=g) * 2 - 1,
        "not_done": torch.ones(batch, 1),
        "initial_observations": torch.rand(batch, 11, generator=g) * 2 - 1,
    }


def dt_batch(batch, g, k=20):
    """A Decision Transformer batch as `TorchDT.update` reads it: `batch` full windows of `k` steps."""
    import torch

    return {
        "states": torch.rand(batch, k, 11, generator=g) * 2 - 1,
        "actions": torch.rand(batch, k, 3, generator=g) * 2 - 1,
        "returns_to_go": torch.rand(batch, k + 1, 1, generator=g) * 3,
        "timesteps": torch.randint(0, 980, (batch, 1), generator=g) + torch.arange(k),
        "mask": torch.ones(batch, k),
    }


def torch_rate(learner, steps, threads, batch, reps):
    import torch

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    agent = torch_agent(learner)
    g = torch.Generator().manual_seed(1)
    batches = [
        (demodice_batch(batch, g),)
        if learner in ("demodice", "lobsdice")
        else (td7_batch(batch, g),)
        if learner == "td7"
        else (smodice_batch(batch, g),)
        if learner == "smodice"
        else (dt_batch(batch, g), "native")
        if learner == "dt"
        else (
            torch.rand(batch, 11, generator=g) * 2 - 1,
            torch.rand(batch, 3, generator=g) * 2 - 1,
            torch.rand(batch, 1, generator=g),
            torch.rand(batch, 11, generator=g) * 2 - 1,
            torch.ones(batch, 1),
        )
        + ((torch.rand(batch, 3, generator=g) * 2 - 1,) if learner == "rebrac" else ())
        for _ in range(16)
    ]
    for i in range(30):
        agent.update(*batches[i % 16])
    best = 0.0
    for _ in range(reps):
        t = time.perf_counter()
        for i in range(steps):
            agent.update(*batches[i % 16])
        best = max(best, steps / (time.perf_counter() - t))
    return best, torch.__version__


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--learner", choices=sorted(TITLES), default="iql")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--batch", type=int, help="minibatch size [default: the learner's: 256, ReBRAC 1024]")
    ap.add_argument("--reps", type=int, default=3, help="timed repetitions; the best is reported")
    ap.add_argument("--backends", default="fused,burn", help="seabo-learn backends to time")
    ap.add_argument(
        "--baseline",
        type=pathlib.Path,
        metavar="EXE",
        help="also time this bench_update binary's fused backend (one built from an earlier commit), for a"
        " before/after comparison in the same run",
    )
    a = ap.parse_args()
    if a.baseline and not a.baseline.is_file():
        ap.error(f"--baseline {a.baseline}: no such file (build the example at the earlier commit and copy it)")
    a.batch = a.batch or BATCH[a.learner]
    steps = a.steps + a.steps % 2 if a.learner in ("td3bc", "rebrac", "td7") else a.steps
    load0 = os.getloadavg()[0]
    exe = build()
    rows = [rust(exe, a.learner, steps, a.threads, a.batch, a.reps, b) for b in a.backends.split(",") if b]
    if a.baseline:
        r, _ = rust(a.baseline, a.learner, steps, a.threads, a.batch, a.reps, "fused")
        rows.append((r, "baseline (fused)"))
    t, tv = torch_rate(a.learner, steps, a.threads, a.batch, a.reps)
    load1 = os.getloadavg()[0]
    print(
        f"{TITLES[a.learner]} update, Hopper shapes, batch {a.batch}, {a.threads} thread(s), best of {a.reps} x"
        f" {steps} steps (1-min load average {load0:.2f} at the start, {load1:.2f} at the end)"
    )
    print(f"{'implementation':<28}{'steps/s':>10}{'ms/step':>10}{'vs torch':>10}")
    for r, name in rows:
        print(f"{name:<28}{r:>10.1f}{1000 / r:>10.2f}{r / t:>9.2f}x")
    print(f"{'PyTorch ' + tv + ' (CPU)':<28}{t:>10.1f}{1000 / t:>10.2f}{1.0:>9.2f}x")


if __name__ == "__main__":
    main()
