"""benchmarks/smodice_torch.py, the PyTorch transcription of the SMODICE authors' update
(JasonMa2016/SMODICE `smodice_pytorch.py` `SMODICE.train_step`, `discriminator_pytorch.py`
`Discriminator_SA` of states): its statistics and its discriminator's are the authors' formulas,
written out again in numpy; each optimiser steps along the gradient of the loss it reports (the
value's with its coupled L2, the coefficient's without the policy loss's share), the
discriminator's first layer never; its given noise is the number torch's rsample draws; its
reward is the discriminator's logit, finite where the authors' log-odds overflow; a saved state
resumes Adam where it stopped; and seabo-learn's SMODICE update (the `smodice_update` example of
seabo-learn) equals it, discriminator steps, statistics and every tensor, on small networks."""

import copy
import json
import math
import pathlib
import subprocess

import numpy as np
import pytest
from conftest import built_example, load_benchmark
from _update_compare import assert_matches

torch = pytest.importorskip("torch")

ROOT = pathlib.Path(__file__).resolve().parents[1]
smodice_torch = load_benchmark("smodice_torch")
TorchSMODICE, STATS, DISC_STATS = smodice_torch.TorchSMODICE, smodice_torch.STATS, smodice_torch.DISC_STATS
stats_names, EPS, ATANH_BOUND = smodice_torch.stats_names, smodice_torch.EPS, smodice_torch.ATANH_BOUND

SMALL = {"hidden_size": 16, "disc_hidden_size": 8}


def f32(x):
    """`x` rounded to float32, as float64 (numbers both float32 and float64 code read alike)."""
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def random_state(agent, rng, step=0, moments=False):
    """Random float32-valued tensors loaded into `agent` with `step` updates done; with
    `moments`, random Adam moments (v > 0) of the value, the actor and the coefficient. The
    entries."""
    entries = agent.named_state()
    for e in entries:
        name, shape = e["name"], e["shape"]
        if name.startswith("adam_m."):
            v = 1e-3 * rng.standard_normal(shape) if moments else np.zeros(shape)
        elif name.startswith("adam_v."):
            v = 1e-6 * rng.uniform(0.1, 2.0, shape) if moments else np.zeros(shape)
        elif name == "log_ent_coeff":
            v = rng.uniform(-0.5, 0.5, shape)
        elif name.endswith(".weight"):
            v = rng.standard_normal(shape) / math.sqrt(shape[1])
        else:
            v = rng.uniform(-0.3, 0.3, shape)
        e["values"] = f32(v).reshape(-1).tolist()
    agent.load_state(entries, step=step)
    return entries


def random_batch(rng, o, a, b, n0=None, edge_actions=False):
    """A float32-valued batch of `b` rows (a third terminal) and `n0` initial states (`b`); with
    `edge_actions`, two data actions at 1 and -1 (clamped to ±ATANH_BOUND before the atanh)."""
    batch = {
        "observations": f32(rng.standard_normal((b, o))),
        "actions": f32(rng.uniform(-0.95, 0.95, (b, a))),
        "next_observations": f32(rng.standard_normal((b, o))),
        "not_done": f32(rng.uniform(size=(b, 1)) > 0.33),
        "initial_observations": f32(rng.standard_normal((n0 or b, o))),
    }
    if edge_actions:
        batch["actions"][0, 0], batch["actions"][1, -1] = 1.0, -1.0
    return batch


def random_noise(rng, b, a):
    """rsample's standard normals, float32-valued, within ±2.5 (a sampled action then stays where
    float32's tanh keeps `1 - a^2` to a few digits)."""
    return {"noise": f32(np.clip(rng.standard_normal((b, a)), -2.5, 2.5))}


def random_disc_steps(rng, o, sizes):
    """Discriminator minibatches of `sizes` rows: expert rows about +0.5, data rows about -0.5,
    mixing uniforms."""
    return [
        {
            "expert_observations": f32(rng.standard_normal((n, o)) + 0.5),
            "observations": f32(rng.standard_normal((n, o)) - 0.5),
            "mix": f32(rng.uniform(size=n)),
        }
        for n in sizes
    ]


def tensors(batch, dtype):
    return {k: torch.as_tensor(v, dtype=dtype) for k, v in batch.items()}


