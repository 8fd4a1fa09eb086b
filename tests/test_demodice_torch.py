"""benchmarks/demodice_torch.py, the PyTorch transcription of the DemoDICE authors' update
(geon-hyeong/imitation-dice `demodice.py`): its statistics are the authors' formulas, written out
again in numpy; each optimiser steps along the gradient of the loss it reports (the gradient
penalties' second derivatives included) at the start-of-step parameters; its given draws are the
numbers torch would draw; its importance weights have mean 1 without overflow; a saved state
resumes Adam where it stopped; and seabo-learn's DemoDICE update (the `demodice_update` example of
seabo-learn) equals it, statistics and every tensor, over two updates of small networks."""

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
demodice_torch = load_benchmark("demodice_torch")
TorchDemoDICE, STATS, BATCH_KEYS = demodice_torch.TorchDemoDICE, demodice_torch.STATS, demodice_torch.BATCH_KEYS
EPS, EPS2 = demodice_torch.EPS, demodice_torch.EPS2

SMALL = {"hidden_size": 16}


def f32(x):
    """`x` rounded to float32, as float64 (numbers both float32 and float64 code read alike)."""
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def random_state(agent, rng):
    """Random float32-valued parameters in `agent` (zero Adam moments), as named entries."""
    entries = agent.named_state()
    for e in entries:
        name, shape = e["name"], e["shape"]
        if name.startswith("adam_"):
            v = np.zeros(shape)
        elif name.endswith(".weight"):
            v = rng.standard_normal(shape) / math.sqrt(shape[1])
        else:
            v = rng.uniform(-0.3, 0.3, shape)
        e["values"] = f32(v).reshape(-1).tolist()
    agent.load_state(entries)
    return entries


def random_batch(rng, o, a, b, edge_actions=False):
    """A float32-valued batch of `b` union, expert and initial rows; with `edge_actions`, two union
    actions at -1 and 1 (clipped to ±(1 - EPS) before the atanh)."""
    batch = {k: f32(rng.standard_normal((b, a if k.endswith("actions") else o))) for k in BATCH_KEYS}
    for k in ("actions", "expert_actions"):
        batch[k] = f32(rng.uniform(-0.95, 0.95, (b, a)))
    if edge_actions:
        batch["actions"][0, 0], batch["actions"][1, -1] = 1.0, -1.0
    return batch


def random_draws(rng, b):
    """One update's random numbers, float32-valued, in the layout `TorchDemoDICE.update` reads."""
    return {"mix": f32(rng.uniform(size=b)), "shuffle": rng.permutation(b), "nu_mix": f32(rng.uniform(size=b))}


def tensors(batch, dtype):
    return {k: torch.as_tensor(v, dtype=dtype) for k, v in batch.items()}


def state_dict(agent):
    return {e["name"]: np.asarray(e["values"]).reshape(e["shape"]) for e in agent.named_state()}


def test_given_draws_are_the_numbers_torch_draws():
    """With draws=None the update draws from the learner's generator in the authors' order (the
    cost penalty's uniforms, the shuffle's permutation, nu's uniforms); the same numbers given
    reproduce it bit for bit."""
    o, a, b = 5, 2, 9
    agent = TorchDemoDICE(o, a, seed=3, **SMALL)
    twin = copy.deepcopy(agent)
    batch = tensors(random_batch(np.random.default_rng(1), o, a, b), torch.float32)
    g = torch.Generator()
    g.set_state(agent.generator.get_state())
    drawn = agent.update(batch)
    draws = {"mix": torch.rand(b, generator=g), "shuffle": torch.randperm(b, generator=g)}
    draws["nu_mix"] = torch.rand(b, generator=g)
    given = twin.update(batch, draws=draws)
    assert given == drawn
    for (k, x), y in zip(state_dict(agent).items(), state_dict(twin).values()):
        np.testing.assert_array_equal(x, y, err_msg=k)
    assert not np.array_equal(
        state_dict(agent)["nu.0.weight"], state_dict(TorchDemoDICE(o, a, seed=3, **SMALL))["nu.0.weight"]
    )


