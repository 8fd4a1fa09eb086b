"""benchmarks/td7_torch.py, the PyTorch transcription of the TD7 authors' offline update
(sfujim/TD7 `TD7.py` `Agent.train`, offline): its statistics and priorities are the authors'
formulas, written out again in numpy; each optimiser steps along the gradient of the loss it
reports (its targets held, as the authors' `no_grad` and `detach` hold them); AvgL1Norm and
LAP_huber are the authors'; the value clip starts at [0, 0] and takes the running max and min
every `target_update_rate` steps; the four hard copies happen then and only then; its given draws
are the numbers torch would draw; a saved state resumes where it stopped; and seabo-learn's TD7
update (the `td7_update` example of seabo-learn) equals it, statistics, priorities and every
tensor, on small networks at several steps and settings."""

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
td7_torch = load_benchmark("td7_torch")
TorchTD7, STATS = td7_torch.TorchTD7, td7_torch.STATS

SMALL = {"hidden_size": 16, "zs_dim": 8}
PREFIXES = ("encoder", "fixed_encoder", "fixed_encoder_target", "actor", "target_actor", "q1", "q2")
PREFIXES += ("target_q1", "target_q2")


def f32(x):
    """`x` rounded to float32, as float64 (numbers both float32 and float64 code read alike)."""
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def random_state(agent, rng, step=0, moments=False, clip=None, scale=1.0):
    """Random float32-valued tensors loaded into `agent` with `step` updates done, every copy
    (targets, fixed encoders) its own; with `moments`, random Adam moments (v > 0) of each
    optimiser that has stepped by then (zeros for the others); `clip`: the value clip (else the
    initial one). The entries."""
    entries = agent.named_state()
    for e in entries:
        name, shape = e["name"], e["shape"]
        stepped = moments and agent.adam_steps(name.split(".")[1], step) > 0 if name.startswith("adam_") else False
        if name == "value_clip":
            v = np.asarray(clip if clip is not None else td7_torch.INITIAL_VALUE_CLIP)
        elif name.startswith("adam_m."):
            v = 1e-3 * rng.standard_normal(shape) if stepped else np.zeros(shape)
        elif name.startswith("adam_v."):
            v = 1e-6 * rng.uniform(0.1, 2.0, shape) if stepped else np.zeros(shape)
        elif name.endswith(".weight"):
            v = scale * rng.standard_normal(shape) / math.sqrt(shape[1])
        else:
            v = rng.uniform(-0.3, 0.3, shape)
        e["values"] = f32(v).reshape(-1).tolist()
    agent.load_state(entries, step=step)
    return entries


def random_batch(rng, o, a, b, terminals=True, edge_actions=True):
    """A float32-valued batch; with `terminals`, a third of the rows end (not_done 0); with
    `edge_actions`, two actions at -1 and 1."""
    batch = {
        "observations": f32(rng.standard_normal((b, o))),
        "actions": f32(rng.uniform(-0.95, 0.95, (b, a))),
        "rewards": f32(rng.standard_normal(b)),
        "next_observations": f32(rng.standard_normal((b, o))),
        "not_done": f32(rng.uniform(size=b) > 0.33) if terminals else np.ones(b),
    }
    if edge_actions:
        batch["actions"][0, 0], batch["actions"][1, -1] = 1.0, -1.0
    return batch


def random_noise(rng, b, a, cfg=None):
    """The clipped target policy noise, float32-valued, some of it at the clip."""
    c = {**td7_torch.DEFAULTS, **(cfg or {})}
    eps = 2.0 * rng.standard_normal((b, a))  # twice the scale: some at the clip
    return {"noise": f32(np.clip(c["policy_noise"] * eps, -c["noise_clip"], c["noise_clip"]))}


def tensors(batch, dtype):
    return {k: torch.as_tensor(v, dtype=dtype) for k, v in batch.items()}


def state_dict(agent):
    return {e["name"]: np.asarray(e["values"]).reshape(e["shape"]) for e in agent.named_state()}


# --- the authors' networks and losses in numpy -----------------------------------------------------


def lin(p, name, x):
    return x @ p[f"{name}.weight"].T + p[f"{name}.bias"]


def elu(x):
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0.0)))


