"""benchmarks/cql_torch.py, the PyTorch transcription of CORL's CQL update: its given draws are
the numbers torch would draw, its samples are CORL's tanh-Gaussian ones, each optimiser steps
along the gradient of the loss it reports at the start-of-step parameters, the targets follow
`target_update_period`; and seabo-learn's CQL update (the `cql_update` example of seabo-learn)
equals it, statistics and every tensor, over two updates of small networks."""

import copy
import json
import math
import os
import pathlib
import subprocess

import numpy as np
import pytest
from conftest import load_benchmark
from _update_compare import assert_matches

torch = pytest.importorskip("torch")

ROOT = pathlib.Path(__file__).resolve().parents[1]
cql_torch = load_benchmark("cql_torch")
TorchCQL, STATS = cql_torch.TorchCQL, cql_torch.STATS

SMALL = {"hidden_size": 16, "actor_layers": 2, "critic_layers": 2, "n_actions": 3}


def f32(x):
    """`x` rounded to float32, as float64 (numbers both float32 and float64 code read alike)."""
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def random_state(agent, rng):
    """Random parameters in `agent` (targets apart from the online critics), as named entries."""
    entries = [e for e in agent.named_state() if not e["name"].startswith("adam_")]
    by_name = {}
    for e in entries:
        name, shape = e["name"], e["shape"]
        if name.endswith(".weight"):
            v = rng.standard_normal(shape) / math.sqrt(shape[1])
        elif name.endswith(".bias"):
            v = rng.uniform(-0.3, 0.3, shape)
        else:
            v = np.asarray(e["values"]) + rng.uniform(-0.3, 0.3, shape)
        if name.startswith("target_"):
            v = by_name[name.removeprefix("target_")] + 0.1 * rng.standard_normal(shape)
        by_name[name] = f32(v)
        e["values"] = by_name[name].reshape(-1).tolist()
    agent.load_named_state(entries)
    return entries


def random_batch(rng, o, a, b):
    """A float32-valued batch: observations, actions, rewards, next observations, not_done."""
    return {
        "observations": f32(rng.standard_normal((b, o))),
        "actions": f32(rng.uniform(-0.95, 0.95, (b, a))),
        "rewards": f32(rng.standard_normal(b)),
        "next_observations": f32(rng.standard_normal((b, o))),
        "not_done": np.where(np.arange(b) % 3 == 1, 0.0, 1.0),
    }


def random_draws(rng, b, a, n, max_target_backup=False):
    """One update's random numbers, float32-valued, in the layout `TorchCQL.update` reads."""
    normal = lambda k: f32(rng.standard_normal(k))  # noqa: E731
    return {
        "pi": normal(b * a),
        "next": normal(b * a * (n if max_target_backup else 1)),
        "random": f32(rng.uniform(-1.0, 1.0, b * n * a)),
        "current": normal(b * n * a),
        "next_repeat": normal(b * n * a),
    }


def tensors(batch, dtype):
    keys = ("observations", "actions", "rewards", "next_observations", "not_done")
    return [torch.as_tensor(batch[k], dtype=dtype) for k in keys]


def state_dict(agent):
    return {e["name"]: np.asarray(e["values"]) for e in agent.named_state()}


@pytest.mark.parametrize("max_target_backup", [False, True])
def test_given_draws_are_the_numbers_torch_draws(max_target_backup):
    """With draws=None the update draws with torch in CORL's order (rsample for each policy call,
    `uniform_(-1, 1)` for the random actions); the same numbers given reproduce it bit for bit."""
    o, a, b, n = 5, 2, 7, 3
    torch.manual_seed(0)
    agent = TorchCQL(o, a, **SMALL, max_target_backup=max_target_backup)
    twin = copy.deepcopy(agent)
    batch = tensors(random_batch(np.random.default_rng(1), o, a, b), torch.float32)
    torch.manual_seed(7)
    drawn = agent.update(*batch)
    torch.manual_seed(7)
    normal = lambda *shape: torch.empty(shape).normal_()  # noqa: E731
    draws = {"pi": normal(b, a), "next": normal(b, n, a) if max_target_backup else normal(b, a)}
    draws["random"] = torch.empty(b, n, a).uniform_(-1, 1)
    draws["current"], draws["next_repeat"] = normal(b, n, a), normal(b, n, a)
    given = twin.update(*batch, draws={k: v.reshape(-1) for k, v in draws.items()})
    assert given == drawn
    for (k, x), y in zip(state_dict(agent).items(), state_dict(twin).values()):
        np.testing.assert_array_equal(x, y, err_msg=k)