def mlp_np(p, prefix, x):
    """The ReLU MLP `prefix` of the named parameters `p` at rows `x`: its outputs, and the input
    gradients of its first output (W0^T diag(m1) W1^T diag(m2) w2 per row)."""
    h1 = np.maximum(x @ p[f"{prefix}.0.weight"].T + p[f"{prefix}.0.bias"], 0.0)
    h2 = np.maximum(h1 @ p[f"{prefix}.1.weight"].T + p[f"{prefix}.1.bias"], 0.0)
    out = h2 @ p[f"{prefix}.2.weight"].T + p.get(f"{prefix}.2.bias", 0.0)
    d2 = (h2 > 0) * p[f"{prefix}.2.weight"][0]
    d1 = (h1 > 0) * (d2 @ p[f"{prefix}.1.weight"])
    return out, d1 @ p[f"{prefix}.0.weight"]


def softplus(x):
    return np.logaddexp(0.0, x)


def authors_stats(p, batch, draws, cfg, a):
    """`DemoDICE.update`'s statistics written out in numpy from `demodice.py` and `utils.py`."""
    s, act, s2 = batch["observations"], batch["actions"], batch["next_observations"]
    es, ea, es2 = batch["expert_observations"], batch["expert_actions"], batch["expert_next_observations"]
    expert_in, union_in = np.concatenate([es, ea], 1), np.concatenate([s, act], 1)
    e = mlp_np(p, "cost", expert_in)[0][:, 0]
    u = mlp_np(p, "cost", union_in)[0][:, 0]
    mix = draws["mix"][:, None]
    mixed = np.concatenate(
        [mix * expert_in + (1 - mix) * union_in, mix * union_in[draws["shuffle"]] + (1 - mix) * union_in]
    )
    logits, dlogits = mlp_np(p, "cost", mixed)
    sig = 1.0 / (1.0 + np.exp(-logits))
    inner = 1.0 / (sig + EPS2) - 1.0 + EPS2
    dg = (-sig * (1 - sig) / (sig + EPS2) ** 2 / inner) * dlogits  # d log(inner) / d x
    cost_gp = np.mean((np.linalg.norm(dg + EPS, axis=1) - 1.0) ** 2)
    union_cost = np.log(1.0 / (1.0 / (1.0 + np.exp(-u)) + EPS2) - 1.0 + EPS2)
    nu = lambda x: mlp_np(p, "nu", x)[0][:, 0]  # noqa: E731
    adv = -union_cost + cfg["discount"] * nu(s2) - nu(s)
    k = 1.0 + cfg["alpha"]
    m = np.max(adv / k)
    nu_mix = draws["nu_mix"][:, None]
    inter = np.concatenate([s, nu_mix * es + (1 - nu_mix) * s, nu_mix * es2 + (1 - nu_mix) * s2])
    nu_gp = np.mean(np.sum((mlp_np(p, "nu", inter)[1] + EPS) ** 2, axis=1))
    w = np.exp(adv / k) / np.mean(np.exp(adv / k))
    out = mlp_np(p, "actor", s)[0]
    mean, log_std = np.clip(out[:, :a], -7, 7), np.clip(out[:, a:], -5, 2)
    x = np.arctanh(np.clip(act, -1 + EPS, 1 - EPS))
    normal = -0.5 * ((x - mean) / np.exp(log_std)) ** 2 - log_std - 0.5 * math.log(2 * math.pi)
    log_prob = normal.sum(1) - np.log(1 - act**2 + EPS).sum(1)
    return {
        "cost_loss": np.mean(softplus(-e)) + np.mean(softplus(u)) + cfg["cost_grad_penalty"] * cost_gp,
        "nu_loss": k * (m + np.log(np.sum(np.exp(adv / k - m))))
        + (1 - cfg["discount"]) * np.mean(nu(batch["initial_observations"]))
        + cfg["nu_grad_penalty"] * nu_gp,
        "actor_loss": -np.mean(w * log_prob),
        "cost_grad_penalty": cost_gp,
        "nu_grad_penalty": nu_gp,
        "expert_nu": np.mean(nu(es)),
        "union_nu": np.mean(nu(s)),
        "init_nu": np.mean(nu(batch["initial_observations"])),
        "union_adv": np.mean(adv),
    }


