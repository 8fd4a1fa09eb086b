"""benchmarks/dt_torch.py, the PyTorch transcription of the Decision Transformer authors' gym code
(kzl/decision-transformer): get_batch's windows are experiment.py's (left padding with its values,
states normalised after padding, returns-to-go the undiscounted sums from each step over scale,
capped timesteps, the mask) and its draws follow the trajectories' lengths; the transformer equals
a numpy forward pass written from the formulas (float64, 1e-10), is causal over the (R, s, a)
tokens and blind to the padding; an update's loss is the masked MSE, its rate the warmup's, its
AdamW decay decoupled and its gradient clipped at 0.25; with dropout 0 (as the comparison tests
run it) two equal models take equal updates; act pads a short history as get_action does and
evaluate keeps evaluate_episode_rtg's returns-to-go."""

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
dt_torch = load_benchmark("dt_torch")
TorchDT, get_batch = dt_torch.TorchDT, dt_torch.get_batch

S, A, K = 3, 2, 5
SMALL = {"embed_dim": 16, "n_layer": 2, "n_head": 2, "context_len": K, "max_ep_len": 40}
NO_DROPOUT = {"dropout": 0.0, "embd_dropout": 0.0}


def trajectories(rng, lens):
    """Random trajectories of the given lengths (observations, actions in (-1, 1), rewards,
    terminals: the last step of each terminal)."""
    out = []
    for n in lens:
        terminals = np.zeros(n)
        terminals[-1] = 1.0
        out.append(
            {
                "observations": rng.standard_normal((n, S)) * 2.0 + 1.0,
                "actions": rng.uniform(-0.9, 0.9, (n, A)),
                "rewards": rng.standard_normal(n) + 1.0,
                "terminals": terminals,
            }
        )
    return out


def state_dict(model):
    return {e["name"]: np.asarray(e["values"]).reshape(e["shape"]) for e in model.named_state()}


def random_params(model, rng, scale=1.0):
    """Random parameters loaded into `model` (weights ~ N(0, scale^2 / fan_in), biases and the
    LayerNorms' affine parts random too); the entries."""
    entries = [e for e in model.named_state() if not e["name"].startswith("adam_")]
    for e in entries:
        name, shape = e["name"], e["shape"]
        if name == "embed_timestep.weight":
            v = rng.standard_normal(shape)
        elif "ln" in name.split(".")[-2]:
            v = (1.0 if name.endswith("weight") else 0.0) + 0.2 * rng.standard_normal(shape)
        elif name.endswith(".weight"):
            v = scale * rng.standard_normal(shape) / math.sqrt(shape[1])
        else:
            v = rng.uniform(-0.3, 0.3, shape)
        e["values"] = v.reshape(-1).tolist()
    model.load_state(entries)
    return entries


def model64(rng=None, seed=0, **cfg):
    model = TorchDT(S, A, dtype=torch.float64, seed=seed, **{**SMALL, **NO_DROPOUT, **cfg})
    if rng is not None:
        random_params(model, rng)
    return model


def tensors(batch, dtype=torch.float64):
    """A get_batch batch's forward inputs (rtg [B, K, 1] without its last entry)."""
    return (
        torch.as_tensor(batch["states"], dtype=dtype),
        torch.as_tensor(batch["actions"], dtype=dtype),
        torch.as_tensor(batch["returns_to_go"][:, :-1], dtype=dtype),
        torch.as_tensor(batch["timesteps"]).long(),
        torch.as_tensor(batch["mask"], dtype=dtype),
    )


def a_batch(rng, b=6, lens=(9, 3, 14), starts=None):
    trajs = trajectories(rng, lens)
    if starts is None:
        return trajs, get_batch(trajs, b, K, rng)
    return trajs, get_batch(
        trajs, len(starts), K, draws={"trajectory": [i for i, _ in starts], "start": [s for _, s in starts]}
    )


# --- the authors' forward pass in numpy ------------------------------------------------------------


def np_ln(x, w, b, eps=1e-5):
    mu = x.mean(-1, keepdims=True)
    var = ((x - mu) ** 2).mean(-1, keepdims=True)
    return (x - mu) / np.sqrt(var + eps) * w + b


def np_hidden(p, cfg, s, a, rtg, ts, mask):
    """The last hidden states [B, 3T, E] of the authors' DecisionTransformer + GPT2: tokens R_t,
    s_t, a_t (each plus the timestep's embedding) at 3t, 3t+1, 3t+2, embed_ln, blocks, ln_f."""
    b, t = s.shape[:2]
    e, h = cfg["embed_dim"], cfg["n_head"]
    d, n = e // h, 3 * t
    x = np.zeros((b, n, e))
    for j in range(t):
        time = p["embed_timestep.weight"][ts[:, j]]
        x[:, 3 * j] = rtg[:, j, :] @ p["embed_return.weight"].T + p["embed_return.bias"] + time
        x[:, 3 * j + 1] = s[:, j] @ p["embed_state.weight"].T + p["embed_state.bias"] + time
        x[:, 3 * j + 2] = a[:, j] @ p["embed_action.weight"].T + p["embed_action.bias"] + time
    x = np_ln(x, p["embed_ln.weight"], p["embed_ln.bias"])
    key_pad = (1.0 - np.repeat(mask, 3, axis=1))[:, None, :] * -10000.0  # [B, 1, N]
    future = np.arange(n)[None, :] > np.arange(n)[:, None]  # [query, key]
    for i in range(cfg["n_layer"]):
        q = f"blocks.{i}."
        y = np_ln(x, p[q + "ln_1.weight"], p[q + "ln_1.bias"])
        qkv = y @ p[q + "attn.c_attn.weight"].T + p[q + "attn.c_attn.bias"]
        att = np.zeros_like(x)
        for k in range(h):
            qh, kh, vh = (qkv[..., m * e + k * d : m * e + (k + 1) * d] for m in range(3))
            scores = qh @ kh.transpose(0, 2, 1) / math.sqrt(d)
            scores = np.where(future[None], -1e4, scores) + key_pad
            w = np.exp(scores - scores.max(-1, keepdims=True))
            att[..., k * d : (k + 1) * d] = (w / w.sum(-1, keepdims=True)) @ vh
        x = x + att @ p[q + "attn.c_proj.weight"].T + p[q + "attn.c_proj.bias"]
        y = np_ln(x, p[q + "ln_2.weight"], p[q + "ln_2.bias"])
        y = np.maximum(y @ p[q + "mlp.c_fc.weight"].T + p[q + "mlp.c_fc.bias"], 0.0)
        x = x + y @ p[q + "mlp.c_proj.weight"].T + p[q + "mlp.c_proj.bias"]
    return np_ln(x, p["ln_f.weight"], p["ln_f.bias"])