def test_samples_are_tanh_gaussian_with_corl_log_density():
    """Actions are tanh(mean + std * eps) with log std = clamp(m * raw + c, -20, 2); the log density
    is the change of variables N(x; mean, std) / prod(1 - tanh(x)^2); repeated rows take sample i of
    row r from eps row r * N + i."""
    o, a, b, n = 5, 2, 4, 3
    rng = np.random.default_rng(2)
    agent = TorchCQL(o, a, dtype=torch.float64, **SMALL)
    random_state(agent, rng)
    obs = torch.as_tensor(rng.standard_normal((b, o)) * 3.0)
    eps = torch.as_tensor(rng.standard_normal((b * n, a)))
    with torch.no_grad():
        actions, log_pi = agent.policy(obs, eps, repeat=n)
        out = agent.actor(obs).numpy()
    m, c = agent.log_std_multiplier.item(), agent.log_std_offset.item()
    for r in range(b):
        mean, log_std = out[r, :a], np.clip(m * out[r, a:] + c, -20.0, 2.0)
        for i in range(n):
            x = mean + np.exp(log_std) * eps[r * n + i].numpy()
            np.testing.assert_allclose(actions[r, i].numpy(), np.tanh(x), rtol=1e-12)
            normal = -0.5 * ((x - mean) / np.exp(log_std)) ** 2 - log_std - 0.5 * math.log(2 * math.pi)
            want = np.sum(normal - np.log(1.0 - np.tanh(x) ** 2))
            assert log_pi[r, i].item() == pytest.approx(want, rel=1e-9, abs=1e-9)


def trained_loss(stats, cfg):
    """The loss each group of tensors is trained on, from one update's statistics."""
    penalty = stats["cql_qf1_diff"] + stats["cql_qf2_diff"]
    if cfg.get("lagrange"):
        penalty = stats["alpha_prime"] * (penalty - 2 * cfg["target_action_gap"])
    qf = stats["qf1_loss"] + stats["qf2_loss"] + cfg.get("cql_alpha", 10.0) * penalty
    return {"actor": stats["policy_loss"], "q1": qf, "q2": qf, "log_alpha": stats["alpha_loss"]} | (
        {"log_alpha_prime": stats["alpha_prime_loss"]} if cfg.get("lagrange") else {}
    )


@pytest.mark.parametrize(
    "cfg",
    [
        {},
        {"lagrange": True, "target_action_gap": 0.5, "importance_sample": False},
        {"max_target_backup": True, "backup_entropy": True, "temperature": 0.7},
    ],
    ids=["default", "lagrange", "max-backup"],
)
def test_each_step_follows_the_gradient_of_its_loss(cfg):
    """Adam's first step with ε = 1e6 and rate 1 is -g / (|g| + 1e6), so it gives each gradient
    back; every trained tensor's equals central differences of the loss that trains it (actor and
    its log-std scalars: policy_loss; critics: qf1 + qf2 + the penalties; log α: alpha_loss; log α':
    alpha_prime_loss), the losses read from updates of perturbed start-of-step parameters."""
    o, a, b, eps_adam = 3, 2, 7, 1e6
    cfg = {**cfg, "hidden_size": 4, "actor_layers": 1, "critic_layers": 1, "n_actions": 3}
    cfg |= {"actor_lr": 1.0, "critic_lr": 1.0, "adam_eps": eps_adam}
    rng = np.random.default_rng(3)
    agent = TorchCQL(o, a, dtype=torch.float64, **cfg)
    random_state(agent, rng)
    batch = tensors(random_batch(rng, o, a, b), torch.float64)
    draws = random_draws(rng, b, a, 3, cfg.get("max_target_backup", False))
    before = state_dict(agent)
    stepped = copy.deepcopy(agent)
    groups = trained_loss(stepped.update(*batch, draws=draws), cfg)
    after = state_dict(stepped)
    h, checked = 1e-6, 0
    for name in agent._tensors()[1]:
        group = name.split(".")[0]
        if group not in groups:
            np.testing.assert_array_equal(after[name], before[name], err_msg=f"{name} is not trained")
            continue
        step = after[name] - before[name]
        grad = -step * eps_adam / (1.0 - np.abs(step))
        for i in range(grad.size):
            fd = []
            for sign in (1, -1):
                probe = copy.deepcopy(agent)
                with torch.no_grad():
                    probe._tensors()[0][name].view(-1)[i] += sign * h
                fd.append(trained_loss(probe.update(*batch, draws=draws), cfg)[group])
            want = (fd[0] - fd[1]) / (2 * h)
            assert grad[i] == pytest.approx(want, rel=1e-5, abs=1e-7), f"{name}[{i}]"
            checked += abs(want) > 1e-3
    assert checked > 20, "the gradients checked are mostly zeros"