def state_dict(agent):
    return {e["name"]: np.asarray(e["values"]).reshape(e["shape"]) for e in agent.named_state()}


# --- the authors' networks and losses in numpy -----------------------------------------------------


def relu_mlp(p, prefix, x):
    h1 = np.maximum(x @ p[f"{prefix}.0.weight"].T + p[f"{prefix}.0.bias"], 0.0)
    h2 = np.maximum(h1 @ p[f"{prefix}.1.weight"].T + p[f"{prefix}.1.bias"], 0.0)
    return h2 @ p[f"{prefix}.2.weight"].T + p[f"{prefix}.2.bias"]


def disc_np(p, x):
    """`Discriminator_SA` (tanh layers) at rows `x`: its [N] logits and their [N, obs] input
    gradients (W0^T diag(1 - h1^2) W1^T diag(1 - h2^2) w2 per row)."""
    h1 = np.tanh(x @ p["disc.0.weight"].T + p["disc.0.bias"])
    h2 = np.tanh(h1 @ p["disc.1.weight"].T + p["disc.1.bias"])
    out = h2 @ p["disc.2.weight"].T + p["disc.2.bias"]
    g2 = (1 - h2**2) * p["disc.2.weight"][0]
    g1 = (1 - h1**2) * (g2 @ p["disc.1.weight"])
    return out[:, 0], g1 @ p["disc.0.weight"]


def softplus(x):
    return np.logaddexp(0.0, x)


def authors_disc(p, expert, data, mix, cfg):
    """One minibatch of `Discriminator_SA.update` in numpy: its loss and unweighted penalty."""
    data = data[: len(expert)]
    e, d = disc_np(p, expert)[0], disc_np(p, data)[0]
    x = mix[:, None] * expert + (1 - mix[:, None]) * data
    gp = np.mean((np.linalg.norm(disc_np(p, x)[1], axis=1) - 1.0) ** 2)
    return {
        "disc_loss": np.mean(softplus(-e)) + np.mean(softplus(d)) + cfg["disc_grad_penalty"] * gp,
        "disc_grad_penalty": gp,
    }


def authors_stats(p, batch, noise, cfg, a):
    """`SMODICE.train_step`'s statistics written out in numpy from `smodice_pytorch.py`,
    `networks_pytorch.py` and `discriminator_pytorch.py` (the reward the log-odds
    `log(sigmoid(d)) - log(1 - sigmoid(d))`, finite at these logits)."""
    s, act, s2, nd = batch["observations"], batch["actions"], batch["next_observations"], batch["not_done"][:, 0]
    gamma = cfg["discount"]
    sig = 1.0 / (1.0 + np.exp(-disc_np(p, s)[0]))
    reward = np.log(sig) - np.log(1 - sig)
    v = lambda x: relu_mlp(p, "value", x)[:, 0]  # noqa: E731
    e = reward + nd * gamma * v(s2) - v(s)
    v0 = (1 - gamma) * v(batch["initial_observations"])
    v1 = np.log(np.mean(np.exp(e))) if cfg["divergence"] == "kl" else np.mean(0.5 * e**2 + e)
    w = np.exp(e) if cfg["divergence"] == "kl" else np.maximum(e + 1, 0.0)
    raw = relu_mlp(p, "actor", s)
    mean = np.clip(raw[:, :a], -cfg["mean_clip"], cfg["mean_clip"])
    log_std = np.clip(raw[:, a:], cfg["log_std_min"], cfg["log_std_max"])
    std = np.exp(log_std)

    def normal(x):
        return -0.5 * ((x - mean) / std) ** 2 - log_std - 0.5 * math.log(2 * math.pi)

    pre = mean + std * noise
    sampled = np.sum(normal(pre) - np.log(1 - np.tanh(pre) ** 2 + EPS), 1)
    x = np.arctanh(np.clip(act, -ATANH_BOUND, ATANH_BOUND))
    data = np.sum(normal(x) - np.log(1 - act**2 + EPS), 1)
    out = {
        "v_loss": np.mean(v0 + v1),
        "v_loss0": np.mean(v0),
        "v_loss1": v1,
        "policy_loss": -np.mean(w * data),
        "negative_entropy_loss": np.mean(sampled),
        "w_e": np.mean(w),
        "reward_mean": np.mean(reward),
    }
    if cfg["entropy_constraint"]:
        lec = p["log_ent_coeff"][0]
        target = -a if cfg["target_entropy"] is None else cfg["target_entropy"]
        out["policy_loss"] += np.exp(lec) * out["negative_entropy_loss"]
        out.update(ent_coeff=np.exp(lec), ent_coeff_loss=np.mean(-lec * (sampled + target)))
    return out


