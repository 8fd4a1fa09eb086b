#!/usr/bin/env python3
"""TD7's PyTorch reference at the length of the `hopper-td7` sweep: `TorchTD7` (td7_torch.py,
the authors' offline update) trained with the authors' LAP sampling on the data, sizes and
evaluation protocol of `benchmarks/sweeps/hopper-td7.toml`, printed beside the sweep's seabo runs.

    MINARI_DATASETS_PATH=../shared/minari python benchmarks/td7_reference.py \
        --seeds 0 1 2 --parallel 2 --seabo-runs runs/sweeps/hopper-td7 --out runs/hopper-td7-torch

What it matches, from seabo's code (and the authors' `buffer.py` / `main.py --offline`):
- transitions (s, a, r, s') of every Minari episode of `seabo-bench/hopper/medium-v0`,
  not_done = 1 - termination (a truncated episode's last transition is bootstrapped), actions
  clamped to [-1, 1] (cql_reference.transitions);
- true rewards unscaled (the authors' `load_D4RL` stores D4RL's rewards as they are; seabo's TD7
  scales none); SEABO rewards (`seabo annotate --expert seabo-bench/hopper/expert-v0`, its default
  labeller and the expert's best episode) unscaled too;
- states as they are: no normalisation (the authors' offline buffer; seabo's
  `td7.normalize_states` is off), for training and for the observations the policy acts on;
- hidden layers and embeddings of 64 (`hidden_size`, `zs_dim`), TD7's other settings the
  authors' defaults (seabo's `Td7Config`); 256 rows per minibatch drawn by LAP as the authors'
  `LAP.sample` draws them: `searchsorted(cumsum(priority), rand(256) * sum)` over a float32
  priority per row, every row's 1 at the start (`load_D4RL`), the update's new priorities
  written back to the rows drawn (`update_priority`; a row drawn twice keeps the last); torch's
  generator seeded by the seed (the learner's smoothing noise from its own, seeded by the seed);
- evaluation every `--eval-every` steps: `--episodes` episodes of the dataset's evaluation env,
  the deterministic action `actor(s, fixed_encoder.zs(s))` (the authors' `select_action`
  without exploration or checkpoint), episode i reset with seed `seed * 1000003 + step + i`
  (seabo's `eval_seed`), normalized by the dataset's `ref_min_score` / `ref_max_score`.

Each run is scored by the mean of its final 10 evaluations (seabo report's final10). One JSON per
run (its evaluation curve) goes to `--out`; a rerun skips the runs already there. `--smoke`: 200
steps, one episode, one seed.
"""

import argparse
import statistics
import time

import minari
import numpy as np
import torch
import cql_reference
from cql_reference import SEED_MASK, check_hopper, references, save_record, transitions
from td7_torch import TorchTD7

DATASET = "seabo-bench/hopper/medium-v0"
EXPERT = "seabo-bench/hopper/expert-v0"
# sweep method name -> table label
METHODS = {"td7": "TD7 (true rewards)", "td7-seabo": "TD7 + SEABO"}
CONFIG = {"hidden_size": 64, "zs_dim": 64}  # Td7Config fields; the others are the defaults
BATCH = 256


def training_tensors(data_path: str) -> dict:
    """TD7's training arrays as float32 tensors: states as they are, actions, rewards unscaled,
    not_done; the dataset's reference scores and evaluation env."""
    ds = minari.MinariDataset(data_path)
    check_hopper(ds)
    t = transitions(ds)
    f32 = lambda x: torch.as_tensor(np.asarray(x, dtype=np.float32))  # noqa: E731
    return {
        "s": f32(t["s"]),
        "a": f32(t["a"]),
        "r": f32(t["r"]),
        "s2": f32(t["s2"]),
        "not_done": f32(1.0 - t["term"]),
        "refs": references(ds),
        "env": ds.recover_environment(eval_env=True),
    }


class LAP:
    """The authors' `buffer.LAP` offline (`load_D4RL`, `sample`, `update_priority`) over the rows
    of `training_tensors`: a float32 priority per row, 1 at the start."""

    def __init__(self, d: dict, prioritized: bool = True):
        self.d, self.n, self.prioritized = d, d["s"].shape[0], prioritized
        self.priority = torch.ones(self.n)
        self.ind = None

    def sample(self, batch: int = BATCH) -> dict:
        if self.prioritized:
            csum = torch.cumsum(self.priority, 0)
            val = torch.rand(size=(batch,)) * csum[-1]
            self.ind = torch.searchsorted(csum, val)
        else:
            self.ind = torch.randint(0, self.n, (batch,))
        keys = {"s": "observations", "a": "actions", "r": "rewards", "s2": "next_observations"}
        out = {v: self.d[k][self.ind] for k, v in keys.items()}
        out["not_done"] = self.d["not_done"][self.ind]
        return out

    def update_priority(self, priority) -> None:
        self.priority[self.ind] = torch.as_tensor(np.asarray(priority), dtype=torch.float32).reshape(-1)


def evaluate(agent: TorchTD7, d: dict, episodes: int, seed: int, step: int) -> dict:
    """`episodes` episodes of the deterministic policy `actor(s, fixed_encoder.zs(s))` on the
    raw observations, episode i from seabo's evaluation seed `seed * 1000003 + step + i`;
    returns and normalized scores (cql_reference.evaluate's record)."""
    env, (lo, hi) = d["env"], d["refs"]
    returns = []
    for i in range(episodes):
        obs, _ = env.reset(seed=(seed * 1_000_003 + step + i) & SEED_MASK)
        ret, done = 0.0, False
        while not done:
            action = agent.act(np.asarray(obs, dtype=np.float32))[0].numpy().astype(np.float64)
            obs, reward, terminated, truncated, _ = env.step(action)
            ret += float(reward)
            done = terminated or truncated
        returns.append(ret)
    normalized = [100.0 * (r - lo) / (hi - lo) for r in returns]
    return {"step": step, "returns": returns, "normalized": normalized, "normalized_mean": statistics.fmean(normalized)}


def train_run(job: dict) -> dict:
    """One run: `TorchTD7` on `job["method"]`'s data for `job["steps"]` steps, LAP sampling; its
    record, also written to `job["path"]`."""
    torch.set_num_threads(1)
    torch.manual_seed(job["seed"])
    d = training_tensors(job["data"])
    agent = TorchTD7(d["s"].shape[1], d["a"].shape[1], seed=job["seed"], **CONFIG)
    buffer = LAP(d, agent.cfg["prioritized"])
    evals, t0 = [], time.time()
    for step in range(1, job["steps"] + 1):
        _, priority = agent.update(buffer.sample())
        buffer.update_priority(priority)
        if step % job["eval_every"] == 0 or step == job["steps"]:
            evals.append(evaluate(agent, d, job["episodes"], job["seed"], step))
    d["env"].close()
    p = buffer.priority
    priorities = {"mean": p.mean().item(), "max": p.max().item(), "rows_above_1": int((p > 1).sum())}
    return save_record(job, evals, t0, METHODS[job["method"]], value_clip=agent.value_clip(), priorities=priorities)


def parse_args() -> argparse.Namespace:
    """cql_reference's command line, at this check's length and methods."""
    return cql_reference.parse_args(__doc__, "td7", 30_000, METHODS)


def main():
    cql_reference.main(parse_args(), METHODS, train_run, "td7")


if __name__ == "__main__":
    main()
