#!/usr/bin/env python3
"""The Decision Transformer's PyTorch reference at the length of the `hopper-dt` sweep: `TorchDT`
(dt_torch.py, the authors' model, update and `evaluate_episode_rtg`) trained on the data,
preprocessing, sizes and evaluation protocol of `benchmarks/sweeps/hopper-dt.toml`, printed
beside the sweep's seabo runs.

    MINARI_DATASETS_PATH=../shared/minari python benchmarks/dt_reference.py \\
        --seeds 0 1 2 --parallel 2 --seabo-runs runs/sweeps/hopper-dt --out runs/hopper-dt-torch

What it matches, from seabo's code:
- the trajectories: every Minari episode of `seabo-bench/hopper/medium-v0` (cut where a
  termination or truncation falls inside one, as seabo's episodes are), actions clamped to
  [-1, 1]; true rewards, or SEABO's (`seabo annotate --expert seabo-bench/hopper/expert-v0`, its
  default labeller and the expert's best episode, written to a temporary folder), unscaled;
- states `(s - mean) / (std + 1e-6)` (population std over the episodes' states: the authors'
  `experiment.py`, and seabo's `dt.state_std_eps`);
- the sweep's sizes: 2 blocks 64 wide, windows of 10 steps, 32 per minibatch, a 1000-update
  warmup, the authors' other settings (dt_torch.DEFAULTS); `get_batch`'s draws from a numpy
  generator seeded by the seed, torch's own dropout (the authors' nn.Dropout) from torch's
  generator seeded by the seed;
- evaluation every `--eval-every` steps: `--episodes` episodes of the dataset's evaluation env,
  `evaluate_episode_rtg` conditioned on the best episode return of the training rewards (seabo's
  default `dt.target_return`), lowered by each reward over `scale` (true rewards) or by that
  return over its episode's length (SEABO's rewards: `dt.returns_to_go = "schedule"`), episode i
  reset with seed `seed * 1000003 + step + i` (seabo's `eval_seed`), normalized by the dataset's
  `ref_min_score` / `ref_max_score`.

Each run is scored by the mean of its final 10 evaluations (seabo report's final10). One JSON per
run (its evaluation curve) goes to `--out`; a rerun skips the runs already there. `--smoke`: 200
steps, one episode, one seed.
"""

import statistics
import time

import minari
import numpy as np
import torch
import cql_reference
from cql_reference import SEED_MASK, check_hopper, references, save_record
import dt_torch
from dt_torch import NATIVE, TorchDT, get_batch, state_stats

DATASET, EXPERT = cql_reference.DATASET, cql_reference.EXPERT
METHODS = {"dt": "DT (true rewards)", "dt-seabo": "DT + SEABO"}
CONFIG = {"embed_dim": 64, "n_layer": 2, "context_len": 10, "warmup_steps": 1000, "batch_size": 32}
STEPS = 5000


def trajectories(ds) -> list[dict]:
    """seabo's episodes of a Minari dataset, as `get_batch` reads them."""
    out = []
    for e in ds.iterate_episodes():
        obs = np.asarray(e.observations, dtype=np.float64)[:-1]
        acts = np.clip(np.asarray(e.actions, dtype=np.float64), -1.0, 1.0)
        rew = np.asarray(e.rewards, dtype=np.float64)
        term = np.asarray(e.terminations, dtype=bool)
        ends = np.flatnonzero(term | np.asarray(e.truncations, dtype=bool))
        cuts = [0, *[i + 1 for i in ends if i + 1 < len(rew)], len(rew)]
        for a, b in zip(cuts, cuts[1:]):
            out.append({"observations": obs[a:b], "actions": acts[a:b], "rewards": rew[a:b], "terminals": term[a:b]})
    return out


def evaluate(model: TorchDT, env, target: tuple[float, int], per_step: bool, refs, episodes, seed, step) -> dict:
    """`episodes` runs of `dt_torch.evaluate` from seabo's evaluation seeds; returns and scores."""
    lo, hi = refs
    ret, length = target
    fall = ret / max(length, 1) if per_step else None
    returns = []
    for i in range(episodes):
        with torch.no_grad():
            r, _ = dt_torch.evaluate(env, model, ret, seed=(seed * 1_000_003 + step + i) & SEED_MASK, per_step=fall)
        returns.append(r)
    normalized = [100.0 * (r - lo) / (hi - lo) for r in returns]
    return {"step": step, "returns": returns, "normalized": normalized, "normalized_mean": statistics.fmean(normalized)}


def train_run(job: dict) -> dict:
    """One run of `TorchDT` for `job["steps"]` updates; its record, also written to `job["path"]`."""
    torch.set_num_threads(1)
    torch.manual_seed(job["seed"])
    rng = np.random.default_rng(job["seed"])
    ds = minari.MinariDataset(job["data"])
    check_hopper(ds)
    trajs = trajectories(ds)
    mean, std = state_stats(trajs)
    returns = [float(np.sum(t["rewards"])) for t in trajs]
    best = int(np.argmax(returns))
    target = (returns[best], len(trajs[best]["rewards"]))
    s_dim, a_dim = trajs[0]["observations"].shape[1], trajs[0]["actions"].shape[1]
    cfg = {k: v for k, v in CONFIG.items() if k != "batch_size"}
    model = TorchDT(s_dim, a_dim, state_mean=mean, state_std=std, seed=job["seed"], **cfg)
    env = ds.recover_environment(eval_env=True)
    t0 = time.time()
    evals = []
    for step in range(1, job["steps"] + 1):
        batch = get_batch(trajs, CONFIG["batch_size"], CONFIG["context_len"], rng, state_mean=mean, state_std=std)
        model.update(batch, draws=NATIVE)
        if step % job["eval_every"] == 0 or step == job["steps"]:
            evals.append(
                evaluate(
                    model,
                    env,
                    target,
                    job["method"].endswith("-seabo"),
                    references(ds),
                    job["episodes"],
                    job["seed"],
                    step,
                )
            )
    env.close()
    return save_record(job, evals, t0, METHODS[job["method"]], target_return=target[0], target_length=target[1])


def parse_args():
    return cql_reference.parse_args(__doc__, "dt", STEPS, METHODS, eval_every=500)


def main():
    cql_reference.main(parse_args(), METHODS, train_run, "dt")


if __name__ == "__main__":
    main()
