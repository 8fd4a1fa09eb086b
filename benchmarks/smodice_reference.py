#!/usr/bin/env python3
"""SMODICE's PyTorch reference at the length of the `hopper-smodice` sweep: `TorchSMODICE`
(smodice_torch.py, the authors' update and discriminator) trained on the data, preprocessing,
sizes and evaluation protocol of `benchmarks/sweeps/hopper-smodice.toml`, the discriminator first
as the authors' `run_oil_observations.py` trains it, printed beside the sweep's seabo runs.

    MINARI_DATASETS_PATH=../shared/minari python benchmarks/smodice_reference.py \
        --seeds 0 1 2 --parallel 2 --seabo-runs runs/sweeps/hopper-smodice --out runs/hopper-smodice-torch

What it matches, from seabo's code (the data of `demodice_reference.training_tensors`):
- the data (the "union"): the transitions (s, a, s') of every Minari episode of
  `seabo-bench/hopper/medium-v0`, then those of the expert's episode appended after them: the
  single highest-return episode of `seabo-bench/hopper/expert-v0` (ties: the lower id); not_done
  = 1 - termination (a truncated episode's last transition is bootstrapped); no rewards (SMODICE's
  are the discriminator's);
- the initial states: the first state of every episode of the union;
- states `(s - mean) / (std + 1e-10)` (the authors' `standardize_obs`: population std over the
  union's states, the expert's included) for s, s', the expert's s, the initial states and the
  observations the policy acts on; actions as stored, clamped to [-1, 1];
- the discriminator trained first as the authors do it: `disc_iterations` (1000) passes, each
  over the expert's states in shuffled minibatches of 256 (a DataLoader with shuffle: the last
  one partial), each zipped with a minibatch of a freshly shuffled pass over the union's states
  truncated to the expert minibatch's rows, one `disc_step` per pair (1000 passes of the
  1000-state expert episode: seabo's 4000 `disc_steps`);
- then SMODICE updates, each on 512 rows and 512 initial states drawn uniformly with replacement
  (the authors' `_sample_minibatch`; torch's generator, seeded by the seed: the shuffles too; the
  learner's own draws, its rsample noise and the penalty's uniforms, from its generator, seeded by
  the seed too); 2 hidden layers of 64 units for the value, the actor and the discriminator,
  SMODICE's other settings the defaults (seabo's SMODICE config);
- evaluation every `--eval-every` steps: `--episodes` episodes of the dataset's evaluation env,
  the deterministic action tanh(clamp(mean, -7.24, 7.24)) of the actor (the authors'
  `deterministic_action`), episode i reset with seed `seed * 1000003 + step + i` (seabo's
  `eval_seed`), normalized by the dataset's `ref_min_score` / `ref_max_score`
  (cql_reference.evaluate).

Where seabo's data is not the authors': their absorbing states (`absorbing_state`, a flag column
and a row after each terminal transition) are not used, as seabo leaves them out; the union holds
one expert episode (the authors': 200 expert trajectories in it, the first one the
discriminator's expert data), and a timed-out episode keeps its last transition (the authors drop
it: D4RL's flat arrays do not hold its next state, Minari's episodes do).

Each run is scored by the mean of its final 10 evaluations (seabo report's final10). One JSON per
run (its evaluation curve) goes to `--out`; a rerun skips the runs already there. `--smoke`: 200
steps, one episode, one seed, 3 discriminator passes.
"""

import functools
import os
import pathlib
import time

import torch
import cql_reference
from cql_reference import evaluate, save_record
import demodice_reference
from demodice_reference import training_tensors
from smodice_torch import TorchSMODICE

DATASET, EXPERT = demodice_reference.DATASET, demodice_reference.EXPERT

# sweep method name -> table label
METHODS = {"smodice": "SMODICE (best expert-v0 episode)"}
CONFIG = {"hidden_size": 64, "disc_hidden_size": 64}  # SMODICE config fields; the others are the defaults
STATE_STD_EPS = 1e-10  # the authors' standardize_obs (seabo's smodice.state_std_eps)
DISC_PASSES = 1000  # the authors' disc_iterations
SMOKE_DISC_PASSES = 3
STEPS = 20_000


