"""A PyTorch Decision Transformer (Chen, Lu, Rajeswaran, Lee, Grover, Laskin, Abbeel, Srinivas and
Mordatch, NeurIPS 2021, *Decision Transformer: Reinforcement Learning via Sequence Modeling*)
transcribed from the authors' gym code, kzl/decision-transformer (commit e2d82e6): `gym/experiment.py`
(the defaults, `get_batch`, the optimiser and its warmup), `decision_transformer/models/
decision_transformer.py` (`DecisionTransformer`), `models/trajectory_gpt2.py` (their GPT2 without
position embeddings), `training/seq_trainer.py` (`SequenceTrainer.train_step`) and
`evaluation/evaluate_episodes.py` (`evaluate_episode_rtg`); the reference and peer of seabo's
Decision Transformer learner, held to it by tests/test_dt_torch.py.

The model (`TorchDT`), the authors':
- the tokens of a window of T steps: `embed_return(R_t) + embed_timestep(t)`, `embed_state(s_t) +
  embed_timestep(t)`, `embed_action(a_t) + embed_timestep(t)`, interleaved (R_1, s_1, a_1, R_2,
  ...) into 3T tokens, then `embed_ln`; the step mask repeated on each step's three tokens;
- embedding dropout (`embd_dropout`), then `n_layer` pre-LayerNorm blocks `x + drop(c_proj(attn(
  ln_1(x))))`, `x + drop(mlp.c_proj(act(mlp.c_fc(ln_2(x)))))` (`c_fc` 4 x embed_dim wide), then
  `ln_f`; no position embeddings. The attention (`n_head` heads of embed_dim / n_head) scores
  `q k^T / sqrt(head_dim)`, the future keys' scores *replaced* by -1e4 (GPT2's `masked_bias`),
  then `(1 - mask) * -10000` *added* for padded keys (GPT2Model's extended attention mask),
  softmax, attention dropout (`dropout`), times v. Real queries never see left padding (its weight
  underflows to 0); padded queries attend to something (the future real tokens among them), which
  no loss or action reads;
- the action of step t: `tanh(predict_action(h))` at the state token s_t's last hidden state.
- the initialisation: HF GPT2's `_init_weights` on the transformer alone (`blocks.*`, `ln_f`):
  weights normal(0, 0.02), biases 0, LayerNorms 1 and 0, `c_proj` unscaled (trajectory_gpt2.py
  predates HF's 1/sqrt(2 n_layer) scaling); the DT's own layers keep PyTorch's defaults:
  `embed_timestep` normal(0, 1) (nn.Embedding), the Linear embeddings and `predict_action`
  uniform(+-1/sqrt(fan_in)) weights and biases, `embed_ln` 1 and 0.

`get_batch` is experiment.py's: trajectories drawn with probability proportional to their length
among the top-return `pct_traj` of the timesteps, a uniform start `si` in [0, len), the window
`[si, si + K)` cut at the trajectory's end (so short windows are trajectory *ends*), left-padded
to K: states padded with 0 *and then* normalised with the others (`(s - mean) / std`, std
`+ 1e-6`: a padded state is `-mean / std`), actions padded with `action_pad` (-10), rewards with
0, dones with 2, timesteps (`si + j`, capped at max_ep_len - 1) with 0, the mask 0 on the padding;
returns-to-go `sum_{u >= si + j} r_u` over the whole rest of the trajectory, K + 1 of them (a 0
appended where the window reaches the end), padded with 0, all divided by `scale`.

`update` is `SequenceTrainer.train_step` with the scheduler's step: the actions predicted from
(states, actions, rtg[:, :-1], timesteps, mask), `action_loss = mean (a_hat - a)^2` over the real
(mask > 0) steps and every action dimension, backward, `clip_grad_norm_(0.25)` (PyTorch's: the
gradients scaled by `0.25 / (norm + 1e-6)` when that is below 1), one AdamW step (decoupled decay
`p <- p (1 - lr wd)` on every tensor, biases and LayerNorms included) at the rate
`learning_rate * min((n + 1) / warmup_steps, 1)` for update n = 0, 1, ... (LambdaLR's: the first
update runs at lr / warmup_steps). `action_error`, the authors' diagnostic, is the same mean
squared error of the same predictions, so it equals `action_loss`.

`act` is `get_action` after `evaluate_episode_rtg`'s normalisation: the states normalised by the
dataset's mean and std, the last K steps of (states, actions, returns-to-go, timesteps) left-padded
to K with zeros (states padded *after* normalising, actions with 0: unlike training), the mask 0
there, no dropout; the action at the last state token. `evaluate` is `evaluate_episode_rtg` (mode
"normal"): the rtg starts at `target_return / scale` and loses `reward / scale` each step, a zero
action is appended before each prediction and replaced by it, the timestep goes up by one, at most
`max_ep_len` steps; it returns the episode's return and length.

`named_state()` entries `{"name", "shape", "values"}` ([out, in] weights: HF's Conv1D transposed;
E = embed_dim, S = state_dim, A = act_dim):
`embed_timestep.weight` [max_ep_len, E]; `embed_return.weight` [E, 1], `.bias` [E];
`embed_state.weight` [E, S], `.bias` [E]; `embed_action.weight` [E, A], `.bias` [E];
`embed_ln.weight`, `.bias` [E]; for each block i: `blocks.i.ln_1.weight`, `.bias` [E],
`blocks.i.attn.c_attn.weight` [3E, E] (rows q, k, v; each head a contiguous E / n_head slice),
`.bias` [3E], `blocks.i.attn.c_proj.weight` [E, E], `.bias` [E], `blocks.i.ln_2.weight`, `.bias`
[E], `blocks.i.mlp.c_fc.weight` [4E, E], `.bias` [4E], `blocks.i.mlp.c_proj.weight` [E, 4E],
`.bias` [E]; `ln_f.weight`, `.bias` [E]; `predict_action.weight` [A, E], `.bias` [A]; then
`adam_m.<name>` and `adam_v.<name>` of each (AdamW's exp_avg, exp_avg_sq; zeros before the first
step).

What differs from the authors, and nothing else:
- the transformer is written in plain torch (no `transformers`); the unused parts of theirs are
  left out: GPT2's token embedding `wte` (vocab_size 1), `predict_state` and `predict_return`
  (outside the loss: they get no gradient, so AdamW never moves them and the clipping norm does not
  see them), cross-attention, caches, head masks; `n_positions` (1024) only bounds 3K.
- `update(batch, draws=)` takes the dropout keep-masks of one update (1 keep, 0 drop, scaled by
  1 / (1 - p) inside; see `dropout_sites`) so that another implementation can be fed the same
  numbers; with `draws=None` they are drawn from the learner's own generator (theirs: nn.Dropout,
  the global one); `draws=NATIVE` runs torch's own `F.dropout` (the authors' nn.Dropout: what
  benchmarks/bench_update.py times). `dropout=0, embd_dropout=0` (the comparison tests') draws none. `embd_dropout`
  is a key of its own: the authors pass `--dropout` to resid_pdrop and attn_pdrop only, so the
  embedding dropout stays GPT2Config's default 0.1 whatever `--dropout` says.
- `get_batch` takes a numpy Generator (theirs: `np.random.choice` for the trajectories,
  `random.randint` for the starts) or given draws (`"trajectory"`: dataset indices, after the
  authors' `sorted_inds` lookup; `"start"`), returns numpy float64 arrays (theirs: float32 tensors)
  with the draws, and computes the statistics and returns-to-go in float64; the return sort is
  stable (`np.argsort(kind="stable")`; it only matters with ties and pct_traj < 1).
- the state mean and std live on the learner (`TorchDT(state_mean=, state_std=)`), which `act`
  applies to raw states (theirs: `evaluate_episode_rtg` normalises before `get_action`); `act`
  takes the history as arrays and returns a numpy action; the evaluation's bookkeeping is in
  float64 (theirs: float32 tensors). The learning rate is set from the step count (the numbers of
  their LambdaLR) so that `load_state(step=)` resumes it.
- `evaluate` runs a Gymnasium env (5-tuple `step`; terminated or truncated ends the episode;
  Hopper-v5 for their Hopper-v3), seeded by `reset(seed=)`; modes "delayed" and "noise" and
  `evaluate_episode` (BC) are not offered.
- the initialisation draws from `torch.manual_seed(seed)` in a forked RNG (the global generator
  is left as it was); so the numbers are not the authors' run's, only their distributions.

The keyword arguments are DEFAULTS' keys (seabo's Rust config names): the authors' `K` is
`context_len`, `embed_dim`/`n_layer`/`n_head` theirs, `activation_function` is `activation`.
"""