@pytest.mark.parametrize(
    "cfg",
    [{}, {"alpha": 0.0, "discount": 0.9, "cost_grad_penalty": 1.0, "nu_grad_penalty": 0.5}],
    ids=["default", "alpha0"],
)
def test_stats_are_the_authors_formulas(cfg):
    """Every statistic of one update equals the authors' expression of it, in numpy: tfgan's
    minimax discriminator loss, the cost penalty at the 2B mixed rows (analytic input gradients of
    the ReLU MLP), nu's log-sum-exp, initial and penalty terms, the weighted tanh-Gaussian log
    density with the clips; two union actions at ±1."""
    o, a, b = 4, 3, 11
    cfg = {**demodice_torch.DEFAULTS, **SMALL, **cfg}
    rng = np.random.default_rng(5)
    agent = TorchDemoDICE(o, a, dtype=torch.float64, **cfg)
    random_state(agent, rng)
    with torch.no_grad():  # some actor outputs outside the clips: mean rows x 4, log-std rows + 1.5
        agent.actor[-1].weight[:a] *= 4.0
        agent.actor[-1].bias[a:] += 1.5
    p = state_dict(agent)
    batch, draws = random_batch(rng, o, a, b, edge_actions=True), random_draws(rng, b)
    stats = agent.update(tensors(batch, torch.float64), draws=draws)
    want = authors_stats(p, batch, draws, cfg, a)
    for k in STATS:
        assert stats[k] == pytest.approx(want[k], rel=1e-10, abs=1e-12), k
    raw = mlp_np(p, "actor", batch["observations"])[0]
    assert (np.abs(raw[:, :a]) > 7).any() or (raw[:, a:] > 2).any(), "no clip bites"


def test_weights_have_mean_one_without_overflow():
    """The actor's weights are exp(adv / (1 + α)) over their mean: mean 1, B · softmax(adv / (1 +
    α)); nu's first term is (1 + α) logsumexp(adv / (1 + α)), a log of a sum (not of a mean), both
    finite with advantages far beyond exp's range."""
    o, a, b, alpha = 3, 2, 10, 0.1
    agent = TorchDemoDICE(o, a, dtype=torch.float64, hidden_size=8, alpha=alpha, nu_grad_penalty=0.0)
    rng = np.random.default_rng(6)
    random_state(agent, rng)
    batch, draws = tensors(random_batch(rng, o, a, b), torch.float64), random_draws(rng, b)
    for scale in (1.0, 1e4):
        with torch.no_grad():
            agent.nu[-1].weight *= scale
        out = agent.losses(batch, draws)
        adv, w = out["adv"].detach(), out["weights"]
        assert torch.all(torch.isfinite(w)) and torch.isfinite(out["nu_loss"])
        assert w.mean().item() == pytest.approx(1.0, rel=1e-12)
        np.testing.assert_allclose(w.numpy(), b * torch.softmax(adv / (1 + alpha), 0).numpy(), rtol=1e-12, atol=1e-300)
        if scale > 1:
            assert (adv.abs() / (1 + alpha)).max() > 1000.0, "the advantages overflow exp"
        z = (adv / (1 + alpha)).numpy()
        lse = z.max() + np.log(np.sum(np.exp(z - z.max())))
        init = (1 - 0.99) * out["init_nu"].item()
        assert out["nu_loss"].item() == pytest.approx((1 + alpha) * lse + init, rel=1e-12)
        assert lse > np.log(np.mean(np.exp(z - z.max()))) + z.max(), "a sum, not a mean"