def sharpen_actor(agent):
    """Actor outputs beyond the clips: its mean rows x 12 (beyond ±7.24), its log std rows + 2.2
    and its first log std row - 8 (above 2 and below -5)."""
    with torch.no_grad():
        agent.policy.mean_linear.weight *= 12.0
        agent.policy.log_std_linear.bias += 2.2
        agent.policy.log_std_linear.bias[0] -= 8.0


def sharpen_actor_apart(agent):
    """Actor outputs beyond the clips as float32 can follow them: the first action's mean row x 12
    (beyond ±7.24 in some rows) and its log std + 2.2 (above 2: the std 7.39 there, so that a
    sample of a clipped mean can come back within a few units of 0 with a noise near 1), the
    second's log std - 2.3 (below log_std_min -2 in some rows, its mean as it was). At the
    default -5 the data's log density reaches 1e5 and its gradients lose float32's last digits
    (the float32 transcription's own moments then differ from float64's by 1e-5)."""
    with torch.no_grad():
        agent.policy.mean_linear.weight[0] *= 12.0
        agent.policy.log_std_linear.bias[0] += 2.2
        agent.policy.log_std_linear.bias[1] -= 2.3


# --- the transcription ---------------------------------------------------------------------------


def test_init_is_the_authors():
    """seabo's names and shapes (the actor's two heads one layer of 2A rows, the discriminator's
    state trunk its layer 0); Xavier-uniform weights (|w| <= sqrt(6 / (fan_in + fan_out)), their
    std sqrt(2 / (fan_in + fan_out))) and zero biases for the value and the actor; PyTorch's
    default nn.Linear initialisation (uniform in ±1/sqrt(fan_in)) for the discriminator; the
    coefficient at 0 (ent_coeff 1); zero moments; the same for the same seed; the target entropy
    -action_dim."""
    o, a, h, hd = 11, 3, 256, 32
    agent = TorchSMODICE(o, a, seed=4, hidden_size=h, disc_hidden_size=hd)
    p = state_dict(agent)
    shapes = {k: list(v.shape) for k, v in p.items()}
    want = {"value.0.weight": [h, o], "value.1.weight": [h, h], "value.2.weight": [1, h], "value.2.bias": [1]}
    want.update({"actor.0.weight": [h, o], "actor.2.weight": [2 * a, h], "actor.2.bias": [2 * a]})
    want.update({"log_ent_coeff": [1], "disc.0.weight": [hd, o], "disc.1.weight": [hd, hd], "disc.2.weight": [1, hd]})
    want.update({"disc.2.bias": [1], "adam_m.actor.2.weight": [2 * a, h], "adam_v.log_ent_coeff": [1]})
    assert {k: shapes[k] for k in want} == want
    # 6 value, 6 actor, 6 discriminator tensors and the coefficient; moments of 13 of them
    assert len(p) == 19 + 2 * 13 and not any(k.startswith("adam_") and k[7:].startswith("disc") for k in p)
    assert p["log_ent_coeff"][0] == 0.0 and agent.target_entropy == -3.0
    assert not any(v.any() for k, v in p.items() if k.startswith("adam_"))
    for k, v in p.items():
        if k.startswith(("value.", "actor.")):
            if k.endswith(".bias"):
                assert not v.any(), k
                continue
            rows = v.shape[0] // 2 if k == "actor.2.weight" else v.shape[0]  # each head its own layer
            bound = math.sqrt(6.0 / (v.shape[1] + rows))
            assert np.abs(v).max() <= bound + 1e-7, k
            if v.size > 10_000:
                assert v.std() == pytest.approx(bound / math.sqrt(3), rel=0.05), k
        elif k.startswith("disc."):
            fan_in = p[k.replace(".bias", ".weight")].shape[1]
            assert np.abs(v).max() <= 1 / math.sqrt(fan_in) + 1e-7 and v.any(), k
    same = state_dict(TorchSMODICE(o, a, seed=4, hidden_size=h, disc_hidden_size=hd))
    other = state_dict(TorchSMODICE(o, a, seed=5, hidden_size=h, disc_hidden_size=hd))
    assert all(np.array_equal(same[k], p[k]) for k in p)
    assert not np.array_equal(other["disc.0.weight"], p["disc.0.weight"])
    assert TorchSMODICE(o, a, target_entropy=-1.5).target_entropy == -1.5