def np_actions(p, cfg, s, a, rtg, ts, mask):
    x = np_hidden(p, cfg, s, a, rtg, ts, mask)
    return np.tanh(x[:, 1::3] @ p["predict_action.weight"].T + p["predict_action.bias"])


def np_loss(p, cfg, batch):
    """The authors' masked MSE of a batch at the parameters `p`."""
    pred = np_actions(
        p, cfg, batch["states"], batch["actions"], batch["returns_to_go"][:, :-1], batch["timesteps"], batch["mask"]
    )
    real = batch["mask"] > 0
    return np.mean((pred[real] - batch["actions"][real]) ** 2)


# --- get_batch -------------------------------------------------------------------------------------


def test_defaults_are_the_authors_hopper_settings():
    """DEFAULTS: experiment.py's argparse defaults and hopper branch, GPT2Config's own defaults
    where the authors set nothing (embedding dropout, LayerNorm epsilon, init std)."""
    d = dt_torch.DEFAULTS
    assert (d["context_len"], d["batch_size"], d["embed_dim"], d["n_layer"], d["n_head"]) == (20, 64, 128, 3, 1)
    assert (d["activation"], d["dropout"], d["embd_dropout"]) == ("relu", 0.1, 0.1)
    assert (d["learning_rate"], d["weight_decay"], d["warmup_steps"], d["grad_clip"]) == (1e-4, 1e-4, 10000, 0.25)
    assert (d["max_ep_len"], d["scale"], tuple(d["target_returns"])) == (1000, 1000.0, (3600.0, 1800.0))
    assert (d["state_std_eps"], d["action_pad"], d["pct_traj"]) == (1e-6, -10.0, 1.0)
    assert (d["layer_norm_eps"], d["init_std"]) == (1e-5, 0.02)


def test_get_batch_windows_padding_and_returns_to_go():
    """Given draws: each row is the window [si, si + K) of its trajectory, cut at its end and
    left-padded to K: states 0 then normalised with the rest ((0 - mean) / std), actions -10,
    rewards 0, dones 2, rtg 0, timesteps 0, mask 0; the rtg at a real step si + j is the sum of
    the rewards from si + j to the end over scale, the (K+1)-th the sum from si + K (0 past the
    end); timesteps si + j capped at max_ep_len - 1."""
    rng = np.random.default_rng(0)
    trajs = trajectories(rng, (9, 3, 14))
    starts = [(0, 0), (0, 4), (0, 6), (1, 0), (1, 2), (2, 10), (2, 13), (2, 3)]
    mean, std = dt_torch.state_stats(trajs)
    allobs = np.concatenate([t["observations"] for t in trajs])
    np.testing.assert_allclose(mean, allobs.mean(0), rtol=1e-14)
    np.testing.assert_allclose(std, allobs.std(0) + 1e-6, rtol=1e-14)
    draws = {"trajectory": [i for i, _ in starts], "start": [s for _, s in starts]}
    scale, max_ep_len = 10.0, 12
    batch = get_batch(trajs, len(starts), K, draws=draws, scale=scale, max_ep_len=max_ep_len)
    b = len(starts)
    shapes = {k: v.shape for k, v in batch.items()}
    assert shapes == {
        "states": (b, K, S),
        "actions": (b, K, A),
        "rewards": (b, K, 1),
        "dones": (b, K),
        "returns_to_go": (b, K + 1, 1),
        "timesteps": (b, K),
        "mask": (b, K),
        "trajectory": (b,),
        "start": (b,),
    }
    pads = []
    for row, (i, si) in enumerate(starts):
        tr = trajs[i]
        n = len(tr["rewards"])
        tlen = min(K, n - si)
        pad = K - tlen
        pads.append(pad)
        real = slice(pad, K)
        np.testing.assert_array_equal(batch["mask"][row], [0.0] * pad + [1.0] * tlen)
        np.testing.assert_allclose(batch["states"][row, :pad], np.broadcast_to(-mean / std, (pad, S)), rtol=1e-14)
        np.testing.assert_allclose(
            batch["states"][row, real], (tr["observations"][si : si + tlen] - mean) / std, rtol=1e-13
        )
        np.testing.assert_array_equal(batch["actions"][row, :pad], -10.0)
        np.testing.assert_array_equal(batch["actions"][row, real], tr["actions"][si : si + tlen])
        np.testing.assert_array_equal(batch["rewards"][row, :pad, 0], 0.0)
        np.testing.assert_array_equal(batch["rewards"][row, real, 0], tr["rewards"][si : si + tlen])
        np.testing.assert_array_equal(batch["dones"][row, :pad], 2.0)
        np.testing.assert_array_equal(batch["dones"][row, real], tr["terminals"][si : si + tlen])
        to_go = np.cumsum(tr["rewards"][::-1])[::-1]  # sum from each step to the end
        want = [0.0] * pad + [to_go[si + j] / scale for j in range(tlen)]
        want.append(to_go[si + K] / scale if si + K < n else 0.0)
        np.testing.assert_allclose(batch["returns_to_go"][row, :, 0], want, rtol=1e-12, atol=1e-15)
        want_ts = [0] * pad + [min(si + j, max_ep_len - 1) for j in range(tlen)]
        np.testing.assert_array_equal(batch["timesteps"][row], want_ts)
    assert pads == [0, 0, 2, 2, 4, 1, 4, 0]
    assert batch["timesteps"][5].tolist() == [0, 10, 11, 11, 11]  # capped at max_ep_len - 1
    assert batch["timesteps"].dtype == np.int64
    # the draws come back with the batch, and given again give it again
    again = get_batch(
        trajs,
        b,
        K,
        draws={"trajectory": batch["trajectory"], "start": batch["start"]},
        scale=scale,
        max_ep_len=max_ep_len,
    )
    for k in batch:
        np.testing.assert_array_equal(again[k], batch[k], err_msg=k)
    with pytest.raises(ValueError, match="out of range"):
        get_batch(trajs, 1, K, draws={"trajectory": [1], "start": [3]})


