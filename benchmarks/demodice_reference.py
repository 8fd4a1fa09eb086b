#!/usr/bin/env python3
"""DemoDICE's PyTorch reference at the length of the `hopper-demodice` sweep: `TorchDemoDICE`
(demodice_torch.py, the authors' update) trained on the data, preprocessing, sizes and evaluation
protocol of `benchmarks/sweeps/hopper-demodice.toml`, printed beside the sweep's seabo runs.

    MINARI_DATASETS_PATH=../shared/minari python benchmarks/demodice_reference.py \
        --seeds 0 1 2 --parallel 2 --seabo-runs runs/sweeps/hopper-demodice --out runs/hopper-demodice-torch

What it matches, from seabo's code (`run.rs` `with_demonstrations`, `train.rs` `TrainData`):
- the data (the "union"): the transitions (s, a, s') of every Minari episode of
  `seabo-bench/hopper/medium-v0`, then those of the expert's episode appended after them: the
  single highest-return episode of `seabo-bench/hopper/expert-v0` (ties: the lower id). The
  expert's rows are the appended rows;
- the initial states: the first state of every episode of the union (the medium episodes and the
  appended one; seabo's episodes also end at a termination or truncation inside a recorded one);
- states `(s - mean) / (std + 1e-3)` (population std over the union's states, the expert's
  included) for s, s', the expert's s and s', the initial states and the observations the policy
  acts on; actions as stored, clamped to [-1, 1] (Hopper's are);
- no rewards and no terminals (DemoDICE reads neither);
- 2 hidden layers of 64 units for the cost, nu and the actor, DemoDICE's other settings the
  defaults (seabo's `DemodiceConfig`); each update 512 union rows, 512 expert rows and 512 initial
  states, each drawn uniformly with replacement (torch's generator, seeded by the seed; the
  learner's own draws from its generator, seeded by the seed too);
- evaluation every `--eval-every` steps: `--episodes` episodes of the dataset's evaluation env,
  the action tanh(clamp(mean, -7, 7)) of the actor, episode i reset with seed
  `seed * 1000003 + step + i` (seabo's `eval_seed`), normalized by the dataset's `ref_min_score`
  / `ref_max_score` (cql_reference.evaluate).

Each run is scored by the mean of its final 10 evaluations (seabo report's final10). One JSON per
run (its evaluation curve) goes to `--out`; a rerun skips the runs already there. `--smoke`: 200
steps, one episode, one seed.
"""

import argparse
import math
import multiprocessing
import os
import pathlib
import sys
import time

import minari
import numpy as np
import torch
import cql_reference
from cql_reference import check_hopper, evaluate, finished, references, save_record, seabo_scores
from demodice_torch import MEAN_MAX, MEAN_MIN, TorchDemoDICE

DATASET = "seabo-bench/hopper/medium-v0"
EXPERT = "seabo-bench/hopper/expert-v0"
# sweep method name -> table label
METHODS = {"demodice": "DemoDICE (best expert-v0 episode)"}
CONFIG = {"hidden_size": 64}  # DemodiceConfig fields; the others are the defaults
STATE_STD_EPS = 1e-3
BATCH = 512


def episode_arrays(episodes) -> dict:
    """seabo's transitions of Minari episodes, in order: s, a (clamped to [-1, 1]), s',
    termination flags and the first row of each of seabo's episodes (they end at a termination
    or a truncation, and at the end of every recorded episode)."""
    cols = {k: [] for k in ("s", "a", "s2", "term")}
    starts, n = [], 0
    for e in episodes:
        obs = np.asarray(e.observations, dtype=np.float64)
        cols["s"].append(obs[:-1])
        cols["s2"].append(obs[1:])
        cols["a"].append(np.clip(np.asarray(e.actions, dtype=np.float64), -1.0, 1.0))
        cols["term"].append(np.asarray(e.terminations, dtype=bool))
        steps = len(e.rewards)
        ends = np.flatnonzero(np.asarray(e.terminations) | np.asarray(e.truncations))
        starts += [n, *[n + i + 1 for i in ends if i + 1 < steps]]
        n += steps
    out = {k: np.concatenate(v) for k, v in cols.items()}
    out["starts"] = np.asarray(starts, dtype=np.int64)
    return out