def test_targets_follow_the_update_period():
    """With target_update_period 2 the targets stay put on update 1 and take the Polyak step
    `(1 - tau) * target + tau * critic` on update 2."""
    o, a, b, tau = 5, 2, 7, 0.1
    rng = np.random.default_rng(4)
    agent = TorchCQL(o, a, dtype=torch.float64, **SMALL, target_update_period=2, tau=tau)
    random_state(agent, rng)
    batch = tensors(random_batch(rng, o, a, b), torch.float64)
    start = state_dict(agent)
    agent.update(*batch)
    first = state_dict(agent)
    agent.update(*batch)
    second = state_dict(agent)
    for name in start:
        if name.startswith("target_"):
            online = name.removeprefix("target_")
            np.testing.assert_array_equal(first[name], start[name], err_msg=name)
            assert not np.array_equal(second[online], first[online]), online
            want = (1 - tau) * first[name] + tau * second[online]
            np.testing.assert_allclose(second[name], want, rtol=1e-12, atol=1e-15, err_msg=name)


@pytest.fixture(scope="session")
def cql_update():
    """seabo-learn's `cql_update` example (built if missing): one update of a JSON document."""
    exe = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "release" / "examples" / "cql_update"
    if not exe.exists():
        cmd = ["cargo", "build", "--release", "-q", "--workspace", "--example", "cql_update"]
        subprocess.run(cmd, cwd=ROOT, check=True)
    return exe


def rust_update(exe, cfg, o, a, step, state, batch, draws):
    """The example's stats and state after one update of `state` (`step` updates done)."""
    doc = {"config": cfg, "obs_dim": o, "action_dim": a, "step": step, "state": state}
    doc["batch"] = {k: np.asarray(v).reshape(-1).tolist() for k, v in batch.items()}
    doc["draws"] = {k: np.asarray(v).tolist() for k, v in draws.items()}
    out = subprocess.run([str(exe)], input=json.dumps(doc), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, f"cql_update failed: {out.stderr}"
    return json.loads(out.stdout.strip().splitlines()[-1])


RUST_CASES = {
    "small": ({}, 7),
    "deep-lagrange": ({"actor_layers": 3, "critic_layers": 3, "lagrange": True, "target_action_gap": 0.5}, 33),
    "lagrange-no-importance": ({"lagrange": True, "importance_sample": False, "temperature": 0.7}, 7),
    "max-backup": ({"critic_layers": 3, "max_target_backup": True, "target_update_period": 2}, 33),
    "backup-entropy": ({"backup_entropy": True, "auto_entropy": False, "alpha_multiplier": 0.3, "discount": 0.9}, 7),
    # clip_diff_min: the first update's mean penalty difference (critic 1's, unclipped), so that it
    # clips some rows and not others
    "clip": ({"actor_layers": 3, "clip_diff_max": 50.0, "target_entropy": -1.5, "reward_scale": 1.0}, 33),
}


def mean_penalty_difference(cfg, o, a, state, batch, draws):
    """cql_qf1_diff of one torch update of `state`, float32-rounded."""
    agent = TorchCQL(o, a, dtype=torch.float64, **cfg)
    agent.load_named_state(state)
    return float(f32(agent.update(*tensors(batch, torch.float64), draws=draws)["cql_qf1_diff"]))


@pytest.mark.parametrize("case", sorted(RUST_CASES))
def test_seabo_cql_update_equals_torch(cql_update, case):
    """Two updates from random parameters (Adam's steps 1 and 2, the Polyak step or not), seabo-learn
    against the float64 transcription: every statistic and every tensor within 1e-5."""
    extra, b = RUST_CASES[case]
    o, a = 5, 2
    cfg = {**SMALL, **extra, "batch_size": b}
    rng = np.random.default_rng(sorted(RUST_CASES).index(case))
    agent = TorchCQL(o, a, dtype=torch.float64, **cfg)
    state = random_state(agent, rng) + [e for e in agent.named_state() if e["name"].startswith("adam_")]
    mtb = cfg.get("max_target_backup", False)
    updates = [(random_batch(rng, o, a, b), random_draws(rng, b, a, cfg["n_actions"], mtb)) for _ in range(2)]
    if case == "clip":
        cfg["clip_diff_min"] = mean_penalty_difference(cfg, o, a, state, *updates[0])
        agent = TorchCQL(o, a, dtype=torch.float64, **cfg)
        agent.load_named_state(state)
    for step, (batch, draws) in enumerate(updates):
        stats = agent.update(*tensors(batch, torch.float64), draws=draws)
        if case == "clip" and step == 0:
            assert stats["cql_qf1_diff"] > cfg["clip_diff_min"] + 1e-6, "the clip bites on some rows, not all"
        rust = rust_update(cql_update, cfg, o, a, step, state, batch, draws)
        state = agent.named_state()
        assert_matches(rust, stats, state, f"{case} update {step + 1}", STATS)