def test_get_batch_draws_follow_lengths():
    """The trajectories are drawn with probability proportional to their lengths (30 and 10:
    3/4 and 1/4 over 2000 draws, within 0.05 — five standard deviations), the starts uniform over
    each one's steps; the same seed draws the same batch; with pct_traj < 1 only the
    highest-return trajectories whose lengths fit are drawn, lowest return first."""
    rng = np.random.default_rng(1)
    trajs = trajectories(rng, (30, 10))
    batch = get_batch(trajs, 2000, K, np.random.default_rng(2))
    share = np.mean(batch["trajectory"] == 0)
    assert abs(share - 0.75) < 0.05, share
    for i, n in ((0, 30), (1, 10)):
        starts = batch["start"][batch["trajectory"] == i]
        assert starts.min() == 0 and starts.max() == n - 1
        assert abs(starts.mean() - (n - 1) / 2) < 0.1 * n
    same = get_batch(trajs, 2000, K, np.random.default_rng(2))
    for k in batch:
        np.testing.assert_array_equal(same[k], batch[k], err_msg=k)

    trajs = trajectories(rng, (10, 20, 30))
    for t, ret in zip(trajs, (3.0, 1.0, 2.0)):
        t["rewards"] = np.full(len(t["rewards"]), ret / len(t["rewards"]))
    inds, p = dt_torch.sampling(trajs, pct_traj=0.7)  # 42 timesteps: the best (10), then 30
    assert inds.tolist() == [2, 0]
    np.testing.assert_allclose(p, [0.75, 0.25])
    inds, p = dt_torch.sampling(trajs, pct_traj=0.1)  # at least the best one
    assert inds.tolist() == [0] and p.tolist() == [1.0]
    inds, p = dt_torch.sampling(trajs)
    assert sorted(inds.tolist()) == [0, 1, 2]
    np.testing.assert_allclose(p, [20 / 60, 30 / 60, 10 / 60])  # lowest return first
    drawn = get_batch(trajs, 500, K, np.random.default_rng(3), pct_traj=0.7)["trajectory"]
    assert set(drawn.tolist()) == {0, 2}


# --- the transformer -------------------------------------------------------------------------------


def test_init_and_names():
    """named_state's names and [out, in] shapes; GPT2's init on the blocks and ln_f (normal std
    0.02, c_proj unscaled, zero biases, LayerNorms 1 and 0), PyTorch's on the DT's own layers
    (embed_timestep normal(0, 1), Linear uniform(+-1/sqrt(fan_in))); the same for the same seed,
    the global RNG untouched; zero moments."""
    cfg = {**SMALL, "n_layer": 2, "max_ep_len": 400}
    e = cfg["embed_dim"]
    state = torch.random.get_rng_state()
    model = TorchDT(S, A, seed=3, **cfg)
    assert torch.equal(torch.random.get_rng_state(), state)
    p = state_dict(model)
    want = [("embed_timestep.weight", [400, e]), ("embed_return.weight", [e, 1]), ("embed_return.bias", [e])]
    want += [("embed_state.weight", [e, S]), ("embed_state.bias", [e]), ("embed_action.weight", [e, A])]
    want += [("embed_action.bias", [e]), ("embed_ln.weight", [e]), ("embed_ln.bias", [e])]
    for i in range(2):
        q = f"blocks.{i}."
        want += [(q + "ln_1.weight", [e]), (q + "ln_1.bias", [e])]
        want += [(q + "attn.c_attn.weight", [3 * e, e]), (q + "attn.c_attn.bias", [3 * e])]
        want += [(q + "attn.c_proj.weight", [e, e]), (q + "attn.c_proj.bias", [e])]
        want += [(q + "ln_2.weight", [e]), (q + "ln_2.bias", [e])]
        want += [(q + "mlp.c_fc.weight", [4 * e, e]), (q + "mlp.c_fc.bias", [4 * e])]
        want += [(q + "mlp.c_proj.weight", [e, 4 * e]), (q + "mlp.c_proj.bias", [e])]
    want += [("ln_f.weight", [e]), ("ln_f.bias", [e]), ("predict_action.weight", [A, e]), ("predict_action.bias", [A])]
    names = [(k, list(v.shape)) for k, v in p.items()]
    assert names == want + [("adam_m." + k, s) for k, s in want] + [("adam_v." + k, s) for k, s in want]
    assert not any(v.any() for k, v in p.items() if k.startswith("adam_"))
    for k, v in p.items():
        if k.startswith(("blocks.", "ln_f.")):
            if ".ln_" in k or k.startswith("ln_f"):
                assert np.all(v == (1.0 if k.endswith("weight") else 0.0)), k
            elif k.endswith(".bias"):
                assert not v.any(), k
            else:
                assert 0.017 < v.std() < 0.023 and abs(v.mean()) < 0.005, (k, v.std())
    assert 0.95 < p["embed_timestep.weight"].std() < 1.05
    assert np.all(p["embed_ln.weight"] == 1.0) and not p["embed_ln.bias"].any()
    for k in ("embed_return", "embed_state", "embed_action", "predict_action"):
        bound = 1 / math.sqrt(p[k + ".weight"].shape[1])
        for part in ("weight", "bias"):
            v = np.abs(p[f"{k}.{part}"])
            assert v.max() <= bound + 1e-7 and v.max() > 0.5 * bound, (k, part)
    same, other = state_dict(TorchDT(S, A, seed=3, **cfg)), state_dict(TorchDT(S, A, seed=4, **cfg))
    assert all(np.array_equal(same[k], p[k]) for k in p)
    assert not np.array_equal(other["blocks.0.attn.c_attn.weight"], p["blocks.0.attn.c_attn.weight"])