def test_given_noise_is_the_rsample_draw():
    """The sampled action is `tanh(rsample())` of the policy's Gaussian: the standard normals of
    torch's own `Normal.rsample` (from the global generator), given as the noise, give its
    pre-tanh actions bit for bit; with draws=None the update draws them from the learner's
    generator, and the same numbers given reproduce that update bit for bit."""
    o, a, b = 5, 2, 9
    agent = TorchSMODICE(o, a, seed=3, **SMALL)
    rng = np.random.default_rng(1)
    random_state(agent, rng)
    batch = tensors(random_batch(rng, o, a, b), torch.float32)
    s = batch["observations"]
    dist = agent.policy.dist(s)
    torch.manual_seed(17)
    drawn = dist.rsample()
    torch.manual_seed(17)
    noise = torch.randn(b, a)
    _, pre, _, _ = agent.policy(s, noise)
    assert torch.equal(pre, drawn)

    twin = copy.deepcopy(agent)
    g = torch.Generator()
    g.set_state(agent.generator.get_state())
    stats = agent.update(batch)
    given = twin.update(batch, draws={"noise": torch.randn(b, a, generator=g)})
    assert given == stats
    for (k, x), y in zip(state_dict(agent).items(), state_dict(twin).values()):
        np.testing.assert_array_equal(x, y, err_msg=k)