def avg_l1(x):
    return x / np.maximum(np.abs(x).mean(-1, keepdims=True), 1e-8)


def np_zs(p, enc, s):
    h = elu(lin(p, f"{enc}.zs.0", s))
    h = elu(lin(p, f"{enc}.zs.1", h))
    return avg_l1(lin(p, f"{enc}.zs.2", h))


def np_zsa(p, enc, zs, a):
    h = elu(lin(p, f"{enc}.zsa.0", np.concatenate([zs, a], 1)))
    h = elu(lin(p, f"{enc}.zsa.1", h))
    return lin(p, f"{enc}.zsa.2", h)


def np_actor(p, actor, s, zs):
    h = np.concatenate([avg_l1(lin(p, f"{actor}.0", s)), zs], 1)
    h = np.maximum(lin(p, f"{actor}.1", h), 0.0)
    h = np.maximum(lin(p, f"{actor}.2", h), 0.0)
    return np.tanh(lin(p, f"{actor}.3", h))


def np_critic(p, q1, q2, s, a, zsa, zs):
    """[B, 2]: the heads `q1` and `q2` (seabo's names) of the authors' `Critic.forward`."""
    out = []
    for q in (q1, q2):
        h = np.concatenate([avg_l1(lin(p, f"{q}.0", np.concatenate([s, a], 1))), zsa, zs], 1)
        h = elu(lin(p, f"{q}.1", h))
        h = elu(lin(p, f"{q}.2", h))
        out.append(lin(p, f"{q}.3", h))
    return np.concatenate(out, 1)


def np_lap_huber(x, m):
    return np.where(x < m, 0.5 * x**2, m * x).sum(1).mean()


def authors_encoder_loss(p, batch, next_zs=None):
    """`mse(zsa(zs(s), a), zs(s'))` of the encoder `p`; `next_zs`: the target held."""
    s, a = batch["observations"], batch["actions"]
    next_zs = np_zs(p, "encoder", batch["next_observations"]) if next_zs is None else next_zs
    return np.mean((np_zsa(p, "encoder", np_zs(p, "encoder", s), a) - next_zs) ** 2)


def authors_target(p, batch, noise, cfg, clip):
    """The critic target `y` [B, 1] of `Agent.train` at the copies `p`, the value clip `clip`."""
    s2, r, nd = batch["next_observations"], batch["rewards"][:, None], batch["not_done"][:, None]
    zs2 = np_zs(p, "fixed_encoder_target", s2)
    a2 = np.clip(np_actor(p, "target_actor", s2, zs2) + noise, -1.0, 1.0)
    q2 = np_critic(p, "target_q1", "target_q2", s2, a2, np_zsa(p, "fixed_encoder_target", zs2, a2), zs2).min(1)
    return r + nd * cfg["discount"] * np.clip(q2[:, None], clip[3], clip[2]), q2


def authors_critic(p, batch, y, cfg):
    """The critic's Q [B, 2], `LAP_huber(|Q - y|)` and the LAP priorities at the critic `p`."""
    s, a = batch["observations"], batch["actions"]
    zs = np_zs(p, "fixed_encoder", s)
    q = np_critic(p, "q1", "q2", s, a, np_zsa(p, "fixed_encoder", zs, a), zs)
    td = np.abs(q - y)
    priorities = np.maximum(td.max(1), cfg["min_priority"]) ** cfg["lap_alpha"]
    return q, np_lap_huber(td, cfg["min_priority"]), priorities, td


def authors_actor(p_actor, p_critic, batch, cfg, scale=None):
    """The offline actor loss at the actor `p_actor` and the critic `p_critic` (its fixed encoder
    too); `scale`: the detached `|Q|.mean()` held. The loss, the bc term, lambda."""
    s, a = batch["observations"], batch["actions"]
    zs = np_zs(p_critic, "fixed_encoder", s)
    pi = np_actor(p_actor, "actor", s, zs)
    q = np_critic(p_critic, "q1", "q2", s, pi, np_zsa(p_critic, "fixed_encoder", zs, pi), zs)
    bc = np.mean((pi - a) ** 2)
    lam = cfg["lmbda"] * (np.abs(q).mean() if scale is None else scale)
    return -q.mean() + lam * bc, bc, lam


# --- the transcription's parts ---------------------------------------------------------------------