@pytest.mark.parametrize("n_head", [1, 2])
def test_forward_equals_numpy(n_head):
    """TorchDT's hidden states and actions equal the numpy forward pass (float64, 1e-10) on
    random parameters, with padded rows (the padded queries too)."""
    rng = np.random.default_rng(10 + n_head)
    model = model64(rng, n_head=n_head)
    p = state_dict(model)
    _, batch = a_batch(rng, starts=[(0, 0), (0, 7), (1, 0), (2, 12), (2, 4)])
    assert (batch["mask"] == 0).any()
    x = tensors(batch)
    with torch.no_grad():
        hidden = model.hidden_states(*x).numpy()
        acts = model(*x).numpy()
    args = (batch["states"], batch["actions"], batch["returns_to_go"][:, :-1], batch["timesteps"], batch["mask"])
    want = np_hidden(p, model.cfg, *args)
    assert np.abs(want).max() > 0.5
    np.testing.assert_allclose(hidden, want, rtol=0, atol=1e-10)
    np.testing.assert_allclose(acts, np_actions(p, model.cfg, *args), rtol=0, atol=1e-10)


def test_token_order_is_return_state_action():
    """With no block the hidden state of token 3t is ln_f(embed_ln(embed_return(R_t) + time_t)),
    of 3t + 1 the state's, of 3t + 2 the action's; the actions are read at the state tokens."""
    rng = np.random.default_rng(4)
    model = model64(rng, n_layer=0)
    p = state_dict(model)
    _, batch = a_batch(rng, b=3)
    s, a, r, ts, mask = tensors(batch)
    with torch.no_grad():
        hidden = model.hidden_states(s, a, r, ts, mask).numpy()
        acts = model(s, a, r, ts, mask).numpy()

    def token(kind, v):
        return (
            v @ p[f"embed_{kind}.weight"].T + p[f"embed_{kind}.bias"] + p["embed_timestep.weight"][batch["timesteps"]]
        )

    def ln2(v):
        return np_ln(np_ln(v, p["embed_ln.weight"], p["embed_ln.bias"]), p["ln_f.weight"], p["ln_f.bias"])

    for offset, kind, v in (
        (0, "return", batch["returns_to_go"][:, :-1]),
        (1, "state", batch["states"]),
        (2, "action", batch["actions"]),
    ):
        np.testing.assert_allclose(hidden[:, offset::3], ln2(token(kind, v)), atol=1e-12, err_msg=kind)
    want = np.tanh(hidden[:, 1::3] @ p["predict_action.weight"].T + p["predict_action.bias"])
    np.testing.assert_allclose(acts, want, atol=1e-14)


def test_causal_over_tokens():
    """Changing R_j, s_j or a_j (or the timestep of step j: all three of its tokens) leaves every
    earlier token's hidden state exactly as it was and moves the token itself."""
    rng = np.random.default_rng(5)
    model = model64(rng)
    _, batch = a_batch(rng, b=2, starts=[(2, 0), (0, 1)])
    x = [t.clone() for t in tensors(batch)]
    with torch.no_grad():
        base = model.hidden_states(*x)
        for j in range(K):
            for which, first in ((2, 3 * j), (0, 3 * j + 1), (1, 3 * j + 2), (3, 3 * j)):
                y = [t.clone() for t in x]
                if which == 3:
                    y[3][:, j] = (y[3][:, j] + 7) % model.cfg["max_ep_len"]
                else:
                    y[which][:, j] += 0.7
                got = model.hidden_states(*y)
                assert torch.equal(got[:, :first], base[:, :first]), (j, which)
                assert (got[:, first] - base[:, first]).abs().min() > 0, (j, which)


def test_padding_is_invisible():
    """Whatever the padded steps hold (states, actions, rtg, timesteps under mask 0), the real
    tokens' hidden states are the same, and equal those of the real steps alone without padding
    (no position embeddings: the masked keys' weights underflow to 0)."""
    rng = np.random.default_rng(6)
    model = model64(rng)
    _, batch = a_batch(rng, starts=[(1, 0), (0, 7), (2, 11)])
    pads = (batch["mask"] == 0).sum(1)
    assert pads.tolist() == [2, 3, 2]
    x = tensors(batch)
    with torch.no_grad():
        base = model.hidden_states(*x)
        y = [t.clone() for t in x]
        for row, pad in enumerate(pads):
            y[0][row, :pad] = torch.as_tensor(rng.standard_normal((pad, S)) * 5)
            y[1][row, :pad] = 3.0
            y[2][row, :pad] = -4.0
            y[3][row, :pad] = 17
        got = model.hidden_states(*y)
        for row, pad in enumerate(pads):
            assert torch.equal(got[row, 3 * pad :], base[row, 3 * pad :])
            alone = model.hidden_states(*(t[row : row + 1, pad:] for t in x[:4]))
            torch.testing.assert_close(alone[0], base[row, 3 * pad :], rtol=0, atol=1e-12)
            # the padded queries do attend (to the real tokens after them): their states move
            assert not torch.equal(got[row, : 3 * pad], base[row, : 3 * pad])


