#!/usr/bin/env python3
"""CQL's PyTorch reference at the length of the `hopper-cql` sweep: `TorchCQL` (cql_torch.py,
CORL's update) trained on the data, preprocessing, sizes and evaluation protocol of
`benchmarks/sweeps/hopper-cql.toml`, printed beside the sweep's seabo runs.

    MINARI_DATASETS_PATH=../shared/minari python benchmarks/cql_reference.py \
        --seeds 0 1 2 --parallel 2 --seabo-runs runs/sweeps/hopper-cql --out runs/hopper-cql-torch

What it matches, from seabo's code:
- transitions (s, a, r, s') of every Minari episode of `seabo-bench/hopper/medium-v0`,
  not_done = 1 - termination (a truncated episode's last transition is bootstrapped);
- true rewards: CQL's locomotion scaling `r * 1000 / (max - min episode return)`; SEABO rewards
  (`seabo annotate --expert seabo-bench/hopper/expert-v0`, its default labeller and the expert's
  best episode, written to a temporary folder): unscaled; then the learner's own
  `r * reward_scale + reward_bias` (5, -1) inside the update;
- states `(s - mean) / (std + 1e-3)` (population std over the dataset's observations) for s, s'
  and the observations the policy acts on;
- 2 hidden layers of 64 units for the actor and each critic, CQL's other settings the defaults;
  256 rows per minibatch, drawn uniformly with replacement (torch's generator, seeded by the seed);
- evaluation every `--eval-every` steps: `--episodes` episodes of the dataset's evaluation env,
  the action tanh(mean) of the actor, episode i reset with seed `seed * 1000003 + step + i`
  (seabo's `eval_seed`), normalized by the dataset's `ref_min_score` / `ref_max_score`.

Each run is scored by the mean of its final 10 evaluations (seabo report's final10). One JSON per
run (its evaluation curve) goes to `--out`; a rerun skips the runs already there. `--smoke`: 200
steps, one episode, one seed.
"""

import argparse
import json
import math
import multiprocessing
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

import minari
import numpy as np
import torch
from cql_torch import TorchCQL
from seabo.report import DEFAULT_SCORING, run_score
from seabo.runfiles import read_jsonl

DATASET = "seabo-bench/hopper/medium-v0"
EXPERT = "seabo-bench/hopper/expert-v0"
# sweep method name -> table label
METHODS = {"cql": "CQL (true rewards)", "cql-seabo": "CQL + SEABO"}
SIZES = {"hidden_size": 64, "actor_layers": 2, "critic_layers": 2}
STATE_STD_EPS = 1e-3
BATCH = 256
SEED_MASK = 2**64 - 1