CASES = {
    "kl": {},
    "chi": {"divergence": "chi"},
    "no-entropy": {"entropy_constraint": False},
    "other": {"discount": 0.9, "target_entropy": -0.5, "mean_clip": 3.0, "log_std_min": -2.0, "log_std_max": 0.5},
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_stats_are_the_authors_formulas(case):
    """Every statistic of one update equals the authors' expression of it, in numpy: the reward
    the discriminator's log-odds, the value's two terms (KL's log-mean-exp or χ²'s f*), the
    weights, the weighted tanh-Gaussian log density of the data actions (two at ±1) and the
    sampled ones with the clips biting, the entropy term and the coefficient's loss (none of
    either with entropy_constraint off); more initial states than rows."""
    o, a, b = 4, 3, 11
    cfg = {**smodice_torch.DEFAULTS, **SMALL, **CASES[case]}
    rng = np.random.default_rng(sorted(CASES).index(case))
    agent = TorchSMODICE(o, a, dtype=torch.float64, **cfg)
    random_state(agent, rng)
    sharpen_actor(agent)
    p = state_dict(agent)
    batch, draws = random_batch(rng, o, a, b, n0=b + 3, edge_actions=True), random_noise(rng, b, a)
    stats = agent.update(tensors(batch, torch.float64), draws=draws)
    want = authors_stats(p, batch, draws["noise"], cfg, a)
    assert sorted(stats) == sorted(want) == sorted(stats_names(cfg["entropy_constraint"]))
    for k in stats:
        assert stats[k] == pytest.approx(want[k], rel=1e-10, abs=1e-12), k
    raw = relu_mlp(p, "actor", batch["observations"])
    assert (np.abs(raw[:, :a]) > cfg["mean_clip"]).any() and (np.abs(raw[:, :a]) < cfg["mean_clip"]).any()
    assert (raw[:, a:] > cfg["log_std_max"]).any() and (raw[:, a:] < cfg["log_std_min"]).any()
    assert (batch["not_done"] == 0).any() and (batch["not_done"] == 1).any()


def test_reward_is_the_logit_without_overflow():
    """The reward is the discriminator's logit d: the authors' log(sigmoid(d)) - log(1 - sigmoid(d))
    to rounding at moderate logits (float64), while in float32 theirs is inf from about 17 and
    the logit is not."""
    o = 3
    agent = TorchSMODICE(o, 2, dtype=torch.float64, **SMALL)
    x = torch.as_tensor(np.random.default_rng(2).standard_normal((20, o)))
    d = agent.disc(x).detach()
    np.testing.assert_array_equal(agent.reward(x).numpy(), d.numpy())
    s = torch.sigmoid(d)
    np.testing.assert_allclose((s.log() - (1 - s).log()).numpy(), d.numpy(), rtol=1e-9, atol=1e-12)
    with torch.no_grad():
        agent.disc.trunk[2].bias += 30.0
    big = agent.reward(x).to(torch.float32)
    s = torch.sigmoid(big)
    assert torch.isinf(s.log() - (1 - s).log()).all() and torch.isfinite(big).all() and big.min() > 25


def test_disc_step_is_the_authors_formula():
    """A discriminator step's statistics are `Discriminator_SA.update`'s loss (its BCE terms and
    the weighted penalty at the mixed rows, analytic input gradients of the tanh MLP) and the
    unweighted penalty, on the data rows truncated to the expert's; its Adam step (lr 1, eps 1e6
    here: it gives each gradient back) follows central differences of that loss for the trunk's
    layers, and the state trunk (layer 0) stays as it was, over several steps; the learner's
    other tensors do not move."""
    o, n, eps_adam = 3, 7, 1e6
    cfg = {**smodice_torch.DEFAULTS, "disc_hidden_size": 5, "hidden_size": 4, "disc_grad_penalty": 2.5}
    rng = np.random.default_rng(11)
    agent = TorchSMODICE(o, 2, dtype=torch.float64, **cfg)
    random_state(agent, rng)
    steps = random_disc_steps(rng, o, [n, n, 4])
    steps[0]["observations"] = np.concatenate([steps[0]["observations"], f32(rng.standard_normal((5, o)))])
    agent.disc_optimizer.param_groups[0].update(lr=1.0, eps=eps_adam)
    before = state_dict(agent)
    for i, st in enumerate(steps):
        p = state_dict(agent)
        got = agent.disc_step(st["expert_observations"], st["observations"], st["mix"])
        want = authors_disc(p, st["expert_observations"], st["observations"], st["mix"], cfg)
        assert sorted(got) == sorted(DISC_STATS)
        for k in DISC_STATS:
            assert got[k] == pytest.approx(want[k], rel=1e-10), (i, k)
        if i:
            continue
        after, h, checked = state_dict(agent), 1e-6, 0
        for name in ("disc.1.weight", "disc.1.bias", "disc.2.weight", "disc.2.bias"):
            step = (after[name] - p[name]).reshape(-1)
            grad = -step * eps_adam / (1.0 - np.abs(step))
            for j in range(grad.size):
                fd = []
                for sign in (1, -1):
                    q = dict(p)
                    q[name] = p[name].copy().reshape(-1)
                    q[name][j] += sign * h
                    q[name] = q[name].reshape(p[name].shape)
                    fd.append(
                        authors_disc(q, st["expert_observations"], st["observations"], st["mix"], cfg)["disc_loss"]
                    )
                want_g = (fd[0] - fd[1]) / (2 * h)
                assert grad[j] == pytest.approx(want_g, rel=1e-5, abs=1e-8), f"{name}[{j}]"
                checked += abs(want_g) > 1e-3
        assert checked > 20
    after = state_dict(agent)
    for k in before:
        moved = not np.array_equal(after[k], before[k])
        assert moved == (k.startswith("disc.") and not k.startswith("disc.0.")), k
    with pytest.raises(ValueError, match="expert rows"):
        agent.disc_step(steps[1]["expert_observations"], steps[1]["observations"][:3], steps[1]["mix"])


@pytest.mark.parametrize("case", ["kl", "chi", "no-entropy"])
def test_each_step_follows_the_gradient_of_its_loss(case):
    """Adam's first step with ε = 1e6 and rate 1 is -g / (|g| + 1e6), so it gives each gradient
    back; every tensor's equals central differences of the loss that trains it, at the
    start-of-step parameters: the value's v_loss plus v_l2_reg times the parameter (PyTorch's
    coupled weight decay, biases included), the actor's policy_loss (the weights held), the
    coefficient's ent_coeff_loss alone (the authors' zero_grad drops the policy loss's gradient
    into it, which would move it otherwise); the discriminator does not move; with the entropy
    constraint off the coefficient neither."""
    o, a, b, eps_adam, wd = 3, 2, 7, 1e6, 0.05
    cfg = {**SMALL, **CASES[case], "hidden_size": 4, "lr": 1.0, "adam_eps": eps_adam, "v_l2_reg": wd}
    rng = np.random.default_rng(3)
    agent = TorchSMODICE(o, a, dtype=torch.float64, **cfg)
    random_state(agent, rng)
    batch, draws = tensors(random_batch(rng, o, a, b, edge_actions=True), torch.float64), random_noise(rng, b, a)
    before = state_dict(agent)
    stepped = copy.deepcopy(agent)
    stats = stepped.update(batch, draws=draws)
    assert stats == {k: v.item() for k, v in agent.losses(batch, draws).items() if k in stats}
    after = state_dict(stepped)
    h, checked = 1e-6, 0
    for name in before:
        if name.startswith("adam_"):
            continue
        if name.startswith("disc.") or (name == "log_ent_coeff" and case == "no-entropy"):
            np.testing.assert_array_equal(after[name], before[name], err_msg=name)
            continue
        loss = {"value": "v_loss", "actor": "policy_loss", "log_ent_coeff": "ent_coeff_loss"}[name.split(".")[0]]
        step = (after[name] - before[name]).reshape(-1)
        grad = -step * eps_adam / (1.0 - np.abs(step))
        parts = agent._layout()[name]
        flat = [(q, j) for q in parts for j in range(q.numel())]
        for i, (q, j) in enumerate(flat):
            x0 = q.view(-1)[j].item()
            fd = []
            for sign in (1, -1):
                with torch.no_grad():
                    q.view(-1)[j] = x0 + sign * h
                fd.append(agent.losses(batch, draws)[loss].item())
            with torch.no_grad():
                q.view(-1)[j] = x0
            want = (fd[0] - fd[1]) / (2 * h) + (wd * x0 if name.startswith("value.") else 0.0)
            assert grad[i] == pytest.approx(want, rel=1e-5, abs=1e-7), f"{name}[{i}]"
            checked += abs(want) > 1e-3
        if name == "log_ent_coeff":  # the policy loss's share, dropped, is not small
            out = agent.losses(batch, draws)
            (dpol,) = torch.autograd.grad(out["policy_loss"], agent.log_ent_coeff)
            assert abs(dpol.item()) > 1e-2 * max(1.0, abs(grad[0]))
    assert checked > 40, "the gradients checked are mostly zeros"


def test_entropy_constraint_off():
    """Without the entropy constraint the policy's loss is the weighted log density alone (the
    constrained one less ent_coeff times negative_entropy_loss), the value's statistics and step
    are those with the constraint, the actor's step differs, the coefficient and its moments stay;
    the statistics leave out ent_coeff and ent_coeff_loss."""
    o, a, b = 4, 2, 8
    rng = np.random.default_rng(21)
    off = TorchSMODICE(o, a, dtype=torch.float64, entropy_constraint=False, **SMALL)
    on = TorchSMODICE(o, a, dtype=torch.float64, **SMALL)
    entries = random_state(off, rng)
    on.load_state(entries)
    batch, draws = tensors(random_batch(rng, o, a, b), torch.float64), random_noise(rng, b, a)
    s_off, s_on = off.update(batch, draws=draws), on.update(batch, draws=draws)
    assert set(s_on) - set(s_off) == set(smodice_torch.ENTROPY_STATS)
    entropy_term = s_on["ent_coeff"] * s_on["negative_entropy_loss"]
    assert s_on["policy_loss"] == pytest.approx(s_off["policy_loss"] + entropy_term)
    for k in ("v_loss", "v_loss0", "v_loss1", "negative_entropy_loss", "w_e", "reward_mean"):
        assert s_on[k] == s_off[k], k
    x, y = state_dict(off), state_dict(on)
    for k in x:
        same = k.startswith(("value.", "adam_m.value.", "adam_v.value.", "disc."))
        assert np.array_equal(x[k], y[k]) == same, k
    assert x["log_ent_coeff"][0] == entries[[e["name"] for e in entries].index("log_ent_coeff")]["values"][0]
    assert not x["adam_m.log_ent_coeff"].any()


def test_load_state_resumes_adam():
    """A learner loaded from another's state after two updates, with step 2, takes the same third
    update (moments and bias correction), as the Rust example's `step` reads; non-zero moments at
    step 0, a missing or unknown tensor and discriminator moments are refused; the
    discriminator's Adam starts afresh at each load."""
    o, a, b = 4, 2, 6
    rng = np.random.default_rng(9)
    agent = TorchSMODICE(o, a, dtype=torch.float64, **SMALL)
    random_state(agent, rng)
    updates = [(tensors(random_batch(rng, o, a, b), torch.float64), random_noise(rng, b, a)) for _ in range(3)]
    st = random_disc_steps(rng, o, [5])[0]
    agent.disc_step(st["expert_observations"], st["observations"], st["mix"])
    for u in updates[:2]:
        agent.update(*u)
    saved = agent.named_state()
    resumed = TorchSMODICE(o, a, dtype=torch.float64, seed=11, **SMALL)
    with pytest.raises(ValueError, match="step 0"):
        resumed.load_state(saved)
    with pytest.raises(ValueError, match="missing"):
        resumed.load_state([e for e in saved if e["name"] != "disc.1.bias"], step=2)
    for bad in ("adam_m.disc.1.bias", "critic.0.weight"):
        with pytest.raises(ValueError, match="unknown tensor"):
            resumed.load_state([*saved, {"name": bad, "shape": [1], "values": [0.0]}], step=2)
    resumed.load_state(saved, step=2)
    assert agent.update(*updates[2]) == resumed.update(*updates[2])
    for (k, x), y in zip(state_dict(agent).items(), state_dict(resumed).values()):
        np.testing.assert_array_equal(x, y, err_msg=k)
    # the discriminator: its Adam at step 1 after one step from a load, whatever came before
    agent.load_state(saved, step=2)
    resumed.load_state(saved, step=2)
    resumed.disc_step(st["expert_observations"], st["observations"], st["mix"])
    agent.disc_step(st["expert_observations"], st["observations"], st["mix"])
    assert [s["step"].item() for s in agent.disc_optimizer.state.values()] == [1.0] * 4
    for (k, x), y in zip(state_dict(agent).items(), state_dict(resumed).values()):
        np.testing.assert_array_equal(x, y, err_msg=k)


# --- seabo-learn's update against the transcription ------------------------------------------------


@pytest.fixture(scope="session")
def smodice_update():
    """seabo-learn's `smodice_update` example, built: discriminator steps and an update of a JSON
    document. Skips when the example is missing or does not build."""
    return built_example("smodice_update")


def rust_run(exe, cfg, o, a, step, state, disc_steps=(), batch=None, draws=None):
    """The example's output after `disc_steps` (from fresh discriminator moments) and, with a
    batch, one update of `state` (`step` updates done)."""
    doc = {"config": cfg, "obs_dim": o, "action_dim": a, "step": step, "state": state}
    if disc_steps:
        doc["disc_steps"] = [{k: np.asarray(v).reshape(-1).tolist() for k, v in st.items()} for st in disc_steps]
    if batch is not None:
        doc["batch"] = {k: np.asarray(v).reshape(-1).tolist() for k, v in batch.items()}
        doc["draws"] = {k: np.asarray(v).reshape(-1).tolist() for k, v in draws.items()}
    out = subprocess.run([str(exe)], input=json.dumps(doc), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, f"smodice_update failed: {out.stderr}"
    return json.loads(out.stdout.strip().splitlines()[-1])


def tame_noise(agent, batch, noise, rng):
    """`noise` with the elements whose pre-tanh sample `mean + std * noise` falls outside
    [-3.5, 3.5] given new ones that bring it inside (float32's tanh keeps `1 - a^2` to a few
    digits there; far beyond it float32 and float64 differ by whole percents in `log(1 - a^2 +
    1e-6)`, as they would in the authors' float32 code); and which means are clipped. Keep the
    std of a clipped mean large: a large noise makes the two halves of the log density's
    gradient through `rsample` (explicit and through the sample) cancel to float32's noise."""
    with torch.no_grad():
        dist = agent.policy.dist(torch.as_tensor(batch["observations"], dtype=agent.dtype))
    mean, std = dist.loc.numpy(), dist.scale.numpy()
    far = np.abs(mean + std * noise) > 3.5
    noise = noise.copy()
    noise[far] = f32((rng.uniform(-3.0, 3.0, far.sum()) - mean[far]) / std[far])
    assert np.abs(noise).max() < 5.0, "a large noise: float32 cancels the log density's gradient"
    return noise, np.abs(mean) >= agent.cfg["mean_clip"]


RESUMED = {"discount": 0.95, "target_entropy": -1.0, "adam_beta1": 0.8, "adam_beta2": 0.99}
# name -> (config, the learner's step before the first update, Adam moments of its own, the
# discriminator minibatch sizes, updates, the actor's outputs beyond the clips)
RUST_CASES = {
    "disc-only": ({}, 0, False, [6, 6, 4], 0, False),
    "disc-then-two-updates": ({}, 0, False, [6, 3], 2, False),
    "chi": ({"divergence": "chi"}, 0, False, [5], 2, False),
    "no-entropy": ({"entropy_constraint": False, "v_l2_reg": 1e-2}, 0, False, [], 2, False),
    "clips": ({"lr": 1e-3, "log_std_min": -2.0}, 0, False, [4], 2, True),
    "resumed": (RESUMED, 7, True, [5], 2, False),
}


@pytest.mark.parametrize("case", sorted(RUST_CASES))
def test_seabo_smodice_update_equals_torch(smodice_update, case):
    """seabo-learn's float32 discriminator steps and updates against the float64 transcription
    from the same state and step: every discriminator statistic, every update statistic and
    every tensor within 1e-5; the state passed through JSON between the calls; a third of the
    rows terminal, two data actions at ±1; a smaller last discriminator minibatch."""
    extra, step0, moments, disc_sizes, n_updates, clips = RUST_CASES[case]
    o, a, b = 5, 2, 9
    cfg = {**SMALL, **extra, "batch_size": b}
    rng = np.random.default_rng(200 + sorted(RUST_CASES).index(case))
    agent = TorchSMODICE(o, a, dtype=torch.float64, **cfg)
    state = random_state(agent, rng, step=step0, moments=moments)
    if clips:
        sharpen_actor_apart(agent)
        state = agent.named_state()
        state = [{**e, "values": f32(e["values"]).tolist()} for e in state]
    disc_steps = random_disc_steps(rng, o, disc_sizes)
    names = stats_names(agent.cfg["entropy_constraint"])
    for u in range(max(n_updates, 1)):
        step = step0 + u
        agent.load_state(state, step=step)  # as the example starts
        steps_now = disc_steps if u == 0 else []
        disc_stats = [agent.disc_step(s["expert_observations"], s["observations"], s["mix"]) for s in steps_now]
        batch = draws = None
        stats = {}
        if n_updates:
            batch = random_batch(rng, o, a, b, edge_actions=True)
            draws = random_noise(rng, b, a)
            draws["noise"], hit = tame_noise(agent, batch, draws["noise"], rng)
            assert hit.any() == clips and not hit.all(), f"means beyond the clip: {hit.sum()}"
            stats = agent.update(tensors(batch, torch.float64), draws=draws)
        rust = rust_run(smodice_update, cfg, o, a, step, state, steps_now, batch, draws)
        state = agent.named_state()
        label = f"{case} call {u + 1} (step {step})"
        got = rust.get("disc_stats") or []
        assert len(got) == len(disc_stats), f"{label}: {len(got)} discriminator steps, torch {len(disc_stats)}"
        for i, (g, w) in enumerate(zip(got, disc_stats)):
            for k in DISC_STATS:
                assert k in g, f"{label}: no {k} in discriminator step {i}"
                assert abs(g[k] - w[k]) <= 1e-5 * max(1.0, abs(w[k])), f"{label} disc step {i} {k}: {g[k]} vs {w[k]}"
        if n_updates and not agent.cfg["entropy_constraint"]:
            absent = set(smodice_torch.ENTROPY_STATS) & set(rust["stats"] or {})
            assert not absent, f"{label}: reports {sorted(absent)} without the entropy constraint"
        assert_matches(rust, stats, state, label, names if n_updates else ())