def smodice_tensors(data_path: str, expert_path: str) -> dict:
    """SMODICE's training arrays: `demodice_reference.training_tensors` with the states normalised
    by the union's std + 1e-10, and `not_done` (float32) from its termination flags."""
    d = training_tensors(data_path, expert_path, std_eps=STATE_STD_EPS)
    d["not_done"] = torch.as_tensor(1.0 - d["term"], dtype=torch.float32)
    return d


def train_discriminator(agent: TorchSMODICE, d: dict, passes: int) -> list[dict]:
    """The authors' discriminator training: `passes` times `Discriminator_SA.update` over a
    shuffled DataLoader of the expert's states and one of the union's (minibatches of
    `disc_batch_size`), zipped, each union minibatch truncated to its expert minibatch's rows;
    the statistics of every step."""
    b = agent.cfg["disc_batch_size"]
    expert = torch.utils.data.TensorDataset(d["s"][d["expert_rows"]])
    offline = torch.utils.data.TensorDataset(d["s"])
    expert_loader = torch.utils.data.DataLoader(expert, batch_size=b, shuffle=True)
    offline_loader = torch.utils.data.DataLoader(offline, batch_size=b, shuffle=True)
    stats = []
    for _ in range(passes):
        for (expert_state,), (offline_state,) in zip(expert_loader, offline_loader):
            stats.append(agent.disc_step(expert_state, offline_state[: expert_state.shape[0]]))
    return stats


def sample(d: dict, batch: int) -> dict:
    """One update's batch (the authors' `_sample_minibatch`): `batch` initial states, then
    `batch` rows, each drawn uniformly with replacement from torch's generator."""
    starts = d["starts"][torch.randint(d["starts"].shape[0], (batch,))]
    rows = torch.randint(d["s"].shape[0], (batch,))
    return {
        "initial_observations": d["s"][starts],
        "observations": d["s"][rows],
        "actions": d["a"][rows],
        "next_observations": d["s2"][rows],
        "not_done": d["not_done"][rows],
    }


class MeanPolicy:
    """A `TorchSMODICE`'s actor as `cql_reference.evaluate` reads an agent's: `actor(x)` the
    clamped mean (evaluate takes its tanh: the authors' `deterministic_action`)."""

    def __init__(self, agent: TorchSMODICE):
        self.act_dim, self._policy = agent.action_dim, agent.policy

    def actor(self, x):
        return self._policy.dist(x).loc


def evaluate_agent(agent: TorchSMODICE, d: dict, episodes: int, seed: int, step: int) -> dict:
    """`cql_reference.evaluate` of the policy tanh(clamp(mean)) of `agent`."""
    return evaluate(MeanPolicy(agent), d, episodes, seed, step)


def train_run(job: dict, disc_passes: int = DISC_PASSES) -> dict:
    """One run: the discriminator's `disc_passes` passes, then `TorchSMODICE` for `job["steps"]`
    updates; its record, also written to `job["path"]`."""
    torch.set_num_threads(1)
    torch.manual_seed(job["seed"])
    expert_path = pathlib.Path(os.environ["MINARI_DATASETS_PATH"]) / EXPERT / "data"
    d = smodice_tensors(job["data"], str(expert_path))
    agent = TorchSMODICE(d["s"].shape[1], d["a"].shape[1], seed=job["seed"], **CONFIG)
    t0 = time.time()
    disc = train_discriminator(agent, d, disc_passes)
    evals = []
    for step in range(1, job["steps"] + 1):
        agent.update(sample(d, agent.cfg["batch_size"]))
        if step % job["eval_every"] == 0 or step == job["steps"]:
            evals.append(evaluate_agent(agent, d, job["episodes"], job["seed"], step))
    d["env"].close()
    last = disc[len(disc) - len(disc) // disc_passes :] if disc_passes else []  # the last pass's steps
    extra = dict(expert=d["expert"], transitions=d["s"].shape[0], initial_states=len(d["starts"]))
    extra.update(disc_passes=disc_passes, disc_steps=len(disc))
    extra["disc_loss_last_pass"] = sum(s["disc_loss"] for s in last) / len(last) if last else None
    return save_record(job, evals, t0, METHODS[job["method"]], **extra)


def parse_args():
    return cql_reference.parse_args(__doc__, "smodice", STEPS, METHODS)


def main():
    a = parse_args()
    passes = SMOKE_DISC_PASSES if a.smoke else DISC_PASSES
    cql_reference.main(a, METHODS, functools.partial(train_run, disc_passes=passes), "smodice")


if __name__ == "__main__":
    main()