def best_episode(ds) -> tuple[int, float]:
    """The id and return of the highest-return episode of `ds` (ties: the lower id), its rewards
    summed in order as seabo sums them."""
    scored = [
        (float(np.cumsum(np.asarray(e.rewards, dtype=np.float64))[-1]), -int(e.id)) for e in ds.iterate_episodes()
    ]
    ret, neg_id = max(scored)
    return -neg_id, ret


def training_tensors(data_path: str, expert_path: str, std_eps: float = STATE_STD_EPS) -> dict:
    """DemoDICE's training arrays as seabo builds them: the union's s, a, s' (states normalised
    by the union's mean and std + `std_eps`, float32 tensors), the rows of the expert
    (`expert_rows`) and of the initial states (`starts`) as index tensors, the normalisation's
    mean and std (float64); the expert's id, return and transition count; the union's
    termination flags (for seabo's data fingerprint only: DemoDICE reads none; SMODICE's
    terminal mask); the dataset's reference scores and evaluation env."""
    ds, expert_ds = minari.MinariDataset(data_path), minari.MinariDataset(expert_path)
    check_hopper(ds)
    expert_id, expert_return = best_episode(expert_ds)
    medium = episode_arrays(ds.iterate_episodes())
    expert = episode_arrays(expert_ds.iterate_episodes([expert_id]))
    n_medium, n_expert = len(medium["s"]), len(expert["s"])
    union = {k: np.concatenate([medium[k], expert[k]]) for k in ("s", "a", "s2", "term")}
    mean = union["s"].mean(axis=0)  # seabo's sums, row by row: numpy's along axis 0, the same numbers
    std = union["s"].std(axis=0) + std_eps
    f32 = lambda x: torch.as_tensor(np.asarray(x, dtype=np.float32))  # noqa: E731
    return {
        "s": f32((union["s"] - mean) / std),
        "a": f32(union["a"]),
        "s2": f32((union["s2"] - mean) / std),
        "term": union["term"],
        "expert_rows": torch.arange(n_medium, n_medium + n_expert),
        "starts": torch.as_tensor(np.concatenate([medium["starts"], n_medium + expert["starts"]])),
        "mean": mean,
        "std": std,
        "expert": {
            "dataset_id": EXPERT,
            "from_self": False,
            "episode_ids": [expert_id],
            "episode_returns": [expert_return],
            "transitions": n_expert,
        },
        "refs": references(ds),
        "env": ds.recover_environment(eval_env=True),
    }


def sample(d: dict) -> dict:
    """One update's batch: `BATCH` union rows, as many expert rows and initial states, each drawn
    uniformly with replacement from torch's generator."""
    rows = torch.randint(d["s"].shape[0], (BATCH,))
    expert = d["expert_rows"][torch.randint(d["expert_rows"].shape[0], (BATCH,))]
    starts = d["starts"][torch.randint(d["starts"].shape[0], (BATCH,))]
    return {
        "observations": d["s"][rows],
        "actions": d["a"][rows],
        "next_observations": d["s2"][rows],
        "expert_observations": d["s"][expert],
        "expert_actions": d["a"][expert],
        "expert_next_observations": d["s2"][expert],
        "initial_observations": d["s"][starts],
    }


class MeanPolicy:
    """A `TorchDemoDICE`'s actor as `cql_reference.evaluate` reads an agent's: `actor(x)`, whose
    first `act_dim` outputs are the mean, clamped to [-7, 7] (evaluate takes their tanh), as
    seabo's DemoDICE acts."""

    def __init__(self, agent: TorchDemoDICE):
        self.act_dim, self._net = agent.action_dim, agent.actor

    def actor(self, x):
        return torch.clamp(self._net(x), MEAN_MIN, MEAN_MAX)