import math

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

SOURCE = "kzl/decision-transformer@e2d82e68f330c00f763507b3b01d774740bee53f, gym/"
DEFAULTS = {
    "context_len": 20,  # experiment.py:288 --K (the model's max_length, :212)
    "batch_size": 64,  # experiment.py:290
    "embed_dim": 128,  # experiment.py:292 (hidden_size, n_embd, :214)
    "n_layer": 3,  # experiment.py:293
    "n_head": 1,  # experiment.py:294
    "activation": "relu",  # experiment.py:295 --activation_function (:218)
    "dropout": 0.1,  # experiment.py:296, resid_pdrop and attn_pdrop (:220-221)
    "embd_dropout": 0.1,  # GPT2Config's embd_pdrop default, not set by experiment.py:209-222
    "learning_rate": 1e-4,  # experiment.py:297 (AdamW, :237-241)
    "weight_decay": 1e-4,  # experiment.py:298
    "warmup_steps": 10000,  # experiment.py:299, LambdaLR min((steps+1)/warmup_steps, 1) (:242-245)
    "grad_clip": 0.25,  # training/seq_trainer.py:28 clip_grad_norm_(..., .25)
    "max_ep_len": 1000,  # experiment.py:40 (hopper)
    "scale": 1000.0,  # experiment.py:42 (hopper): returns-to-go / scale
    "target_returns": (3600.0, 1800.0),  # experiment.py:41 (hopper) env_targets
    "state_std_eps": 1e-6,  # experiment.py:87 np.std(states, axis=0) + 1e-6
    "action_pad": -10.0,  # experiment.py:149
    "pct_traj": 1.0,  # experiment.py:289
    "n_positions": 1024,  # experiment.py:219 (and GPT2Config's n_ctx default, the causal buffer)
    "layer_norm_eps": 1e-5,  # GPT2Config's layer_norm_epsilon default; nn.LayerNorm's for embed_ln
    "init_std": 0.02,  # GPT2Config's initializer_range default (trajectory_gpt2.py:361)
    "adam_beta1": 0.9,  # torch.optim.AdamW defaults (experiment.py:237-241 sets lr and decay only)
    "adam_beta2": 0.999,
    "adam_eps": 1e-8,
    # the training loop's: accepted, not read here
    "num_steps_per_iter": 10000,  # experiment.py:302
    "max_iters": 10,  # experiment.py:301
    "num_eval_episodes": 100,  # experiment.py:300
}
STATS = ("action_loss", "action_error", "learning_rate", "grad_norm")
BATCH_KEYS = ("states", "actions", "returns_to_go", "timesteps", "mask")
MASKED_BIAS = -1e4  # trajectory_gpt2.py:130, the causal mask's replacement score
PAD_BIAS = -10000.0  # trajectory_gpt2.py:659, added to padded keys' scores