# --- update ----------------------------------------------------------------------------------------


def test_loss_is_masked_mse_and_warmup():
    """action_loss (and action_error, the authors' diagnostic of the same predictions) is the MSE
    over the real steps only (the padding's -10 actions left out), at the parameters before the
    step; the rate is learning_rate * min((n + 1) / warmup_steps, 1) at update n: lr / warmup at
    the first update, 2 lr / warmup at the second, lr from update warmup - 1 on."""
    rng = np.random.default_rng(7)
    cfg = {"warmup_steps": 4, "learning_rate": 3e-3}
    model = model64(rng, **cfg)
    _, batch = a_batch(rng, starts=[(1, 0), (0, 7), (2, 3), (2, 13)])
    p = state_dict(model)
    stats = model.update(batch)
    assert set(stats) == set(dt_torch.STATS)
    want = np_loss(p, model.cfg, batch)
    assert stats["action_loss"] == pytest.approx(want, rel=1e-12)
    assert stats["action_error"] == stats["action_loss"]
    args = (batch["states"], batch["actions"], batch["returns_to_go"][:, :-1], batch["timesteps"], batch["mask"])
    everything = np.mean((np_actions(p, model.cfg, *args) - batch["actions"]) ** 2)
    assert everything > 10 * want, "the padded steps would weigh"
    rates = [model.update(batch)["learning_rate"] for _ in range(4)]
    assert [stats["learning_rate"], *rates] == pytest.approx([3e-3 / 4, 3e-3 / 2, 3e-3 * 3 / 4, 3e-3, 3e-3], rel=1e-15)
    assert model.learning_rate(0) == 3e-3 / 4 and model.learning_rate(1) == 3e-3 / 2
    assert model.learning_rate(4) == 3e-3 and model.learning_rate(10**6) == 3e-3
    d = dt_torch.DEFAULTS
    twin = TorchDT(S, A, **SMALL)
    assert twin.learning_rate(0) == d["learning_rate"] / d["warmup_steps"] == pytest.approx(1e-8)


def reference_gradient(model, batch):
    """The gradient of the masked MSE at `model`'s parameters, by torch autograd on a copy, and its
    global norm."""
    twin = copy.deepcopy(model)
    x = tensors(batch)
    pred = twin(*x)
    real = x[4] > 0
    loss = torch.mean((pred[real] - x[1][real]) ** 2)
    grads = torch.autograd.grad(loss, list(twin.parameters()))
    names = [k for k, _ in twin.named_parameters()]
    g = {k: v.numpy().copy() for k, v in zip(names, grads)}
    return g, math.sqrt(sum(float((v**2).sum()) for v in g.values()))


@pytest.mark.parametrize("clip", [0.25, 1e3])
def test_adamw_step_is_the_clipped_gradient_with_decoupled_decay(clip):
    """AdamW's first step with eps 1e3 is lr (-g / (|g| + 1e3)) after the decay p (1 - lr wd), so
    it gives the gradient back: it equals the masked MSE's (checked against central differences
    of the numpy loss at a few entries) scaled by 0.25 / (|g| + 1e-6) when the norm |g| exceeds
    0.25, unscaled under a clip of 1e3; the decay is decoupled: the same update with
    weight_decay 0 differs by exactly -lr wd p on every tensor (biases and LayerNorms too)."""
    rng = np.random.default_rng(8)
    cfg = {"warmup_steps": 1, "learning_rate": 0.5, "weight_decay": 0.1, "adam_eps": 1e3, "grad_clip": clip}
    model = model64(rng, **cfg)
    random_params(model, rng, scale=2.0)
    entries = model.named_state()
    no_decay = model64(**{**cfg, "weight_decay": 0.0})
    no_decay.load_state(entries)
    _, batch = a_batch(rng, starts=[(1, 0), (0, 7), (2, 3)])
    before = state_dict(model)
    g, norm = reference_gradient(model, batch)
    assert norm > 0.25 * 4, "the clip would not bite"
    stats = model.update(batch)
    no_decay.update(batch)
    assert stats["grad_norm"] == pytest.approx(norm, rel=1e-10)
    after, plain = state_dict(model), state_dict(no_decay)
    lr, wd = 0.5, 0.1
    coef = min(clip / (norm + 1e-6), 1.0)
    checked = 0
    for name, g_ref in g.items():
        np.testing.assert_allclose(
            after[name] - plain[name], -lr * wd * before[name], rtol=1e-9, atol=1e-15, err_msg=name
        )
        step = (plain[name] - before[name]) / lr
        recovered = -step * 1e3 / (1.0 - np.abs(step))
        np.testing.assert_allclose(recovered, coef * g_ref, rtol=1e-6, atol=1e-12, err_msg=name)
        checked += np.abs(g_ref).max() > 1e-3
    assert checked > 15
    # the reference gradient is the loss's: central differences of the numpy loss
    h = 1e-6
    for name in (
        "embed_state.weight",
        "blocks.0.attn.c_attn.weight",
        "blocks.1.mlp.c_fc.bias",
        "embed_timestep.weight",
    ):
        flat = np.abs(g[name]).reshape(-1)
        for i in np.argsort(flat)[-3:]:
            fd = []
            for sign in (1, -1):
                q = dict(before)
                q[name] = before[name].copy().reshape(-1)
                q[name][i] += sign * h
                q[name] = q[name].reshape(before[name].shape)
                fd.append(np_loss(q, model.cfg, batch))
            assert g[name].reshape(-1)[i] == pytest.approx((fd[0] - fd[1]) / (2 * h), rel=1e-5, abs=1e-9), (name, i)