@pytest.mark.parametrize(
    "cfg",
    [{}, {"alpha": 0.0, "cost_grad_penalty": 2.0, "nu_grad_penalty": 0.5, "discount": 0.8}],
    ids=["default", "strong-penalties"],
)
def test_each_step_follows_the_gradient_of_its_loss(cfg):
    """Adam's first step with ε = 1e6 and rate 1 is -g / (|g| + 1e6), so it gives each gradient
    back; every tensor's equals central differences of the loss that trains it (the cost:
    cost_loss, nu: nu_loss, the actor: actor_loss, each with its gradient penalty), the losses
    those the update reports, at perturbed start-of-step parameters."""
    o, a, b, eps_adam = 3, 2, 7, 1e6
    cfg = {**cfg, "hidden_size": 4, "actor_lr": 1.0, "critic_lr": 1.0, "adam_eps": eps_adam}
    rng = np.random.default_rng(3)
    agent = TorchDemoDICE(o, a, dtype=torch.float64, **cfg)
    random_state(agent, rng)
    batch, draws = tensors(random_batch(rng, o, a, b, edge_actions=True), torch.float64), random_draws(rng, b)
    before = state_dict(agent)
    stepped = copy.deepcopy(agent)
    stats = stepped.update(batch, draws=draws)
    assert stats == {k: v.item() for k, v in agent.losses(batch, draws).items() if k in STATS}
    after = state_dict(stepped)
    h, checked = 1e-6, 0
    for name, param in agent._tensors().items():
        step = (after[name] - before[name]).reshape(-1)
        grad = -step * eps_adam / (1.0 - np.abs(step))
        loss = {"cost": "cost_loss", "nu": "nu_loss", "actor": "actor_loss"}[name.split(".")[0]]
        for i in range(grad.size):
            fd = []
            for sign in (1, -1):
                with torch.no_grad():
                    param.view(-1)[i] = before[name].reshape(-1)[i] + sign * h
                fd.append(agent.losses(batch, draws)[loss].item())
            with torch.no_grad():
                param.view(-1)[i] = before[name].reshape(-1)[i]
            want = (fd[0] - fd[1]) / (2 * h)
            assert grad[i] == pytest.approx(want, rel=1e-5, abs=1e-7), f"{name}[{i}]"
            checked += abs(want) > 1e-3
    assert checked > 60, "the gradients checked are mostly zeros"


def test_penalties_reach_the_gradients():
    """The penalties' coefficients change the steps of the cost and of nu's weights (their second
    derivatives are trained through), and nothing else's: nu's input gradient, hence its penalty,
    does not depend on its biases (but through the ReLU masks), nor the actor's loss on either."""
    o, a, b = 3, 2, 7
    rng = np.random.default_rng(8)
    base = TorchDemoDICE(o, a, dtype=torch.float64, hidden_size=8, cost_grad_penalty=0.0, nu_grad_penalty=0.0)
    entries = random_state(base, rng)
    batch, draws = tensors(random_batch(rng, o, a, b), torch.float64), random_draws(rng, b)
    pen = TorchDemoDICE(o, a, dtype=torch.float64, hidden_size=8, cost_grad_penalty=1.0, nu_grad_penalty=1.0)
    pen.load_state(entries)
    s0, s1 = base.update(batch, draws=draws), pen.update(batch, draws=draws)
    assert s0["cost_grad_penalty"] == s1["cost_grad_penalty"] > 0 and s0["nu_grad_penalty"] == s1["nu_grad_penalty"] > 0
    x, y = state_dict(base), state_dict(pen)
    for name in x:
        net = name.split(".")[-3]  # cost.0.weight, adam_m.cost.0.weight
        same = net == "actor" or (net == "nu" and name.endswith(".bias"))
        assert np.array_equal(x[name], y[name]) == same, name


def test_load_state_resumes_adam():
    """A learner loaded from another's state after one update, with step 1, takes the same second
    update (moments and bias correction), as the Rust example's `step` reads; at step 0 non-zero
    moments are refused."""
    o, a, b = 4, 2, 6
    rng = np.random.default_rng(9)
    agent = TorchDemoDICE(o, a, dtype=torch.float64, **SMALL)
    random_state(agent, rng)
    updates = [(tensors(random_batch(rng, o, a, b), torch.float64), random_draws(rng, b)) for _ in range(2)]
    agent.update(*updates[0])
    saved = agent.named_state()
    resumed = TorchDemoDICE(o, a, dtype=torch.float64, seed=11, **SMALL)
    with pytest.raises(ValueError, match="step 0"):
        resumed.load_state(saved)
    resumed.load_state(saved, step=1)
    assert agent.update(*updates[1]) == resumed.update(*updates[1])
    for (k, x), y in zip(state_dict(agent).items(), state_dict(resumed).values()):
        np.testing.assert_array_equal(x, y, err_msg=k)