def evaluate_agent(agent: TorchDemoDICE, d: dict, episodes: int, seed: int, step: int) -> dict:
    """`cql_reference.evaluate` of the policy tanh(clamp(mean, -7, 7)) of `agent`."""
    return evaluate(MeanPolicy(agent), d, episodes, seed, step)


def train_run(job: dict) -> dict:
    """One run: `TorchDemoDICE` for `job["steps"]` steps; its record, also written to `job["path"]`."""
    torch.set_num_threads(1)
    torch.manual_seed(job["seed"])
    d = training_tensors(job["data"], job["expert"])
    agent = TorchDemoDICE(d["s"].shape[1], d["a"].shape[1], seed=job["seed"], **CONFIG)
    evals, t0 = [], time.time()
    for step in range(1, job["steps"] + 1):
        agent.update(sample(d))
        if step % job["eval_every"] == 0 or step == job["steps"]:
            evals.append(evaluate_agent(agent, d, job["episodes"], job["seed"], step))
    d["env"].close()
    extra = dict(expert=d["expert"], transitions=d["s"].shape[0], initial_states=len(d["starts"]))
    return save_record(job, evals, t0, METHODS[job["method"]], **extra)


def table(torch_scores: dict, seabo: dict, seeds: list[int]) -> str:
    """The Markdown table of both sides (cql_reference's, DemoDICE's one row)."""
    return cql_reference.table(torch_scores, seabo, seeds, METHODS)


def parse_args() -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--eval-every", type=int, default=1000)
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--parallel", type=int, default=2, help="runs at a time (one torch thread each)")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/hopper-demodice-torch"))
    ap.add_argument("--seabo-runs", type=pathlib.Path, default=pathlib.Path("runs/sweeps/hopper-demodice"))
    ap.add_argument("--smoke", action="store_true", help="200 steps, 1 episode, 1 seed")
    a = ap.parse_args()
    if a.smoke:
        a.steps, a.eval_every, a.episodes, a.seeds = 200, 100, 1, a.seeds[:1]
    if min(a.steps, a.eval_every, a.episodes, a.parallel) < 1:
        ap.error("--steps, --eval-every, --episodes and --parallel must be at least 1")
    if not os.environ.get("MINARI_DATASETS_PATH"):
        ap.error("set MINARI_DATASETS_PATH to the folder holding seabo-bench/hopper (e.g. ../shared/minari)")
    return a


def main():
    a = parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    root = pathlib.Path(os.environ["MINARI_DATASETS_PATH"])
    jobs, records = [], []
    for m in METHODS:
        for seed in a.seeds:
            job = dict(method=m, seed=seed, steps=a.steps, eval_every=a.eval_every, episodes=a.episodes)
            job.update(data=str(root / DATASET / "data"), expert=str(root / EXPERT / "data"))
            job["path"] = str(a.out / f"{m}-s{seed}.json")
            rec = finished(pathlib.Path(job["path"]), job)
            if rec:
                records.append(rec)
            else:
                jobs.append(job)
    t0 = time.time()
    with multiprocessing.get_context("spawn").Pool(min(a.parallel, max(len(jobs), 1))) as pool:
        records += pool.map(train_run, jobs, chunksize=1)
    print(f"\n{len(jobs)} runs trained in {time.time() - t0:.0f} s ({a.parallel} at a time)\n")
    torch_scores = {m: {r["seed"]: r["score"] for r in records if r["method"] == m} for m in METHODS}
    seabo = {m: seabo_scores(a.seabo_runs, m, a.seeds) for m in METHODS}
    print(table(torch_scores, seabo, a.seeds))
    nan = [f"{r['method']} seed {r['seed']}" for r in records if r["score"] is None or math.isnan(r["score"])]
    if nan:
        sys.exit(f"runs without a score: {', '.join(nan)}")


if __name__ == "__main__":
    main()