def test_dropout_zero_twins_and_given_masks():
    """With dropout 0 two models of the same seed take the same three updates bit for bit (and
    draw no masks); with dropout on, the keep-masks drawn from the generator, given to a twin,
    reproduce the update bit for bit, keep about 1 - p of the entries, and change the loss."""
    rng = np.random.default_rng(9)
    trajs = trajectories(rng, (9, 3, 14))
    one, two = model64(seed=1), model64(seed=1)
    assert one.draw(4, K) == {}
    for _ in range(3):
        batch = get_batch(trajs, 4, K, rng)
        assert one.update(batch) == two.update(batch)
    for (k, x), y in zip(state_dict(one).items(), state_dict(two).values()):
        np.testing.assert_array_equal(x, y, err_msg=k)

    cfg = {"dropout": 0.3, "embd_dropout": 0.2}
    model = model64(rng, **cfg)
    twin, off = copy.deepcopy(model), copy.deepcopy(model)
    batch = get_batch(trajs, 4, K, rng)
    g = torch.Generator()
    g.set_state(model.generator.get_state())
    drawn = model.update(batch)
    shadow = copy.deepcopy(twin)
    shadow.generator.set_state(g.get_state())
    masks = shadow.draw(4, K)
    assert sorted(masks) == sorted(model.dropout_sites(4, K))
    assert masks["blocks.1.attn"].shape == (4, 2, 3 * K, 3 * K) and masks["embd"].shape == (4, 3 * K, 16)
    assert abs(masks["blocks.0.mlp_resid"].mean().item() - 0.7) < 0.05
    assert abs(masks["embd"].mean().item() - 0.8) < 0.05
    given = twin.update(batch, draws={k: v.numpy() for k, v in masks.items()})
    assert given == drawn
    for (k, x), y in zip(state_dict(model).items(), state_dict(twin).values()):
        np.testing.assert_array_equal(x, y, err_msg=k)
    ones = {k: torch.ones_like(v) for k, v in masks.items()}
    off.cfg = {**off.cfg, **NO_DROPOUT}
    plain = copy.deepcopy(off).update(batch)
    off.cfg = {**off.cfg, **cfg}
    assert off.update(batch, draws=ones)["action_loss"] != pytest.approx(drawn["action_loss"], rel=1e-6)
    assert plain["action_loss"] != pytest.approx(drawn["action_loss"], rel=1e-6)
    with pytest.raises(ValueError, match="blocks.0.attn"):
        twin.update(batch, draws={"embd": masks["embd"]})


def test_load_state_resumes():
    """A model loaded from another's state after 2 updates, with step 2, takes the same next
    update bit for bit (AdamW's moments and step, the warmup's rate); non-zero moments at step 0
    are refused."""
    rng = np.random.default_rng(11)
    trajs = trajectories(rng, (9, 3, 14))
    model = model64(rng, warmup_steps=5)
    batches = [get_batch(trajs, 4, K, rng) for _ in range(3)]
    for b in batches[:2]:
        model.update(b)
    saved = model.named_state()
    resumed = model64(seed=7, warmup_steps=5)
    with pytest.raises(ValueError, match="step 0"):
        resumed.load_state(saved)
    resumed.load_state(saved, step=2)
    assert resumed.update(batches[2]) == model.update(batches[2])
    for (k, x), y in zip(state_dict(model).items(), state_dict(resumed).values()):
        np.testing.assert_array_equal(x, y, err_msg=k)


# --- act and evaluate ------------------------------------------------------------------------------


def test_act_pads_a_short_history():
    """A history of 3 steps under K = 5: the states normalised by the learner's mean and std, then
    left-padded with zeros (after normalising, unlike training), actions, rtg and timesteps padded
    with zeros, the mask [0, 0, 1, 1, 1]; the action is the model's at the last state token and
    equals that of the 3 steps alone; a history of 7 keeps its last 5."""
    rng = np.random.default_rng(12)
    mean, std = rng.standard_normal(S), rng.uniform(0.5, 2.0, S)
    model = TorchDT(S, A, state_mean=mean, state_std=std, dtype=torch.float64, **{**SMALL, **NO_DROPOUT})
    random_params(model, rng)
    states, actions = rng.standard_normal((7, S)), rng.uniform(-1, 1, (7, A))
    actions[-1] = 0.0
    rtg, ts = np.linspace(3.6, 3.0, 7), np.arange(7) + 10
    x = model.context(states[:3], actions[:3], rtg[:3], ts[:3])
    np.testing.assert_array_equal(x["mask"][0].numpy(), [0, 0, 1, 1, 1])
    np.testing.assert_array_equal(x["states"][0, :2].numpy(), 0.0)
    np.testing.assert_allclose(x["states"][0, 2:].numpy(), (states[:3] - mean) / std, rtol=1e-15)
    np.testing.assert_array_equal(x["actions"][0, :2].numpy(), 0.0)
    np.testing.assert_array_equal(x["actions"][0, 2:].numpy(), actions[:3])
    np.testing.assert_array_equal(x["returns_to_go"][0, :, 0].numpy(), [0, 0, *rtg[:3]])
    np.testing.assert_array_equal(x["timesteps"][0].numpy(), [0, 0, 10, 11, 12])
    got = model.act(states[:3], actions[:3], rtg[:3], ts[:3])
    with torch.no_grad():
        padded = model(x["states"], x["actions"], x["returns_to_go"], x["timesteps"], x["mask"])[0, -1].numpy()
        alone = model(x["states"][:, 2:], x["actions"][:, 2:], x["returns_to_go"][:, 2:], x["timesteps"][:, 2:])
    assert got.shape == (A,)
    np.testing.assert_array_equal(got, padded)
    np.testing.assert_allclose(got, alone[0, -1].numpy(), rtol=0, atol=1e-12)
    x = model.context(states, actions, rtg, ts)
    assert x["mask"].numpy().tolist() == [[1.0] * 5]
    np.testing.assert_array_equal(x["timesteps"][0].numpy(), ts[2:])
    np.testing.assert_allclose(x["states"][0].numpy(), (states[2:] - mean) / std, rtol=1e-15)
    # act reads no dropout, whatever the configuration
    dropped = copy.deepcopy(model)
    dropped.cfg = {**dropped.cfg, "dropout": 0.5, "embd_dropout": 0.5}
    np.testing.assert_array_equal(dropped.act(states, actions, rtg, ts), model.act(states, actions, rtg, ts))