def test_init_is_keras_he_normal():
    """Weights: a normal truncated at 2 standard deviations with standard deviation sqrt(2 / fan_in)
    (Keras's he_normal); biases zero; no bias on the cost's and nu's last layers; the actor's last
    layer 2 · action_dim wide."""
    o, a, hidden = 11, 3, 256
    agent = TorchDemoDICE(o, a, seed=1, hidden_size=hidden)
    shapes = {e["name"]: e["shape"] for e in agent.named_state()}
    assert "cost.2.bias" not in shapes and "nu.2.bias" not in shapes
    assert shapes["cost.0.weight"] == [hidden, o + a] and shapes["nu.2.weight"] == [1, hidden]
    assert shapes["actor.2.weight"] == [2 * a, hidden] and shapes["actor.2.bias"] == [2 * a]
    assert len(shapes) == 3 * 16
    for name, t in agent._tensors().items():
        v = t.detach().numpy()
        if name.endswith("bias"):
            assert not v.any(), name
            continue
        std = math.sqrt(2.0 / v.shape[1])
        assert np.abs(v).max() <= 2 * std / demodice_torch.HE_NORMAL_TRUNCATION + 1e-6, name
        if v.size >= 1000:
            assert v.std() == pytest.approx(std, rel=0.05), name


@pytest.fixture(scope="session")
def demodice_update():
    """seabo-learn's `demodice_update` example, built: one update of a JSON document."""
    if not (ROOT / "crates" / "seabo-learn" / "examples" / "demodice_update.rs").exists():
        pytest.fail("no example demodice_update (crates/seabo-learn/examples/demodice_update.rs)")
    exe = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "release" / "examples" / "demodice_update"
    cmd = ["cargo", "build", "--release", "-q", "--workspace", "--example", "demodice_update"]
    subprocess.run(cmd, cwd=ROOT, check=True)
    return exe


# seabo's cost and value keep an output bias held at 0 where the authors' layers have none.
HELD_BIASES = [f"{p}{net}.2.bias" for p in ("", "adam_m.", "adam_v.") for net in ("cost", "nu")]


def rust_update(exe, cfg, o, a, step, state, batch, draws):
    """The example's stats and state after one update of `state` (`step` updates done), less
    the output biases it holds at 0 (checked to be 0)."""
    zeros = [{"name": k, "shape": [1], "values": [0.0]} for k in HELD_BIASES]
    doc = {"config": cfg, "obs_dim": o, "action_dim": a, "step": step, "state": state + zeros}
    doc["batch"] = {k: np.asarray(v).reshape(-1).tolist() for k, v in batch.items()}
    doc["draws"] = {k: np.asarray(v).tolist() for k, v in draws.items()}
    out = subprocess.run([str(exe)], input=json.dumps(doc), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, f"demodice_update failed: {out.stderr}"
    rust = json.loads(out.stdout.strip().splitlines()[-1])
    held = [e for e in rust["state"] if e["name"] in HELD_BIASES]
    assert sorted(e["name"] for e in held) == sorted(HELD_BIASES)
    assert all(e["values"] == [0.0] for e in held), held
    rust["state"] = [e for e in rust["state"] if e["name"] not in HELD_BIASES]
    return rust


RUST_CASES = {
    "defaults": ({}, 8),
    "lobsdice": ({"cost_key": "ss"}, 8),
    "alpha0": ({"alpha": 0.0}, 8),
    "no-penalties": ({"cost_grad_penalty": 0.0, "nu_grad_penalty": 0.0, "discount": 0.9}, 8),
    "alpha0-strong-penalties": (
        {"alpha": 0.0, "cost_grad_penalty": 1.0, "nu_grad_penalty": 0.1, "actor_lr": 1e-3, "adam_eps": 1e-8},
        13,
    ),
}


@pytest.mark.parametrize("case", sorted(RUST_CASES))
def test_seabo_demodice_update_equals_torch(demodice_update, case):
    """Two updates from random parameters (Adam's steps 1 and 2), seabo-learn's float32 update
    against the float64 transcription: every statistic and every tensor within 1e-5; two union
    actions at ±1 (the atanh's clip)."""
    extra, b = RUST_CASES[case]
    o, a = 5, 2
    cfg = {**SMALL, **extra, "batch_size": b}
    rng = np.random.default_rng(sorted(RUST_CASES).index(case))
    agent = TorchDemoDICE(o, a, dtype=torch.float64, **cfg)
    state = random_state(agent, rng)
    updates = [(random_batch(rng, o, a, b, edge_actions=True), random_draws(rng, b)) for _ in range(2)]
    for step, (batch, draws) in enumerate(updates):
        stats = agent.update(tensors(batch, torch.float64), draws=draws)
        rust = rust_update(demodice_update, cfg, o, a, step, state, batch, draws)
        state = agent.named_state()
        assert_matches(rust, stats, state, f"{case} update {step + 1}", STATS)