def test_avg_l1_norm_and_lap_huber_by_hand():
    """AvgL1Norm divides each row by the mean of its absolute values (at least 1e-8: a zero row
    stays zero); LAP_huber is 0.5 x^2 below min_priority and min_priority * x from it on (the
    authors' form: it jumps by 0.5 at x = 1 while its gradient is Huber's), summed over the two
    heads and averaged over the rows."""
    x = torch.tensor([[1.0, -3.0, 2.0], [0.0, 0.0, 0.0], [1e-9, -1e-9, 0.0]], dtype=torch.float64)
    got = td7_torch.avg_l1_norm(x).numpy()
    np.testing.assert_allclose(got[0], [0.5, -1.5, 1.0], rtol=1e-15)
    np.testing.assert_array_equal(got[1], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(got[2], [0.1, -0.1, 0.0], rtol=1e-12)  # 1e-9 over the clamped 1e-8
    td = torch.tensor([[0.5, 2.0], [1.0, 0.0], [0.999, 3.0]], dtype=torch.float64)
    want = ((0.125 + 2.0) + (1.0 + 0.0) + (0.5 * 0.999**2 + 3.0)) / 3
    assert td7_torch.lap_huber(td).item() == pytest.approx(want, rel=1e-15)
    want = ((0.125 + 0.5 * 4.0) + (0.5 + 0.0) + (0.5 * 0.999**2 + 2.5 * 3.0)) / 3  # min_priority 2.5
    assert td7_torch.lap_huber(td, 2.5).item() == pytest.approx(want, rel=1e-15)
    g = torch.linspace(0.9, 1.1, 5, dtype=torch.float64).reshape(-1, 1).requires_grad_(True)
    td7_torch.lap_huber(g).backward()
    np.testing.assert_allclose(g.grad.numpy().reshape(-1) * 5, [0.9, 0.95, 1.0, 1.0, 1.0], rtol=1e-10)


def test_init_is_pytorchs_default_with_equal_copies():
    """seabo's names and shapes ([out, in] weights: the encoder's zsa.0 reads [zs, a], the actor's
    1 [AvgL1Norm(l0(s)), zs], each critic's 1 [AvgL1Norm(q0(s, a)), zsa, zs]); every copy equal
    to its network at the start; PyTorch's default nn.Linear initialisation (uniform in
    ±1/sqrt(fan_in)), the same for the same seed; zero moments; the initial value clip."""
    o, a, h, z = 11, 3, 32, 8
    agent = TorchTD7(o, a, seed=4, hidden_size=h, zs_dim=z)
    p = state_dict(agent)
    shapes = {k: list(v.shape) for k, v in p.items()}
    assert shapes["encoder.zs.0.weight"] == [h, o] and shapes["encoder.zs.2.weight"] == [z, h]
    assert shapes["encoder.zsa.0.weight"] == [h, z + a] and shapes["encoder.zsa.2.weight"] == [z, h]
    assert shapes["actor.0.weight"] == [h, o] and shapes["actor.1.weight"] == [h, h + z]
    assert shapes["actor.3.weight"] == [a, h]
    for q in ("q1", "q2"):
        assert shapes[f"{q}.0.weight"] == [h, o + a] and shapes[f"{q}.1.weight"] == [h, h + 2 * z]
        assert shapes[f"{q}.3.weight"] == [1, h] and shapes[f"{q}.3.bias"] == [1]
    assert shapes["value_clip"] == [4] and list(p["value_clip"]) == [-1e8, 1e8, 0.0, 0.0]
    # 6 encoder layers x 3 copies, 4 actor layers x 2, 4 critic layers x 4: weights and biases;
    # moments of the encoder, the actor and both critics (18 layers), m and v; the clip
    assert len(p) == 2 * (18 + 8 + 16) + 2 * 2 * 18 + 1
    for copy_, net in (("fixed_encoder", "encoder"), ("fixed_encoder_target", "encoder"), ("target_actor", "actor")):
        for k in p:
            if k.startswith(net + "."):
                np.testing.assert_array_equal(p[copy_ + k[len(net) :]], p[k], err_msg=k)
    for q in ("q1", "q2"):
        for k in p:
            if k.startswith(q + "."):
                np.testing.assert_array_equal(p["target_" + k], p[k], err_msg=k)
    assert not any(v.any() for k, v in p.items() if k.startswith("adam_"))
    for k, v in p.items():
        if k.startswith(("encoder.", "actor.", "q1.", "q2.")):
            fan_in = p[k.replace(".bias", ".weight")].shape[1]
            assert np.abs(v).max() <= 1 / math.sqrt(fan_in) + 1e-7, k
    same = state_dict(TorchTD7(o, a, seed=4, hidden_size=h, zs_dim=z))
    other = state_dict(TorchTD7(o, a, seed=5, hidden_size=h, zs_dim=z))
    assert all(np.array_equal(same[k], p[k]) for k in p)
    assert not np.array_equal(other["encoder.zs.0.weight"], p["encoder.zs.0.weight"])


def test_given_draws_are_the_numbers_torch_draws():
    """With draws=None the update draws the target policy noise from the learner's generator,
    `clamp(policy_noise * randn, -noise_clip, noise_clip)`; the same numbers given reproduce it
    bit for bit."""
    o, a, b = 5, 2, 9
    cfg = {**SMALL, "policy_noise": 0.4, "noise_clip": 0.3}
    agent = TorchTD7(o, a, seed=3, **cfg)
    twin = copy.deepcopy(agent)
    batch = tensors(random_batch(np.random.default_rng(1), o, a, b), torch.float32)
    g = torch.Generator()
    g.set_state(agent.generator.get_state())
    drawn = agent.update(batch)
    noise = (torch.randn(b, a, generator=g) * 0.4).clamp(-0.3, 0.3)
    assert (noise.abs() == 0.3).any(), "the clip bites"
    given = twin.update(batch, draws={"noise": noise})
    assert given[0] == drawn[0]
    np.testing.assert_array_equal(given[1], drawn[1])
    for (k, x), y in zip(state_dict(agent).items(), state_dict(twin).values()):
        np.testing.assert_array_equal(x, y, err_msg=k)


STATS_CASES = {
    "defaults": {},
    "other": {"discount": 0.9, "lmbda": 0.5, "lap_alpha": 0.6, "min_priority": 0.5, "critic_lr": 1e-3},
}


@pytest.mark.parametrize("case", sorted(STATS_CASES))
def test_stats_and_priorities_are_the_authors_formulas(case):
    """One actor step (update 2 of a state loaded at step 1) from random tensors, every copy its
    own and a value clip that bites at both ends: the encoder's loss, the critic's target (the
    fixed target encoder, the target actor with the noise, clamped to [-1, 1], the target critics'
    minimum clamped to [min_target, max_target], not_done), LAP_huber and the mean Q before the
    critic's step, the priorities `max_j |Q_j - y|` clamped below at min_priority to the power
    lap_alpha, the running max and min of y, and the actor's loss, bc term and lambda at the
    critic after its step, all equal the authors' expressions in numpy."""
    o, a, b = 4, 3, 12
    cfg = {**td7_torch.DEFAULTS, **SMALL, **STATS_CASES[case]}
    rng = np.random.default_rng(sorted(STATS_CASES).index(case))
    agent = TorchTD7(o, a, dtype=torch.float64, **cfg)
    random_state(agent, rng, step=1, moments=True, clip=[0.5, -0.7, -0.15, -0.6])
    p = state_dict(agent)
    clip = list(p["value_clip"])  # max, min, max_target, min_target (float32-valued)
    batch, draws = random_batch(rng, o, a, b), random_noise(rng, b, a, cfg)
    stats, priorities = agent.update(tensors(batch, torch.float64), draws=draws)
    after = state_dict(agent)

    assert stats["encoder_loss"] == pytest.approx(authors_encoder_loss(p, batch), rel=1e-10)
    y, q_next = authors_target(p, batch, draws["noise"], cfg, clip)
    assert (q_next > clip[2]).any() and (q_next < clip[3]).any(), "the value clip does not bite"
    q, loss, want_priorities, td = authors_critic(p, batch, y, cfg)
    assert stats["critic_loss"] == pytest.approx(loss, rel=1e-10)
    assert stats["q_mean"] == pytest.approx(q.mean(), rel=1e-10, abs=1e-12)
    np.testing.assert_allclose(priorities, want_priorities, rtol=1e-10)
    assert stats["priority_mean"] == pytest.approx(want_priorities.mean(), rel=1e-10)
    below = td.max(1) < cfg["min_priority"]
    assert below.any() and (~below).any(), "priorities on both sides of min_priority"
    np.testing.assert_allclose(priorities[below], cfg["min_priority"] ** cfg["lap_alpha"], rtol=1e-14)
    assert y.max() > clip[0] and y.min() < clip[1], "the running max and min do not move"
    np.testing.assert_allclose(after["value_clip"], [y.max(), y.min(), *clip[2:]], rtol=1e-14)
    critic_after = {k: v for k, v in after.items() if k.startswith(("q1.", "q2.", "fixed_encoder."))}
    actor_loss, bc, lam = authors_actor(p, critic_after, batch, cfg)
    assert stats["actor_loss"] == pytest.approx(actor_loss, rel=1e-10)
    assert stats["bc_loss"] == pytest.approx(bc, rel=1e-10)
    assert stats["lambda"] == pytest.approx(lam, rel=1e-10)
    # the critic's step moved the values the actor sees
    assert authors_actor(p, p, batch, cfg)[0] != pytest.approx(actor_loss, rel=1e-9)


def test_priorities_are_the_lap_formula():
    """The priorities: per row the larger of the two heads' |Q - y| (at the critic before its
    step), at least min_priority, to the power lap_alpha; rows whose errors are all below
    min_priority share min_priority ** lap_alpha; lap_alpha 0 makes every priority 1, as
    uniform sampling."""
    o, a, b = 3, 2, 10
    rng = np.random.default_rng(12)
    for alpha, floor in ((0.4, 1.0), (1.0, 0.2), (0.0, 1.0)):
        cfg = {**td7_torch.DEFAULTS, **SMALL, "lap_alpha": alpha, "min_priority": floor}
        agent = TorchTD7(o, a, dtype=torch.float64, **cfg)
        random_state(agent, rng)
        p = state_dict(agent)
        batch, draws = random_batch(rng, o, a, b), random_noise(rng, b, a)
        batch["rewards"] = batch["rewards"] * 2.0
        _, priorities = agent.update(tensors(batch, torch.float64), draws=draws)
        y, _ = authors_target(p, batch, draws["noise"], cfg, td7_torch.INITIAL_VALUE_CLIP)
        q, _, _, td = authors_critic(p, batch, y, cfg)
        want = np.maximum(np.abs(q - y).max(1), floor) ** alpha
        np.testing.assert_allclose(priorities, want, rtol=1e-10)
        if alpha == 0.0:
            np.testing.assert_array_equal(priorities, np.ones(b))
        else:
            assert len(set(priorities.round(12))) > 1


@pytest.mark.parametrize("policy_freq", [1, 2])
def test_each_step_follows_the_gradient_of_its_loss(policy_freq):
    """Adam's first step with ε = 1e6 and rate 1 is -g / (|g| + 1e6), so it gives each gradient
    back; every trained tensor's equals central differences of the loss that trains it, in numpy:
    the encoder's (its target zs(s') held), the critics' LAP_huber (the target y held), the
    actor's at the stepped critic (lambda's |Q| held, the authors' detach); the fixed encoders,
    the targets and (with policy_freq 2, at step 1) the actor do not move."""
    o, a, b, eps_adam = 3, 2, 7, 1e6
    cfg = {**td7_torch.DEFAULTS, "hidden_size": 4, "zs_dim": 3, "policy_freq": policy_freq}
    cfg.update(encoder_lr=1.0, critic_lr=1.0, actor_lr=1.0, adam_eps=eps_adam)
    rng = np.random.default_rng(3 + policy_freq)
    agent = TorchTD7(o, a, dtype=torch.float64, **cfg)
    random_state(agent, rng, clip=[1.0, -1.0, 0.5, -0.6], scale=2.0)
    batch, draws = random_batch(rng, o, a, b), random_noise(rng, b, a)
    before = state_dict(agent)
    stats, _ = agent.update(tensors(batch, torch.float64), draws=draws)
    after = state_dict(agent)

    next_zs = np_zs(before, "encoder", batch["next_observations"])
    y, _ = authors_target(before, batch, draws["noise"], cfg, before["value_clip"])
    _, _, _, td = authors_critic(before, batch, y, cfg)
    assert np.abs(td - 1.0).min() > 1e-4, "an error at LAP_huber's jump"
    crit = {k: v for k, v in after.items() if k.startswith(("q1.", "q2.", "fixed_encoder."))}
    zs = np_zs(before, "fixed_encoder", batch["observations"])
    pi = np_actor(before, "actor", batch["observations"], zs)
    zsa = np_zsa(before, "fixed_encoder", zs, pi)
    scale = np.abs(np_critic(crit, "q1", "q2", batch["observations"], pi, zsa, zs)).mean()
    losses = {
        "encoder": lambda p: authors_encoder_loss(p, batch, next_zs),
        "q": lambda p: authors_critic(p, batch, y, cfg)[1],
        "actor": lambda p: authors_actor(p, {**p, **crit}, batch, cfg, scale)[0],
    }
    assert losses["encoder"](before) == pytest.approx(stats["encoder_loss"], rel=1e-10)
    assert losses["q"](before) == pytest.approx(stats["critic_loss"], rel=1e-10)
    if policy_freq == 1:
        assert losses["actor"](before) == pytest.approx(stats["actor_loss"], rel=1e-10)
    h, checked = 1e-6, 0
    for name in before:
        prefix = name.split(".")[0]
        trained = prefix in ("encoder", "q1", "q2") or (prefix == "actor" and policy_freq == 1)
        if not trained or name.startswith("adam_") or name == "value_clip":
            if not name.startswith("adam_") and name != "value_clip":
                np.testing.assert_array_equal(after[name], before[name], err_msg=name)
            continue
        step = (after[name] - before[name]).reshape(-1)
        grad = -step * eps_adam / (1.0 - np.abs(step))
        loss = losses["q" if prefix in ("q1", "q2") else prefix]
        for i in range(grad.size):
            fd = []
            for sign in (1, -1):
                p = dict(before)
                p[name] = before[name].copy().reshape(-1)
                p[name][i] += sign * h
                p[name] = p[name].reshape(before[name].shape)
                fd.append(loss(p))
            want = (fd[0] - fd[1]) / (2 * h)
            assert grad[i] == pytest.approx(want, rel=1e-5, abs=1e-7), f"{name}[{i}]"
            checked += abs(want) > 1e-3
    assert checked > (120 if policy_freq == 1 else 80), f"the gradients checked are mostly zeros ({checked})"


def test_value_clip_starts_at_zero_and_takes_the_running_max_at_250():
    """The targets of the first 250 updates are the rewards alone (clamped to [0, 0], whatever the
    target critics say), max and min their running max and min (from -1e8 and 1e8); at the 250th
    update (the authors' target_update_rate) max_target and min_target take them, and update 251
    clamps the target critics' minimum to that range."""
    o, a, b = 3, 2, 6
    cfg = {**td7_torch.DEFAULTS, "hidden_size": 8, "zs_dim": 4}
    rng = np.random.default_rng(250)
    agent = TorchTD7(o, a, dtype=torch.float64, **cfg)
    random_state(agent, rng, scale=3.0)
    assert agent.value_clip() == [-1e8, 1e8, 0.0, 0.0]
    hi, lo = -math.inf, math.inf
    for step in range(1, 252):
        batch, draws = random_batch(rng, o, a, b, edge_actions=False), random_noise(rng, b, a)
        p = state_dict(agent)
        clip = list(p["value_clip"])
        agent.update(tensors(batch, torch.float64), draws=draws)
        y, q_next = authors_target(p, batch, draws["noise"], cfg, clip)
        if step <= 250:
            assert clip[2:] == [0.0, 0.0]
            np.testing.assert_array_equal(y[:, 0], batch["rewards"])
            assert np.abs(q_next).max() > 0.1
        else:
            assert clip[2:] == [hi, lo] and hi > 0 > lo
            assert (q_next > hi).any() or (q_next < lo).any(), "the clip does not bite at 251"
        hi, lo = max(hi, y.max()), min(lo, y.min())
        want = [hi, lo, *(clip[2:] if step != 250 else [hi, lo])]
        np.testing.assert_allclose(agent.value_clip(), want, rtol=1e-14, err_msg=f"step {step}")


def test_hard_copies_at_target_update_rate():
    """Every target_update_rate-th update (3 here) and only then: target_actor <- actor (after the
    actor's step), target critics <- critics (after theirs), fixed_encoder_target <- the fixed
    encoder of before, fixed_encoder <- encoder (after its step); the actor steps every
    policy_freq-th update (2) and its statistics stay those of its last step between."""
    o, a, b = 3, 2, 5
    cfg = {**SMALL, "target_update_rate": 3, "policy_freq": 2}
    rng = np.random.default_rng(7)
    agent = TorchTD7(o, a, dtype=torch.float64, **cfg)
    random_state(agent, rng)

    def net(p, prefix):
        return {k[len(prefix) + 1 :]: v for k, v in p.items() if k.startswith(prefix + ".")}

    def same(x, y):
        return sorted(x) == sorted(y) and all(np.array_equal(x[k], y[k]) for k in x)

    last_actor = None
    for step in range(1, 8):
        before = state_dict(agent)
        stats, _ = agent.update(tensors(random_batch(rng, o, a, b), torch.float64), draws=random_noise(rng, b, a))
        after = state_dict(agent)
        copied = step % 3 == 0
        for target, source in (("target_actor", "actor"), ("target_q1", "q1"), ("target_q2", "q2")):
            want = net(after, source) if copied else net(before, target)
            assert same(net(after, target), want), (step, target)
        want = net(before, "fixed_encoder") if copied else net(before, "fixed_encoder_target")
        assert same(net(after, "fixed_encoder_target"), want), step
        want = net(after, "encoder") if copied else net(before, "fixed_encoder")
        assert same(net(after, "fixed_encoder"), want), step
        assert not same(net(after, "encoder"), net(before, "encoder"))
        assert same(net(after, "actor"), net(before, "actor")) == (step % 2 == 1), step
        actor_stats = [stats[k] for k in td7_torch.ACTOR_STATS]
        if step == 1:
            assert actor_stats == [0.0, 0.0, 0.0]
        elif step % 2 == 1:
            assert actor_stats == last_actor
        else:
            assert actor_stats != last_actor
        last_actor = actor_stats


def test_load_state_resumes():
    """A learner loaded from another's state after 3 updates (the actor's Adam at 1 step, the
    others' at 3; target_update_rate 2, so a value clip of its own), with step 3, takes the same
    next two updates, bit for bit; non-zero moments of an optimiser that has not stepped are
    refused (any at step 0, the actor's at step 1 with policy_freq 2), and so is a state without
    its value clip."""
    o, a, b = 4, 2, 6
    cfg = {**SMALL, "target_update_rate": 2}
    rng = np.random.default_rng(9)
    agent = TorchTD7(o, a, dtype=torch.float64, **cfg)
    random_state(agent, rng)
    updates = [(tensors(random_batch(rng, o, a, b), torch.float64), random_noise(rng, b, a)) for _ in range(5)]
    for u in updates[:3]:
        agent.update(*u)
    saved = agent.named_state()
    assert agent.value_clip()[2:] != [0.0, 0.0]
    resumed = TorchTD7(o, a, dtype=torch.float64, seed=11, **cfg)
    with pytest.raises(ValueError, match="step 0"):
        resumed.load_state(saved)
    with pytest.raises(ValueError, match="moments of actor.0.weight at step 1"):
        resumed.load_state(saved, step=1)
    with pytest.raises(ValueError, match="value_clip"):
        resumed.load_state([e for e in saved if e["name"] != "value_clip"], step=3)
    resumed.load_state(saved, step=3)
    assert resumed.optimizer_steps() == agent.optimizer_steps() == {"encoder": 3, "critic": 3, "actor": 1}
    for u in updates[3:]:
        (s0, p0), (s1, p1) = agent.update(*u), resumed.update(*u)
        assert s0 == s1
        np.testing.assert_array_equal(p0, p1)
    for (k, x), y in zip(state_dict(agent).items(), state_dict(resumed).values()):
        np.testing.assert_array_equal(x, y, err_msg=k)


# --- seabo-learn's update against the transcription ------------------------------------------------


@pytest.fixture(scope="session")
def td7_update():
    """seabo-learn's `td7_update` example, built: one update of a JSON document."""
    if not (ROOT / "crates" / "seabo-learn" / "examples" / "td7_update.rs").exists():
        pytest.fail("no example td7_update (crates/seabo-learn/examples/td7_update.rs)")
    exe = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "release" / "examples" / "td7_update"
    cmd = ["cargo", "build", "--release", "-q", "--workspace", "--example", "td7_update"]
    subprocess.run(cmd, cwd=ROOT, check=True)
    return exe


def rust_update(exe, cfg, o, a, step, state, batch, draws):
    """The example's stats, state and priorities after one update of `state` (`step` updates
    done)."""
    doc = {"config": cfg, "obs_dim": o, "action_dim": a, "step": step, "state": state}
    doc["batch"] = {k: np.asarray(v).reshape(-1).tolist() for k, v in batch.items()}
    doc["draws"] = {k: np.asarray(v).reshape(-1).tolist() for k, v in draws.items()}
    out = subprocess.run([str(exe)], input=json.dumps(doc), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, f"td7_update failed: {out.stderr}"
    return json.loads(out.stdout.strip().splitlines()[-1])


# name -> (config, the learner's step before the update, a value clip of its own, Adam moments
# of their own (else the state of the transcription's own updates from step 0))
RUST_CASES = {
    # update 1: no actor step (policy_freq 2), the initial clip, zero moments
    "first": ({}, 0, False),
    # update 2: the actor's first step; its 3rd: an odd step; the state of the updates before
    "actor": ({}, 1, False),
    # update 250: the authors' target_update_rate, the copies and the clip taken
    "target-copy": ({}, 249, True),
    # update 251: an actor-free step past the copy, clipped by a range of its own
    "after-copy": ({}, 250, True),
    # update 6 with target_update_rate 3 and policy_freq 3: the actor's step and the copies at once
    "rate3": ({"target_update_rate": 3, "policy_freq": 3}, 5, True),
    "other": (
        {"discount": 0.9, "lmbda": 0.5, "lap_alpha": 0.6, "min_priority": 0.5, "encoder_lr": 1e-3},
        7,
        True,
    ),
    "adam": ({"adam_beta1": 0.8, "adam_beta2": 0.99, "adam_eps": 1e-6, "actor_lr": 1e-3}, 3, True),
}


@pytest.mark.parametrize("case", sorted(RUST_CASES))
def test_seabo_td7_update_equals_torch(td7_update, case):
    """seabo-learn's float32 update against the float64 transcription from the same state and
    step: every statistic, every priority and every tensor within 1e-5 (the value clip
    included), over two consecutive updates; a third of the rows terminal, two actions at ±1,
    some noise at its clip."""
    extra, step0, own = RUST_CASES[case]
    o, a, b = 5, 2, 8
    cfg = {**SMALL, **extra, "batch_size": b}
    rng = np.random.default_rng(100 + sorted(RUST_CASES).index(case))
    agent = TorchTD7(o, a, dtype=torch.float64, **cfg)
    if own:
        state = random_state(agent, rng, step=step0, moments=True, clip=[2.5, -1.5, 0.6, -0.4], scale=2.0)
    else:
        state = random_state(agent, rng, scale=2.0)
        for _ in range(step0):  # the transcription's own updates up to step0
            agent.update(tensors(random_batch(rng, o, a, b), torch.float64), draws=random_noise(rng, b, a))
        state = agent.named_state()
    for step in (step0, step0 + 1):
        batch, draws = random_batch(rng, o, a, b), random_noise(rng, b, a, cfg)
        agent.load_state(state, step=step)  # as the example starts: the actor statistics at 0
        stats, priorities = agent.update(tensors(batch, torch.float64), draws=draws)
        rust = rust_update(td7_update, cfg, o, a, step, state, batch, draws)
        state = agent.named_state()
        label = f"{case} update {step + 1}"
        if (step + 1) % agent.cfg["target_update_rate"] == 0:  # the copies and the clip taken
            assert agent.value_clip()[:2] == agent.value_clip()[2:], label
        assert_matches(rust, stats, state, label, STATS)
        assert rust.get("priorities") is not None, f"{label}: no priorities"
        got = np.asarray(rust["priorities"])
        assert got.shape == priorities.shape, label
        np.testing.assert_allclose(got, priorities, rtol=1e-5, atol=1e-6, err_msg=label)