class StubEnv:
    """A 1-d env: observation [t, 10 t, -t], reward rewards[t]; terminates after len(rewards)
    steps (or truncates, with `truncate`); records the actions it is given."""

    def __init__(self, rewards, truncate=False):
        self.rewards, self.truncate, self.actions, self.seed = list(rewards), truncate, [], None

    def _obs(self):
        t = len(self.actions)
        return np.array([t, 10.0 * t, -t], dtype=np.float64)

    def reset(self, seed=None):
        self.actions, self.seed = [], seed
        return self._obs(), {}

    def step(self, action):
        self.actions.append(np.array(action))
        t = len(self.actions)
        end = t >= len(self.rewards)
        return self._obs(), self.rewards[t - 1], end and not self.truncate, end and self.truncate, {}


def test_evaluate_keeps_the_returns_to_go():
    """A 3-step episode: before each prediction a zero action is appended (the earlier ones are
    the actions taken), the rtg starts at target / scale and loses reward / scale each step, the
    timesteps count up from 0, the states are the env's; the episode's return and length come
    back; truncation ends the episode too, and max_ep_len stops it."""
    rng = np.random.default_rng(13)
    model = model64(rng)
    seen = []
    act = model.act

    def spy(states, actions, rtg, ts):
        seen.append((states.copy(), actions.copy(), rtg.copy(), ts.copy()))
        return act(states, actions, rtg, ts)

    model.act = spy
    rewards = [1.5, -2.0, 4.0]
    env = StubEnv(rewards)
    ret, length = dt_torch.evaluate(env, model, 3600.0, scale=1000.0, seed=5)
    assert (ret, length) == (pytest.approx(3.5, rel=1e-15), 3) and env.seed == 5
    want_rtg = [3.6, 3.6 - 1.5e-3, 3.6 - 1.5e-3 + 2e-3]
    for t, (states, actions, rtg, ts) in enumerate(seen):
        np.testing.assert_allclose(rtg, want_rtg[: t + 1], rtol=1e-15)
        np.testing.assert_array_equal(ts, np.arange(t + 1))
        np.testing.assert_array_equal(states, [[u, 10.0 * u, -u] for u in range(t + 1)])
        np.testing.assert_array_equal(actions[-1], 0.0)
        np.testing.assert_array_equal(actions[:-1], np.array(env.actions[:t]).reshape(t, A))
    assert len(seen) == 3
    np.testing.assert_array_equal(env.actions[0], act(*seen[0]))
    assert dt_torch.evaluate(StubEnv(rewards, truncate=True), model, 3600.0)[1] == 3
    assert dt_torch.evaluate(StubEnv(rewards), model, 3600.0, max_ep_len=2) == (pytest.approx(-0.5), 2)


def test_evaluate_runs_hopper_v5():
    """evaluate on gymnasium's Hopper-v5 (the authors' Hopper-v3) with a tiny float32 model: a few
    steps, a finite return."""
    gym = pytest.importorskip("gymnasium")
    try:
        env = gym.make("Hopper-v5")
    except Exception as err:  # mujoco missing
        pytest.skip(f"Hopper-v5: {err}")
    model = TorchDT(env.observation_space.shape[0], env.action_space.shape[0], **SMALL)
    ret, length = dt_torch.evaluate(env, model, 3600.0, max_ep_len=5, seed=0)
    assert 1 <= length <= 5 and math.isfinite(ret)
    env.close()


# --- seabo-learn's update against the transcription ------------------------------------------------


@pytest.fixture(scope="session")
def dt_update():
    """seabo-learn's `dt_update` example, built: updates and an episode's actions of a JSON
    document. Skips when the example is missing or does not build."""
    return built_example("dt_update")


def f32(x):
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def rust_cfg(model):
    """The model's settings as seabo's `dt` table (the keys both share)."""
    keys = (
        "context_len",
        "embed_dim",
        "n_layer",
        "n_head",
        "dropout",
        "embd_dropout",
        "weight_decay",
        "warmup_steps",
        "grad_clip",
        "max_ep_len",
        "scale",
        "layer_norm_eps",
        "adam_beta1",
        "adam_beta2",
        "adam_eps",
    )
    c = model.cfg
    out = {k: c[k] for k in keys}
    out["lr"] = c["learning_rate"]
    out["activation"] = c["activation"].replace("_", "-")
    return out