def annotate(tmp: pathlib.Path) -> pathlib.Path:
    """`DATASET` relabelled with SEABO rewards against `EXPERT` by `seabo annotate` under `tmp`;
    the relabelled dataset's data folder."""
    out_id = "seabo-bench/hopper/medium-seabo-v0"
    cmd = [sys.executable, "-m", "seabo", "annotate", DATASET, "--expert", EXPERT, "--out", out_id]
    p = subprocess.run([*cmd, "--root", str(tmp), "--json", "-q"], capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{p.stderr}")
    return tmp / out_id / "data"


def transitions(ds) -> dict:
    """seabo's flat transitions of a Minari dataset: s, a, r, s', termination flags, and each
    episode's return (seabo's episodes end at a termination or truncation, and at the end of
    every recorded episode)."""
    cols = {k: [] for k in ("s", "a", "r", "s2", "term")}
    returns = []
    for e in ds.iterate_episodes():
        obs = np.asarray(e.observations, dtype=np.float64)
        cols["s"].append(obs[:-1])
        cols["s2"].append(obs[1:])
        cols["a"].append(np.clip(np.asarray(e.actions, dtype=np.float64), -1.0, 1.0))
        cols["r"].append(np.asarray(e.rewards, dtype=np.float64))
        cols["term"].append(np.asarray(e.terminations, dtype=bool))
        ends = np.flatnonzero(np.asarray(e.terminations) | np.asarray(e.truncations))
        cuts = [0, *[i + 1 for i in ends if i + 1 < len(e.rewards)], len(e.rewards)]
        returns += [float(e.rewards[a:b].sum()) for a, b in zip(cuts, cuts[1:])]
    out = {k: np.concatenate(v) for k, v in cols.items()}
    out["returns"] = np.asarray(returns)
    return out


def check_hopper(ds) -> None:
    """The evaluation maps actions as in [-1, 1]: refuse a dataset whose action space is other."""
    space = ds.spec.action_space
    if not (np.all(space.low == -1.0) and np.all(space.high == 1.0)):
        sys.exit(f"{DATASET}: actions bounded by {space.low}..{space.high}; this reference expects [-1, 1]")


def references(ds) -> tuple[float, float]:
    """The dataset's `ref_min_score`, `ref_max_score` (seabo's score reference "dataset")."""
    meta = ds.storage.metadata
    if meta.get("ref_min_score") is None or meta.get("ref_max_score") is None:
        sys.exit(f"{DATASET} records no ref_min_score / ref_max_score")
    return float(meta["ref_min_score"]), float(meta["ref_max_score"])


def training_tensors(method: str, data_path: str) -> dict:
    """The training arrays of `method` as float32 tensors: states normalised, rewards scaled
    as seabo scales them for CQL; the normalisation's mean and std (float64)."""
    ds = minari.MinariDataset(data_path)
    check_hopper(ds)
    t = transitions(ds)
    r = t["r"]
    if method == "cql":  # RewardScaling::Locomotion on the dataset's rewards; SEABO's: none
        r = r * 1000.0 / (t["returns"].max() - t["returns"].min())
    mean = t["s"].mean(axis=0)
    std = t["s"].std(axis=0) + STATE_STD_EPS
    f32 = lambda x: torch.as_tensor(np.asarray(x, dtype=np.float32))  # noqa: E731
    return {
        "s": f32((t["s"] - mean) / std),
        "a": f32(t["a"]),
        "r": f32(r),
        "s2": f32((t["s2"] - mean) / std),
        "not_done": f32(1.0 - t["term"]),
        "mean": mean,
        "std": std,
        "refs": references(ds),
        "env": ds.recover_environment(eval_env=True),
    }


def evaluate(agent: TorchCQL, d: dict, episodes: int, seed: int, step: int) -> dict:
    """`episodes` episodes of the deterministic policy tanh(mean), episode i from seabo's
    evaluation seed `seed * 1000003 + step + i`; returns and normalized scores."""
    env, (lo, hi) = d["env"], d["refs"]
    returns = []
    for i in range(episodes):
        obs, _ = env.reset(seed=(seed * 1_000_003 + step + i) & SEED_MASK)
        ret, done = 0.0, False
        while not done:
            x = torch.as_tensor(((np.asarray(obs, dtype=np.float64) - d["mean"]) / d["std"]).astype(np.float32))
            with torch.no_grad():
                action = torch.tanh(agent.actor(x)[: agent.act_dim]).numpy()
            obs, reward, terminated, truncated, _ = env.step(action)
            ret += float(reward)
            done = terminated or truncated
        returns.append(ret)
    normalized = [100.0 * (r - lo) / (hi - lo) for r in returns]
    return {"step": step, "returns": returns, "normalized": normalized, "normalized_mean": statistics.fmean(normalized)}


def train_run(job: dict) -> dict:
    """One run: `TorchCQL` on `job["method"]`'s data for `job["steps"]` steps; its record,
    also written to `job["path"]`."""
    torch.set_num_threads(1)
    torch.manual_seed(job["seed"])
    d = training_tensors(job["method"], job["data"])
    agent = TorchCQL(d["s"].shape[1], d["a"].shape[1], **SIZES)
    n, evals, t0 = d["s"].shape[0], [], time.time()
    for step in range(1, job["steps"] + 1):
        rows = torch.randint(n, (BATCH,))
        agent.update(*(d[k][rows] for k in ("s", "a", "r", "s2", "not_done")))
        if step % job["eval_every"] == 0 or step == job["steps"]:
            evals.append(evaluate(agent, d, job["episodes"], job["seed"], step))
    d["env"].close()
    return save_record(job, evals, t0, METHODS[job["method"]])


#: The settings of a job that its record repeats, and that a finished record must match.
JOB_KEYS = ("method", "seed", "steps", "eval_every", "episodes")


def save_record(job: dict, evals: list[dict], t0: float, label: str, **extra) -> dict:
    """A finished run's record: `job`'s settings, its evaluations, its wall time since `t0`,
    torch's version, `extra` and its final-10 score; written to `job["path"]` through a temporary
    file and announced under `label`."""
    rec = {k: job[k] for k in JOB_KEYS}
    rec.update(evals=evals, wall_s=time.time() - t0, torch=torch.__version__, **extra)
    rec["score"] = run_score([e["normalized_mean"] for e in evals], DEFAULT_SCORING)
    tmp = pathlib.Path(job["path"]).with_suffix(".tmp")
    tmp.write_text(json.dumps(rec, indent=1))
    tmp.rename(job["path"])
    print(f"{label} seed {job['seed']}: {rec['score']:.1f} in {rec['wall_s']:.0f} s", flush=True)
    return rec


def finished(path: pathlib.Path, job: dict) -> dict | None:
    """The record at `path` when it is a finished run of `job`'s settings."""
    if not path.exists():
        return None
    rec = json.loads(path.read_text())
    same = all(rec.get(k) == job[k] for k in JOB_KEYS)
    return rec if same else None


def seabo_scores(runs: pathlib.Path, method: str, seeds: list[int]) -> dict[int, float]:
    """The sweep's final10 score of each seed of `method` that has evaluations (any dataset
    folder under `runs/runs`)."""
    out = {}
    for seed in seeds:
        for metrics in sorted(runs.glob(f"runs/*/{method}/seed{seed}/metrics.jsonl")):
            evals = [r["normalized_mean"] for r in read_jsonl(metrics) if r.get("kind") == "eval"]
            if evals:
                out[seed] = run_score(evals, DEFAULT_SCORING)
    return out


def cell(scores: dict[int, float], seeds: list[int]) -> tuple[str, str]:
    """`mean [min, max]` and the per-seed values of one side."""
    if not scores:
        return "-", "-"
    v = list(scores.values())
    per_seed = ", ".join(f"{scores[s]:.1f}" if s in scores else "-" for s in seeds)
    return f"{statistics.fmean(v):.1f} [{min(v):.1f}, {max(v):.1f}]", per_seed


def table(torch_scores: dict, seabo: dict, seeds: list[int], methods: dict = METHODS) -> str:
    """The Markdown table of both sides, one row per method of `methods` (name -> label)."""
    lines = [
        f"| method | seabo: mean [min, max] | seabo per seed ({', '.join(map(str, seeds))}) "
        "| PyTorch: mean [min, max] | PyTorch per seed |",
        "|---|---|---|---|---|",
    ]
    for m, label in methods.items():
        (sm, sp), (tm, tp) = cell(seabo[m], seeds), cell(torch_scores[m], seeds)
        lines.append(f"| {label} | {sm} | {sp} | {tm} | {tp} |")
    return "\n".join(lines)


def parse_args(
    doc: str = __doc__, name: str = "cql", steps: int = 10_000, methods: dict = METHODS, eval_every: int = 1000
) -> argparse.Namespace:
    """The command line of a learning-check reference (this one's, or another learner's: its
    docstring `doc`, its sweep `hopper-{name}`, its length `steps`, `methods` and evaluation
    interval `eval_every`)."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=steps)
    ap.add_argument("--eval-every", type=int, default=eval_every)
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--methods", nargs="+", default=list(methods), choices=list(methods))
    ap.add_argument("--parallel", type=int, default=2, help="runs at a time (one torch thread each)")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path(f"runs/hopper-{name}-torch"))
    ap.add_argument("--seabo-runs", type=pathlib.Path, default=pathlib.Path(f"runs/sweeps/hopper-{name}"))
    ap.add_argument("--smoke", action="store_true", help="200 steps, 1 episode, 1 seed")
    a = ap.parse_args()
    if a.smoke:
        a.steps, a.eval_every, a.episodes, a.seeds = 200, 100, 1, a.seeds[:1]
    if min(a.steps, a.eval_every, a.episodes, a.parallel) < 1:
        ap.error("--steps, --eval-every, --episodes and --parallel must be at least 1")
    if not os.environ.get("MINARI_DATASETS_PATH"):
        ap.error("set MINARI_DATASETS_PATH to the folder holding seabo-bench/hopper (e.g. ../shared/minari)")
    return a


def main(a: argparse.Namespace | None = None, methods: dict = METHODS, train=train_run, name: str = "cql"):
    """Trains every run of `a.methods` x `a.seeds` not already in `a.out` with `train` (a
    module-level function of one job: on the dataset's true rewards, or on SEABO's for a method
    named `*-seabo`), `a.parallel` at a time, and prints the table beside seabo's runs."""
    a = a or parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    base = pathlib.Path(os.environ["MINARI_DATASETS_PATH"]) / DATASET / "data"
    with tempfile.TemporaryDirectory(prefix=f"{name}-reference-") as tmp:
        seabo_data = annotate(pathlib.Path(tmp)) if any(m.endswith("-seabo") for m in a.methods) else None
        jobs, records = [], []
        for m in a.methods:
            for seed in a.seeds:
                job = dict(method=m, seed=seed, steps=a.steps, eval_every=a.eval_every, episodes=a.episodes)
                job.update(
                    data=str(seabo_data if m.endswith("-seabo") else base), path=str(a.out / f"{m}-s{seed}.json")
                )
                rec = finished(pathlib.Path(job["path"]), job)
                if rec:
                    records.append(rec)
                else:
                    jobs.append(job)
        t0 = time.time()
        with multiprocessing.get_context("spawn").Pool(min(a.parallel, max(len(jobs), 1))) as pool:
            records += pool.map(train, jobs, chunksize=1)
    print(f"\n{len(jobs)} runs trained in {time.time() - t0:.0f} s ({a.parallel} at a time)\n")
    torch_scores = {m: {r["seed"]: r["score"] for r in records if r["method"] == m} for m in methods}
    seabo = {m: seabo_scores(a.seabo_runs, m, a.seeds) for m in methods}
    print(table(torch_scores, seabo, a.seeds, methods))
    nan = [f"{r['method']} seed {r['seed']}" for r in records if r["score"] is None or math.isnan(r["score"])]
    if nan:
        sys.exit(f"runs without a score: {', '.join(nan)}")


if __name__ == "__main__":
    main()