def activation(name):
    """HF's ACT2FN entries the authors' configs can name."""
    if name == "relu":
        return F.relu
    if name == "gelu":
        return F.gelu
    if name == "gelu_new":
        return lambda x: 0.5 * x * (1.0 + torch.tanh(math.sqrt(2.0 / math.pi) * (x + 0.044715 * x.pow(3))))
    if name == "tanh":
        return torch.tanh
    raise ValueError(f"activation {name!r}: one of relu, gelu, gelu_new, tanh")


NATIVE = "native"  # `update(draws=NATIVE)`: torch's own dropout (the authors' nn.Dropout), for timing


def _drop(x, p, masks, name):
    """Dropout with a given keep-mask (`masks[name]`, 0/1), scaled by 1 / (1 - p) as nn.Dropout;
    none when `masks` is None (evaluation) or p is 0; torch's `F.dropout` for `masks=NATIVE`."""
    if masks is None or p == 0.0:
        return x
    if isinstance(masks, str):
        return F.dropout(x, p, training=True)
    return x * masks[name] / (1.0 - p)


class Attention(nn.Module):
    """GPT2's causal self-attention (trajectory_gpt2.py `Attention`, scale=True)."""

    def __init__(self, embed_dim, n_head):
        super().__init__()
        if embed_dim % n_head:
            raise ValueError(f"embed_dim {embed_dim} is not a multiple of n_head {n_head}")
        self.n_head = n_head
        self.c_attn = nn.Linear(embed_dim, 3 * embed_dim)
        self.c_proj = nn.Linear(embed_dim, embed_dim)

    def forward(self, x, pad_bias, p_attn, masks, prefix):
        b, n, e = x.shape
        q, k, v = self.c_attn(x).split(e, dim=2)
        heads = [t.reshape(b, n, self.n_head, e // self.n_head).transpose(1, 2) for t in (q, k, v)]
        q, k, v = heads  # [B, H, N, d]
        w = q @ k.transpose(-1, -2) / math.sqrt(e // self.n_head)
        causal = torch.ones(n, n, dtype=torch.bool, device=x.device).tril()
        w = torch.where(causal, w, torch.full_like(w, MASKED_BIAS))
        w = torch.softmax(w + pad_bias, dim=-1)
        w = _drop(w, p_attn, masks, f"{prefix}.attn")
        a = (w @ v).transpose(1, 2).reshape(b, n, e)
        return self.c_proj(a)


class MLP(nn.Module):
    """GPT2's MLP: c_fc (4 x wide), the activation, c_proj."""

    def __init__(self, embed_dim, inner_dim, act):
        super().__init__()
        self.c_fc = nn.Linear(embed_dim, inner_dim)
        self.c_proj = nn.Linear(inner_dim, embed_dim)
        self.act = act

    def forward(self, x):
        return self.c_proj(self.act(self.c_fc(x)))


class Block(nn.Module):
    """GPT2's pre-LayerNorm block (trajectory_gpt2.py `Block`)."""

    def __init__(self, embed_dim, n_head, act, eps):
        super().__init__()
        self.ln_1 = nn.LayerNorm(embed_dim, eps=eps)
        self.attn = Attention(embed_dim, n_head)
        self.ln_2 = nn.LayerNorm(embed_dim, eps=eps)
        self.mlp = MLP(embed_dim, 4 * embed_dim, act)

    def forward(self, x, pad_bias, p, masks, prefix):
        x = x + _drop(self.attn(self.ln_1(x), pad_bias, p, masks, prefix), p, masks, f"{prefix}.attn_resid")
        return x + _drop(self.mlp(self.ln_2(x)), p, masks, f"{prefix}.mlp_resid")


class TorchDT(nn.Module):
    """The authors' `DecisionTransformer` with its AdamW and warmup (`SequenceTrainer`); `config`:
    DEFAULTS' keys."""

    def __init__(self, state_dim, act_dim, state_mean=None, state_std=None, dtype=torch.float32, seed=0, **config):
        super().__init__()
        unknown = sorted(set(config) - set(DEFAULTS))
        if unknown:
            raise TypeError(f"TorchDT: unknown option(s) {unknown}; the options are {sorted(DEFAULTS)}")
        self.cfg = c = {**DEFAULTS, **config}
        if 3 * c["context_len"] > c["n_positions"]:
            raise ValueError(f"3 * context_len {3 * c['context_len']} exceeds n_positions {c['n_positions']}")
        self.state_dim, self.act_dim, self.dtype = state_dim, act_dim, dtype
        self.state_mean = np.zeros(state_dim) if state_mean is None else np.asarray(state_mean, dtype=np.float64)
        self.state_std = np.ones(state_dim) if state_std is None else np.asarray(state_std, dtype=np.float64)
        self.generator = torch.Generator().manual_seed(seed)
        e, act = c["embed_dim"], activation(c["activation"])
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            # PyTorch's defaults (decision_transformer.py:40-52)
            self.embed_timestep = nn.Embedding(c["max_ep_len"], e)
            self.embed_return = nn.Linear(1, e)
            self.embed_state = nn.Linear(state_dim, e)
            self.embed_action = nn.Linear(act_dim, e)
            self.embed_ln = nn.LayerNorm(e)
            # HF GPT2's _init_weights (trajectory_gpt2.py:356-367)
            self.blocks = nn.ModuleList([Block(e, c["n_head"], act, c["layer_norm_eps"]) for _ in range(c["n_layer"])])
            self.ln_f = nn.LayerNorm(e, eps=c["layer_norm_eps"])
            for m in [*self.blocks.modules(), self.ln_f]:
                if isinstance(m, nn.Linear):
                    m.weight.data.normal_(mean=0.0, std=c["init_std"])
                    m.bias.data.zero_()
                elif isinstance(m, nn.LayerNorm):
                    m.weight.data.fill_(1.0)
                    m.bias.data.zero_()
            self.predict_action = nn.Linear(e, act_dim)  # then tanh
        self.to(dtype)
        self.optimizer = torch.optim.AdamW(
            self.parameters(),
            lr=c["learning_rate"],
            betas=(c["adam_beta1"], c["adam_beta2"]),
            eps=c["adam_eps"],
            weight_decay=c["weight_decay"],
        )
        self.training_steps = 0

    # --- the network ------------------------------------------------------------------------------

    def hidden_states(self, states, actions, returns_to_go, timesteps, attention_mask=None, masks=None):
        """The last hidden states [B, 3T, E] of the interleaved (R, s, a) tokens; `masks`: the
        dropout keep-masks (None: no dropout)."""
        c = self.cfg
        b, t = states.shape[:2]
        if attention_mask is None:
            attention_mask = torch.ones(b, t, dtype=self.dtype)
        time = self.embed_timestep(timesteps)
        r = self.embed_return(returns_to_go) + time
        s = self.embed_state(states) + time
        a = self.embed_action(actions) + time
        x = torch.stack((r, s, a), dim=1).permute(0, 2, 1, 3).reshape(b, 3 * t, -1)
        x = self.embed_ln(x)
        m = torch.stack((attention_mask,) * 3, dim=1).permute(0, 2, 1).reshape(b, 3 * t)
        pad_bias = (1.0 - m.to(self.dtype))[:, None, None, :] * PAD_BIAS
        x = _drop(x, c["embd_dropout"], masks, "embd")
        for i, block in enumerate(self.blocks):
            x = block(x, pad_bias, c["dropout"], masks, f"blocks.{i}")
        return self.ln_f(x)

    def forward(self, states, actions, returns_to_go, timesteps, attention_mask=None, masks=None):
        """The predicted actions [B, T, A]: tanh(predict_action) at each state token."""
        b, t = states.shape[:2]
        x = self.hidden_states(states, actions, returns_to_go, timesteps, attention_mask, masks)
        x = x.reshape(b, t, 3, -1).permute(0, 2, 1, 3)
        return torch.tanh(self.predict_action(x[:, 1]))

    def dropout_sites(self, b, t):
        """name -> (rate, keep-mask shape) of one forward pass on [B, T] steps, in the order
        `draw` draws them: `embd` [B, 3T, E], then per block `blocks.i.attn` (the attention
        weights, [B, H, 3T, 3T]), `blocks.i.attn_resid`, `blocks.i.mlp_resid` ([B, 3T, E])."""
        c = self.cfg
        e, n, h = c["embed_dim"], 3 * t, c["n_head"]
        sites = {"embd": (c["embd_dropout"], (b, n, e))}
        for i in range(c["n_layer"]):
            sites[f"blocks.{i}.attn"] = (c["dropout"], (b, h, n, n))
            sites[f"blocks.{i}.attn_resid"] = (c["dropout"], (b, n, e))
            sites[f"blocks.{i}.mlp_resid"] = (c["dropout"], (b, n, e))
        return sites

    def draw(self, b, t):
        """One update's keep-masks (1 with probability 1 - p) from the learner's generator, for
        the sites of a non-zero rate."""
        out = {}
        for name, (p, shape) in self.dropout_sites(b, t).items():
            if p > 0.0:
                keep = torch.rand(shape, generator=self.generator, dtype=torch.float64) < 1.0 - p
                out[name] = keep.to(self.dtype)
        return out

    def _draws(self, draws, b, t):
        if draws is None:
            return self.draw(b, t)
        if isinstance(draws, str):
            if draws != NATIVE:
                raise ValueError(f"draws: {draws!r}; give keep-masks, None or {NATIVE!r}")
            return NATIVE
        out = {}
        for name, (p, shape) in self.dropout_sites(b, t).items():
            if p == 0.0:
                continue
            if name not in draws:
                raise ValueError(f"draws: no keep-mask {name!r} (rate {p}); give {list(self.dropout_sites(b, t))}")
            mask = torch.as_tensor(np.asarray(draws[name]), dtype=self.dtype)
            if mask.numel() != math.prod(shape):
                raise ValueError(f"draws[{name!r}] has {mask.numel()} numbers, want {list(shape)}")
            out[name] = mask.reshape(shape)
        return out

    # --- one update -------------------------------------------------------------------------------

    def learning_rate(self, step=None):
        """LambdaLR's rate of update `step` (0-based; the next one by default)."""
        step = self.training_steps if step is None else step
        return self.cfg["learning_rate"] * min((step + 1) / self.cfg["warmup_steps"], 1)

    def _batch(self, batch):
        missing = [k for k in BATCH_KEYS if k not in batch]
        if missing:
            raise ValueError(f"batch: missing {missing} (give {list(BATCH_KEYS)})")
        s = torch.as_tensor(np.asarray(batch["states"]), dtype=self.dtype)
        b, t = s.shape[:2]
        out = {
            "states": s.reshape(b, t, self.state_dim),
            "actions": torch.as_tensor(np.asarray(batch["actions"]), dtype=self.dtype).reshape(b, t, self.act_dim),
            "timesteps": torch.as_tensor(np.asarray(batch["timesteps"])).long().reshape(b, t),
            "mask": torch.as_tensor(np.asarray(batch["mask"]), dtype=self.dtype).reshape(b, t),
        }
        rtg = torch.as_tensor(np.asarray(batch["returns_to_go"]), dtype=self.dtype)
        if rtg.numel() != b * (t + 1):
            raise ValueError(f"batch['returns_to_go'] has {rtg.numel()} numbers, want [{b}, {t + 1}] (K + 1 per row)")
        out["returns_to_go"] = rtg.reshape(b, t + 1, 1)
        return out

    def update(self, batch, draws=None):
        """One `SequenceTrainer.train_step` and scheduler step on a `get_batch` batch: STATS."""
        x = self._batch(batch)
        b, t = x["mask"].shape
        masks = self._draws(draws, b, t)
        lr = self.learning_rate()
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        pred = self(x["states"], x["actions"], x["returns_to_go"][:, :-1], x["timesteps"], x["mask"], masks)
        real = x["mask"].reshape(-1) > 0
        pred = pred.reshape(-1, self.act_dim)[real]
        target = x["actions"].reshape(-1, self.act_dim)[real]
        loss = torch.mean((pred - target) ** 2)
        self.optimizer.zero_grad()
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.parameters(), self.cfg["grad_clip"])
        self.optimizer.step()
        with torch.no_grad():
            action_error = torch.mean((pred - target) ** 2).item()
        self.training_steps += 1
        return {
            "action_loss": loss.item(),
            "action_error": action_error,
            "learning_rate": lr,
            "grad_norm": grad_norm.item(),
        }

    # --- acting -----------------------------------------------------------------------------------

    def context(self, states, actions, returns_to_go, timesteps):
        """`get_action`'s inputs from a history of T steps (raw states [T, S], actions [T, A],
        returns-to-go [T] already over `scale`, timesteps [T]): the states normalised, the last K
        steps, left-padded to K with zeros, and the mask; tensors with a batch axis of 1."""
        k = self.cfg["context_len"]
        s = (np.asarray(states, dtype=np.float64).reshape(-1, self.state_dim) - self.state_mean) / self.state_std
        a = np.asarray(actions, dtype=np.float64).reshape(-1, self.act_dim)
        r = np.asarray(returns_to_go, dtype=np.float64).reshape(-1)
        ts = np.asarray(timesteps, dtype=np.int64).reshape(-1)
        s, a, r, ts = s[-k:], a[-k:], r[-k:], ts[-k:]
        n = s.shape[0]
        if not (a.shape[0] == r.shape[0] == ts.shape[0] == n):
            raise ValueError(f"history: {n} states, {a.shape[0]} actions, {r.shape[0]} rtg, {ts.shape[0]} timesteps")

        def pad(v):
            return np.concatenate([np.zeros((k - n, *v.shape[1:]), dtype=v.dtype), v])

        def tensor(v, dtype):
            return torch.as_tensor(v, dtype=dtype)[None]

        mask = np.concatenate([np.zeros(k - n), np.ones(n)])
        return {
            "states": tensor(pad(s), self.dtype),
            "actions": tensor(pad(a), self.dtype),
            "returns_to_go": tensor(pad(r)[:, None], self.dtype),
            "timesteps": tensor(pad(ts), torch.long),
            "mask": tensor(mask, self.dtype),
        }

    def act(self, states, actions, returns_to_go, timesteps):
        """The action [A] of the last state token of the history (`context`), without dropout."""
        x = self.context(states, actions, returns_to_go, timesteps)
        with torch.no_grad():
            pred = self(x["states"], x["actions"], x["returns_to_go"], x["timesteps"], x["mask"])
        return pred[0, -1].numpy().astype(np.float64)

    # --- state ------------------------------------------------------------------------------------

    def _tensors(self):
        return dict(self.named_parameters())

    def named_state(self):
        """Every parameter as {"name", "shape", "values"} (the names of the module docstring), then
        the AdamW moments `adam_m.<name>`, `adam_v.<name>` (zeros before the first step)."""
        named = self._tensors()

        def entry(name, t):
            return {"name": name, "shape": list(t.shape), "values": t.detach().reshape(-1).tolist()}

        out = [entry(k, t) for k, t in named.items()]
        for kind, key in (("adam_m", "exp_avg"), ("adam_v", "exp_avg_sq")):
            for k, t in named.items():
                st = self.optimizer.state.get(t)
                out.append(entry(f"{kind}.{k}", st[key] if st else torch.zeros_like(t)))
        return out

    def load_state(self, entries, step=0):
        """Sets every parameter from `named_state()`-shaped entries (the moments where given, zeros
        otherwise) with `step` updates done: the next update is step + 1, at `learning_rate(step)`,
        AdamW resuming at step `step`; moments at step 0 must be zeros."""
        named = self._tensors()
        params, moments = {}, {"adam_m": {}, "adam_v": {}}
        for e in entries:
            name = e["name"]
            values = torch.as_tensor(np.asarray(e["values"]), dtype=self.dtype).reshape(-1)
            kind, _, base = name.partition(".") if name.startswith("adam_") else ("", "", name)
            if base not in named or (kind and kind not in moments):
                raise ValueError(f"unknown tensor {name!r}; the parameters are {sorted(named)}")
            if values.numel() != named[base].numel():
                raise ValueError(f"{name}: {values.numel()} values for a tensor of {named[base].numel()}")
            (moments[kind] if kind else params)[base] = values.reshape(named[base].shape)
        missing = sorted(set(named) - set(params))
        if missing:
            raise ValueError(f"load_state: missing {missing}")
        if step == 0 and any(torch.any(v != 0) for kind in moments.values() for v in kind.values()):
            raise ValueError("load_state: non-zero Adam moments at step 0 (no AdamW step yet)")
        with torch.no_grad():
            for k, v in params.items():
                named[k].copy_(v)
        self.optimizer.state.clear()
        if step > 0:
            for k, p in named.items():
                zeros = torch.zeros_like(p)
                self.optimizer.state[p] = {
                    "step": torch.tensor(float(step)),
                    "exp_avg": moments["adam_m"].get(k, zeros).clone(),
                    "exp_avg_sq": moments["adam_v"].get(k, zeros).clone(),
                }
        self.training_steps = step


# --- the data -------------------------------------------------------------------------------------


def _dones(traj):
    if "terminals" in traj:
        return traj["terminals"]
    return traj["dones"]


def state_stats(trajectories, eps=DEFAULTS["state_std_eps"]):
    """experiment.py's state mean and std (+ eps) over every trajectory's observations."""
    states = np.concatenate([np.asarray(t["observations"], dtype=np.float64) for t in trajectories])
    return states.mean(0), states.std(0) + eps


def sampling(trajectories, pct_traj=1.0):
    """experiment.py's sampling set: the dataset indices of the highest-return trajectories whose
    lengths add up to at most `pct_traj` of the timesteps (at least the best one), lowest return
    first, and their probabilities (proportional to their lengths)."""
    lens = np.array([len(t["rewards"]) for t in trajectories])
    returns = np.array([np.sum(np.asarray(t["rewards"], dtype=np.float64)) for t in trajectories])
    budget = max(int(pct_traj * lens.sum()), 1)
    order = np.argsort(returns, kind="stable")
    count, total, ind = 1, lens[order[-1]], len(trajectories) - 2
    while ind >= 0 and total + lens[order[ind]] <= budget:
        total += lens[order[ind]]
        count += 1
        ind -= 1
    inds = order[-count:]
    return inds, lens[inds] / lens[inds].sum()


def get_batch(
    trajectories,
    batch_size=DEFAULTS["batch_size"],
    K=DEFAULTS["context_len"],
    rng=None,
    *,
    draws=None,
    state_mean=None,
    state_std=None,
    max_ep_len=DEFAULTS["max_ep_len"],
    scale=DEFAULTS["scale"],
    pct_traj=DEFAULTS["pct_traj"],
    action_pad=DEFAULTS["action_pad"],
):
    """experiment.py's `get_batch` (see the module docstring): a dict of `states` [B, K, S],
    `actions` [B, K, A], `rewards` [B, K, 1], `dones` [B, K], `returns_to_go` [B, K + 1, 1],
    `timesteps` [B, K] (int), `mask` [B, K], and the draws `trajectory` (dataset indices) and
    `start` [B]. `trajectories`: dicts of `observations`, `actions`, `rewards` and `terminals`
    (or `dones`); `rng`: a numpy Generator (default_rng() if None) unless `draws` gives both;
    `state_mean`, `state_std`: `state_stats(trajectories)` if None."""
    if state_mean is None or state_std is None:
        state_mean, state_std = state_stats(trajectories)
    if draws is None:
        rng = np.random.default_rng() if rng is None else rng
        inds, p = sampling(trajectories, pct_traj)
        traj = inds[rng.choice(len(inds), size=batch_size, replace=True, p=p)]
        start = np.array([rng.integers(0, len(trajectories[i]["rewards"])) for i in traj])
    else:
        traj = np.asarray(draws["trajectory"], dtype=np.int64).reshape(-1)
        start = np.asarray(draws["start"], dtype=np.int64).reshape(-1)
        if traj.size != batch_size or start.size != batch_size:
            raise ValueError(f"draws: {traj.size} trajectories, {start.size} starts for a batch of {batch_size}")
        for i, si in zip(traj, start):
            if not 0 <= i < len(trajectories) or not 0 <= si < len(trajectories[i]["rewards"]):
                raise ValueError(f"draws: start {si} of trajectory {i} is out of range")
    out = {k: [] for k in ("states", "actions", "rewards", "dones", "returns_to_go", "timesteps", "mask")}
    for i, si in zip(traj, start):
        tr = trajectories[i]
        obs = np.asarray(tr["observations"], dtype=np.float64)
        acts = np.asarray(tr["actions"], dtype=np.float64)
        rew = np.asarray(tr["rewards"], dtype=np.float64).reshape(-1)
        s = obs[si : si + K].reshape(-1, obs.shape[-1])
        tlen, pad = s.shape[0], K - s.shape[0]
        ts = np.arange(si, si + tlen)
        ts[ts >= max_ep_len] = max_ep_len - 1
        rtg = np.cumsum(rew[si:][::-1])[::-1][: tlen + 1]  # discount_cumsum(gamma=1)
        if rtg.shape[0] <= tlen:
            rtg = np.concatenate([rtg, np.zeros(1)])
        s = (np.concatenate([np.zeros((pad, s.shape[1])), s]) - state_mean) / state_std
        out["states"].append(s)
        a = acts[si : si + K].reshape(tlen, -1)
        out["actions"].append(np.concatenate([np.full((pad, a.shape[1]), action_pad), a]))
        out["rewards"].append(np.concatenate([np.zeros(pad), rew[si : si + K]])[:, None])
        d = np.asarray(_dones(tr), dtype=np.float64).reshape(-1)[si : si + K]
        out["dones"].append(np.concatenate([np.full(pad, 2.0), d]))
        out["returns_to_go"].append((np.concatenate([np.zeros(pad), rtg]) / scale)[:, None])
        out["timesteps"].append(np.concatenate([np.zeros(pad, dtype=np.int64), ts]))
        out["mask"].append(np.concatenate([np.zeros(pad), np.ones(tlen)]))
    batch = {k: np.stack(v) for k, v in out.items()}
    batch["trajectory"], batch["start"] = traj, start
    return batch


# --- evaluation -----------------------------------------------------------------------------------


def evaluate(env, model, target_return, max_ep_len=None, scale=None, seed=None, per_step=None):
    """`evaluate_episode_rtg` (mode "normal") of `model` on a Gymnasium env conditioned on
    `target_return` (raw, e.g. 3600; divided by `scale` here as experiment.py's eval_episodes
    does): (episode return, episode length). With `per_step`, the return-to-go falls by it (over
    `scale`) after each step instead of by the reward (seabo's `returns_to_go = "schedule"`)."""
    max_ep_len = model.cfg["max_ep_len"] if max_ep_len is None else max_ep_len
    scale = model.cfg["scale"] if scale is None else scale
    state, _ = env.reset(seed=seed)
    states = [np.asarray(state, dtype=np.float64)]
    actions, rtg, timesteps = [], [target_return / scale], [0]
    episode_return, episode_length = 0.0, 0
    for t in range(max_ep_len):
        actions.append(np.zeros(model.act_dim))  # the padding the prediction replaces
        action = model.act(np.stack(states), np.stack(actions), np.asarray(rtg), np.asarray(timesteps))
        actions[-1] = action
        state, reward, terminated, truncated, _ = env.step(action)
        states.append(np.asarray(state, dtype=np.float64))
        rtg.append(rtg[-1] - (reward if per_step is None else per_step) / scale)
        timesteps.append(t + 1)
        episode_return += float(reward)
        episode_length += 1
        if terminated or truncated:
            break
    return episode_return, episode_length