def rust_run(exe, model, step, state, updates, episode=None):
    doc = {"config": rust_cfg(model), "obs_dim": S, "action_dim": A, "step": step, "state": state, "updates": []}
    for batch, draws in updates:
        b = {k: np.asarray(batch[k]).reshape(-1).tolist() for k in ("states", "actions", "timesteps", "mask")}
        b["returns_to_go"] = np.asarray(batch["returns_to_go"])[:, :-1].reshape(-1).tolist()
        d = {k: np.asarray(v).reshape(-1).tolist() for k, v in (draws or {}).items()}
        doc["updates"].append({"batch": b, "draws": d})
    if episode is not None:
        doc["episode"] = {k: np.asarray(v).reshape(-1).tolist() for k, v in episode.items()}
    out = subprocess.run([str(exe)], input=json.dumps(doc), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, f"dt_update failed: {out.stderr}"
    return json.loads(out.stdout.strip().splitlines()[-1])


def f32_state(model):
    return [{**e, "values": f32(e["values"]).tolist()} for e in model.named_state()]


# name -> (config, updates already done, updates, dropout on)
RUST_CASES = {
    "warmup": ({"warmup_steps": 10}, 0, 2, False),
    "dropout": ({"dropout": 0.2, "embd_dropout": 0.1}, 0, 2, True),
    "resumed-clipped": ({"warmup_steps": 3, "grad_clip": 0.05, "weight_decay": 0.1}, 5, 2, False),
    "gelu-one-head": ({"n_head": 1, "activation": "gelu_new", "grad_clip": 100.0}, 0, 1, False),
}


@pytest.mark.parametrize("case", sorted(RUST_CASES))
def test_seabo_dt_update_equals_torch(dt_update, case):
    """seabo-learn's float32 updates against the float64 transcription from the same float32
    state, batches (windows cut at trajectory ends, so left-padded ones among them) and keep-
    masks: every statistic and every tensor (AdamW's moments included) within 1e-5."""
    extra, step0, n_updates, dropout = RUST_CASES[case]
    rng = np.random.default_rng(300 + sorted(RUST_CASES).index(case))
    trajs = trajectories(rng, (9, 3, 14))
    model = model64(rng, **extra)
    if step0:
        for _ in range(step0):
            model.update(get_batch(trajs, 4, K, rng))
    state = f32_state(model)
    model.load_state(state, step=step0)
    updates, stats = [], []
    ends = {"trajectory": [0, 1, 2, 2, 0, 1], "start": [7, 1, 12, 0, 2, 0]}  # four windows cut short
    for u in range(n_updates):
        batch = get_batch(trajs, 6, K, rng, draws=ends if u == 0 else None)
        batch = {k: (f32(v) if k in ("states", "actions", "returns_to_go") else v) for k, v in batch.items()}
        assert u or (batch["mask"] == 0).sum() == 11, "four padded windows"
        draws = {k: v.numpy() for k, v in model.draw(6, K).items()} if dropout else None
        assert bool(draws) == dropout
        stats.append(model.update(batch, draws=draws))
        updates.append((batch, draws))
    rust = rust_run(dt_update, model, step0, state, updates)
    want = model.named_state() + [{"name": "condition", "shape": [2], "values": [0.0, 1.0]}]
    for i, (got, w) in enumerate(zip(rust["all_stats"], stats)):
        for k in dt_torch.STATS:
            assert abs(got[k] - w[k]) <= 1e-5 * max(1.0, abs(w[k])), f"{case} update {i + 1} {k}: {got[k]} vs {w[k]}"
    if case == "resumed-clipped":
        assert all(s["grad_norm"] > 0.05 for s in stats), "the clip bites"
    assert_matches(rust, stats[-1], want, case, dt_torch.STATS)


@pytest.mark.parametrize("schedule", [False, True])
def test_seabo_dt_episode_actions_equal_torch(dt_update, schedule):
    """seabo-learn's episode policy along 8 steps of an episode (more than K = 5: the history
    slides) against the transcription's `act` on the same history: the states normalised by the
    given mean and std, the returns-to-go from the target over scale falling by each reward over
    scale (or by target / length per step), within 1e-5."""
    rng = np.random.default_rng(41)
    model = model64(rng, scale=10.0)
    state = f32_state(model)
    model.load_state(state)
    target, length = 12.0, 6
    obs = rng.standard_normal((8, S)) * 2.0 + 1.0
    rewards = rng.uniform(0.0, 2.0, 8)
    mean, std = f32(rng.standard_normal(S)), f32(rng.uniform(0.5, 2.0, S))
    model.state_mean, model.state_std = mean, std
    rtg, actions, want = [target / 10.0], [], []
    for t in range(8):
        if t:
            rtg.append(rtg[-1] - (target / length if schedule else rewards[t - 1]) / 10.0)
        actions.append(np.zeros(A))
        a = model.act(obs[: t + 1], np.stack(actions), np.asarray(rtg), np.arange(t + 1))
        actions[-1] = a
        want.append(a)
    cond = {"name": "condition", "shape": [2], "values": [target, float(length)]}
    doc_model = copy.copy(model)
    if schedule:
        doc_model.cfg = {**model.cfg}
    episode = {"observations": obs, "rewards": rewards, "obs_mean": mean, "obs_std": std}
    exe_cfg = rust_cfg(model)
    doc = {
        "config": {**exe_cfg, "returns_to_go": "schedule" if schedule else "env-reward"},
        "obs_dim": S,
        "action_dim": A,
        "step": 0,
        "state": state + [cond],
        "updates": [],
        "episode": {k: np.asarray(v).reshape(-1).tolist() for k, v in episode.items()},
    }
    out = subprocess.run([str(dt_update)], input=json.dumps(doc), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    got = np.asarray(json.loads(out.stdout.strip().splitlines()[-1])["actions"])
    assert got.shape == (8, A)
    np.testing.assert_allclose(got, np.stack(want), atol=1e-5)
