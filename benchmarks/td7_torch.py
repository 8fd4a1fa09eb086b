"""A PyTorch TD7 update (Fujimoto, Chang, Smith, Gu, Precup and Meger, NeurIPS 2023, *For SALE:
State-Action Representation Learning for Deep Reinforcement Learning*) in its offline form,
transcribed from the authors' code, sfujim/TD7: `TD7.py` (`Hyperparameters`, `AvgL1Norm`,
`LAP_huber`, `Actor`, `Encoder`, `Critic`, `Agent.train`, `Agent.select_action`), `buffer.py`
(`LAP`: `load_D4RL`, `sample`, `update_priority`) and `main.py` (`--offline`: `Agent(...,
offline=True)`, checkpoints off, `train_offline` calling `Agent.train` once per step); the peer of
`bench_update.py --learner td7` and the reference that tests/test_td7_torch.py holds seabo-learn's
TD7 update to.

The update is the authors' `Agent.train`, in their order:
- the encoder (SALE): `zs = AvgL1Norm(zs3(elu(zs2(elu(zs1(s))))))`, `zsa = zsa3(elu(zsa2(elu(
  zsa1([zs, a])))))`, trained by `mse(zsa(zs(s), a), zs(s'))` (the target `zs(s')` without
  gradient, at the start-of-step encoder), one Adam step;
- the critic target, without gradient: the next action `clamp(actor_target(s', zs_t(s')) +
  noise, -1, 1)` with the clipped target policy noise, the twin target critic at the fixed target
  encoder's embeddings (`fixed_encoder_target`), `y = r + not_done * discount * clamp(min(Q1', Q2'),
  min_target, max_target)`; then the running `max = max(max, max y)`, `min = min(min, min y)`;
- the critic (two heads, each `q3(elu(q2(elu(q1([AvgL1Norm(q01([s, a])), zsa, zs])))))` at the
  fixed encoder's `zsa`, `zs`) trained by `LAP_huber(|Q - y|)`: per element `0.5 x^2` below
  `min_priority`, `min_priority * x` above, summed over the two heads, averaged over the rows;
  one Adam step over both heads;
- the LAP priorities of the batch's rows, `max(|Q1 - y|, |Q2 - y|)` (at the critic before its
  step) clamped below at `min_priority`, to the power `lap_alpha`;
- every `policy_freq`-th step the actor (`tanh(l3(relu(l2(relu(l1([AvgL1Norm(l0(s)), zs]))))))`
  at the fixed encoder's `zs`): `-Q.mean() + lmbda * |Q|.mean().detach() * mse(pi, a)` with `Q`
  both heads of the critic just stepped at `(s, pi, zsa(zs, pi))` (the offline term of
  `offline=True`), one Adam step;
- every `target_update_rate`-th step the hard copies `actor_target <- actor`, `critic_target <-
  critic`, `fixed_encoder_target <- fixed_encoder`, `fixed_encoder <- encoder` (in that order: the
  target takes the fixed encoder of before the copy) and `max_target <- max`, `min_target <- min`.
The value clip starts at `max = -1e8, min = 1e8, max_target = min_target = 0`: the first
`target_update_rate` targets are the rewards alone. PyTorch's default `nn.Linear` initialisation;
every copy (targets, fixed encoders) starts equal to its network. The deterministic action is
`actor(s, fixed_encoder.zs(s))` (`select_action` without exploration or checkpoint).

What differs from the authors, and nothing else:
- `update(batch, draws=)` takes the batch (the authors' `replay_buffer.sample()`, which the
  caller now draws: tests/test_td7_torch.py, benchmarks/td7_reference.py with the authors' LAP
  sampling) and the target policy noise of one update, already clipped (`draws["noise"]` =
  `clamp(policy_noise * randn, -noise_clip, noise_clip)`, [B, A]), so that another implementation
  can be fed the same numbers; with `draws=None` torch draws it from the learner's own generator
  (the authors': `torch.randn_like`, the global one). It returns the new priorities of the batch's
  rows instead of writing them into a buffer (`update_priority`); the buffer's `max_priority` and
  `reset_max_priority` are not kept: offline they set nothing that is read (only `add` reads
  `max_priority`).
- one width `hidden_size` for the encoder, the critic and the actor (the authors' `enc_hdim`,
  `critic_hdim`, `actor_hdim`, all 256); the Adam settings are parameters (the authors': PyTorch's
  defaults, betas (0.9, 0.999), eps 1e-8); the activations are the authors' (ELU for the encoder
  and the critic, ReLU for the actor) and not parameters.
- the networks' initialisation draws from `torch.manual_seed(seed)` in a forked RNG (the global
  generator is left as it was).
- the checkpoints (`maybe_train_and_checkpoint`, `checkpoint_actor`), the exploration noise and
  the online loop are not offered: `main.py` turns checkpoints off offline and acts with
  `use_checkpoint=False`. Actions are in [-1, 1] (`max_action` 1; `load_D4RL` stores the dataset's
  actions unscaled).
- `prioritized` is read by the trainer (benchmarks/td7_reference.py: LAP sampling or uniform);
  the update is the same either way, as the authors' is.

The keyword arguments are the field names of seabo-learn's `Td7Config` (DEFAULTS): the authors'
`target_policy_noise` is `policy_noise`, their `alpha` is `lap_alpha`; `normalize_states`,
`state_std_eps` and `backend` belong to seabo's trainer and are accepted and ignored here.
"""

import copy

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

DEFAULTS = {
    "hidden_size": 256,
    "zs_dim": 256,
    "batch_size": 256,
    "discount": 0.99,
    "target_update_rate": 250,
    "policy_noise": 0.2,
    "noise_clip": 0.5,
    "policy_freq": 2,
    "lap_alpha": 0.4,
    "min_priority": 1.0,
    "prioritized": True,
    "lmbda": 0.1,
    "encoder_lr": 3e-4,
    "critic_lr": 3e-4,
    "actor_lr": 3e-4,
    "adam_beta1": 0.9,
    "adam_beta2": 0.999,
    "adam_eps": 1e-8,
    # the trainer's: accepted, not read
    "normalize_states": False,
    "state_std_eps": 1e-3,
    "backend": None,
}
# The statistics of one update; the last three are those of the latest actor update (0.0 before
# the first).
STATS = ("encoder_loss", "critic_loss", "q_mean", "priority_mean", "actor_loss", "bc_loss", "lambda")
ACTOR_STATS = ("actor_loss", "bc_loss", "lambda")
BATCH_KEYS = ("observations", "actions", "rewards", "next_observations", "not_done")
# [max, min, max_target, min_target] before any update (`Agent.__init__`)
INITIAL_VALUE_CLIP = (-1e8, 1e8, 0.0, 0.0)


def avg_l1_norm(x, eps=1e-8):
    """The authors' `AvgL1Norm`: `x` over the mean of its absolute values along the last axis
    (at least `eps`)."""
    return x / x.abs().mean(-1, keepdim=True).clamp(min=eps)


def lap_huber(x, min_priority=1.0):
    """The authors' `LAP_huber` of [B, 2] absolute TD errors: `0.5 x^2` below `min_priority`,
    `min_priority * x` from it on, summed over the heads, averaged over the rows."""
    return torch.where(x < min_priority, 0.5 * x.pow(2), min_priority * x).sum(1).mean()


class Actor(nn.Module):
    """The authors' `Actor`."""

    def __init__(self, state_dim, action_dim, zs_dim=256, hdim=256, activ=F.relu):
        super().__init__()
        self.activ = activ
        self.l0 = nn.Linear(state_dim, hdim)
        self.l1 = nn.Linear(zs_dim + hdim, hdim)
        self.l2 = nn.Linear(hdim, hdim)
        self.l3 = nn.Linear(hdim, action_dim)

    def forward(self, state, zs):
        a = avg_l1_norm(self.l0(state))
        a = torch.cat([a, zs], 1)
        a = self.activ(self.l1(a))
        a = self.activ(self.l2(a))
        return torch.tanh(self.l3(a))


class Encoder(nn.Module):
    """The authors' `Encoder` (SALE's state and state-action embeddings)."""

    def __init__(self, state_dim, action_dim, zs_dim=256, hdim=256, activ=F.elu):
        super().__init__()
        self.activ = activ
        self.zs1 = nn.Linear(state_dim, hdim)
        self.zs2 = nn.Linear(hdim, hdim)
        self.zs3 = nn.Linear(hdim, zs_dim)
        self.zsa1 = nn.Linear(zs_dim + action_dim, hdim)
        self.zsa2 = nn.Linear(hdim, hdim)
        self.zsa3 = nn.Linear(hdim, zs_dim)

    def zs(self, state):
        zs = self.activ(self.zs1(state))
        zs = self.activ(self.zs2(zs))
        return avg_l1_norm(self.zs3(zs))

    def zsa(self, zs, action):
        zsa = self.activ(self.zsa1(torch.cat([zs, action], 1)))
        zsa = self.activ(self.zsa2(zsa))
        return self.zsa3(zsa)


class Critic(nn.Module):
    """The authors' `Critic`: two heads, [B, 2] values."""

    def __init__(self, state_dim, action_dim, zs_dim=256, hdim=256, activ=F.elu):
        super().__init__()
        self.activ = activ
        self.q01 = nn.Linear(state_dim + action_dim, hdim)
        self.q1 = nn.Linear(2 * zs_dim + hdim, hdim)
        self.q2 = nn.Linear(hdim, hdim)
        self.q3 = nn.Linear(hdim, 1)
        self.q02 = nn.Linear(state_dim + action_dim, hdim)
        self.q4 = nn.Linear(2 * zs_dim + hdim, hdim)
        self.q5 = nn.Linear(hdim, hdim)
        self.q6 = nn.Linear(hdim, 1)

    def forward(self, state, action, zsa, zs):
        sa = torch.cat([state, action], 1)
        embeddings = torch.cat([zsa, zs], 1)
        q1 = avg_l1_norm(self.q01(sa))
        q1 = torch.cat([q1, embeddings], 1)
        q1 = self.activ(self.q1(q1))
        q1 = self.activ(self.q2(q1))
        q1 = self.q3(q1)
        q2 = avg_l1_norm(self.q02(sa))
        q2 = torch.cat([q2, embeddings], 1)
        q2 = self.activ(self.q4(q2))
        q2 = self.activ(self.q5(q2))
        q2 = self.q6(q2)
        return torch.cat([q1, q2], 1)


def encoder_layers(enc):
    """seabo's layer names of an `Encoder`: `zs.{0,1,2}`, `zsa.{0,1,2}`."""
    return {
        "zs.0": enc.zs1,
        "zs.1": enc.zs2,
        "zs.2": enc.zs3,
        "zsa.0": enc.zsa1,
        "zsa.1": enc.zsa2,
        "zsa.2": enc.zsa3,
    }


def actor_layers(actor):
    return {"0": actor.l0, "1": actor.l1, "2": actor.l2, "3": actor.l3}


def critic_layers(critic):
    """seabo's two critics of the authors' one module: `q1` = (q01, q1, q2, q3), `q2` = (q02, q4,
    q5, q6)."""
    return (
        {"0": critic.q01, "1": critic.q1, "2": critic.q2, "3": critic.q3},
        {"0": critic.q02, "1": critic.q4, "2": critic.q5, "3": critic.q6},
    )


class TorchTD7:
    """The authors' offline `TD7.Agent` with its networks; `config`: seabo-learn `Td7Config` fields
    (DEFAULTS)."""

    def __init__(self, obs_dim, action_dim, dtype=torch.float32, seed=0, **config):
        unknown = sorted(set(config) - set(DEFAULTS))
        if unknown:
            raise TypeError(f"TorchTD7: unknown option(s) {unknown}; the options are {sorted(DEFAULTS)}")
        self.cfg = c = {**DEFAULTS, **config}
        self.obs_dim, self.action_dim, self.dtype = obs_dim, action_dim, dtype
        self.generator = torch.Generator().manual_seed(seed)
        h, z = c["hidden_size"], c["zs_dim"]
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.actor = Actor(obs_dim, action_dim, z, h).to(dtype)
            self.critic = Critic(obs_dim, action_dim, z, h).to(dtype)
            self.encoder = Encoder(obs_dim, action_dim, z, h).to(dtype)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_target = copy.deepcopy(self.critic)
        self.fixed_encoder = copy.deepcopy(self.encoder)
        self.fixed_encoder_target = copy.deepcopy(self.encoder)

        def adam(net, lr):
            betas = (c["adam_beta1"], c["adam_beta2"])
            return torch.optim.Adam(net.parameters(), lr=lr, betas=betas, eps=c["adam_eps"])

        self.actor_optimizer = adam(self.actor, c["actor_lr"])
        self.critic_optimizer = adam(self.critic, c["critic_lr"])
        self.encoder_optimizer = adam(self.encoder, c["encoder_lr"])
        self.training_steps = 0
        self.max, self.min, self.max_target, self.min_target = INITIAL_VALUE_CLIP
        self.actor_stats = dict.fromkeys(ACTOR_STATS, 0.0)

    # --- acting -----------------------------------------------------------------------------------

    def act(self, obs):
        """The deterministic actions of [N, obs_dim] observations: `actor(s, fixed_encoder.zs(s))`."""
        with torch.no_grad():
            s = torch.as_tensor(obs, dtype=self.dtype).reshape(-1, self.obs_dim)
            return self.actor(s, self.fixed_encoder.zs(s))

    # --- one update -------------------------------------------------------------------------------

    def draw(self, b):
        """One update's target policy noise from the learner's generator, clipped."""
        c = self.cfg
        eps = torch.randn(b, self.action_dim, generator=self.generator, dtype=self.dtype)
        return {"noise": (eps * c["policy_noise"]).clamp(-c["noise_clip"], c["noise_clip"])}

    def _batch(self, batch):
        """The batch as [B, dim] tensors of this learner's dtype (rewards, not_done: [B, 1])."""
        missing = [k for k in BATCH_KEYS if k not in batch]
        if missing:
            raise ValueError(f"batch: missing {missing} (give {list(BATCH_KEYS)})")
        dims = {"observations": self.obs_dim, "next_observations": self.obs_dim, "actions": self.action_dim}
        out = {k: torch.as_tensor(batch[k], dtype=self.dtype).reshape(-1, dims.get(k, 1)) for k in BATCH_KEYS}
        b = out["observations"].shape[0]
        for k, t in out.items():
            if t.shape[0] != b:
                raise ValueError(f"batch[{k!r}] has {t.shape[0]} rows, observations {b}")
        return out

    def _draws(self, draws, b):
        if draws is None:
            return self.draw(b)
        if "noise" not in draws:
            raise ValueError("draws: give 'noise', the clipped target policy noise [B, action_dim]")
        noise = torch.as_tensor(draws["noise"], dtype=self.dtype)
        if noise.numel() != b * self.action_dim:
            raise ValueError(f"draws['noise'] has {noise.numel()} numbers, this batch needs {b * self.action_dim}")
        return {"noise": noise.reshape(b, self.action_dim)}

    def update(self, batch, draws=None):
        """One `Agent.train` on a batch (a dict of BATCH_KEYS, [B, dim] or flat row-major): its
        statistics (STATS) and the new priorities of the batch's rows (a float array of B)."""
        c = self.cfg
        x = self._batch(batch)
        state, action, next_state = x["observations"], x["actions"], x["next_observations"]
        reward, not_done = x["rewards"], x["not_done"]
        noise = self._draws(draws, state.shape[0])["noise"]
        self.training_steps += 1

        # Update Encoder
        with torch.no_grad():
            next_zs = self.encoder.zs(next_state)
        zs = self.encoder.zs(state)
        pred_zs = self.encoder.zsa(zs, action)
        encoder_loss = F.mse_loss(pred_zs, next_zs)
        self.encoder_optimizer.zero_grad()
        encoder_loss.backward()
        self.encoder_optimizer.step()

        # Update Critic
        with torch.no_grad():
            fixed_target_zs = self.fixed_encoder_target.zs(next_state)
            next_action = (self.actor_target(next_state, fixed_target_zs) + noise).clamp(-1, 1)
            fixed_target_zsa = self.fixed_encoder_target.zsa(fixed_target_zs, next_action)
            q_target = self.critic_target(next_state, next_action, fixed_target_zsa, fixed_target_zs)
            q_target = q_target.min(1, keepdim=True)[0]
            q_target = reward + not_done * c["discount"] * q_target.clamp(self.min_target, self.max_target)
            self.max = max(self.max, float(q_target.max()))
            self.min = min(self.min, float(q_target.min()))
            fixed_zs = self.fixed_encoder.zs(state)
            fixed_zsa = self.fixed_encoder.zsa(fixed_zs, action)
        q = self.critic(state, action, fixed_zsa, fixed_zs)
        td_loss = (q - q_target).abs()
        critic_loss = lap_huber(td_loss, c["min_priority"])
        q_mean = q.mean().item()
        self.critic_optimizer.zero_grad()
        critic_loss.backward()
        self.critic_optimizer.step()

        # Update LAP
        priority = td_loss.max(1)[0].clamp(min=c["min_priority"]).pow(c["lap_alpha"]).detach()

        # Update Actor
        if self.training_steps % c["policy_freq"] == 0:
            actor = self.actor(state, fixed_zs)
            fixed_zsa = self.fixed_encoder.zsa(fixed_zs, actor)
            q = self.critic(state, actor, fixed_zsa, fixed_zs)
            bc_loss = F.mse_loss(actor, action)
            lmbda = c["lmbda"] * q.abs().mean().detach()
            actor_loss = -q.mean() + lmbda * bc_loss
            self.actor_optimizer.zero_grad()
            actor_loss.backward()
            self.actor_optimizer.step()
            self.actor_stats = {"actor_loss": actor_loss.item(), "bc_loss": bc_loss.item(), "lambda": lmbda.item()}

        # Update Iteration
        if self.training_steps % c["target_update_rate"] == 0:
            self.actor_target.load_state_dict(self.actor.state_dict())
            self.critic_target.load_state_dict(self.critic.state_dict())
            self.fixed_encoder_target.load_state_dict(self.fixed_encoder.state_dict())
            self.fixed_encoder.load_state_dict(self.encoder.state_dict())
            self.max_target = self.max
            self.min_target = self.min

        stats = {
            "encoder_loss": encoder_loss.item(),
            "critic_loss": critic_loss.item(),
            "q_mean": q_mean,
            "priority_mean": priority.mean().item(),
            **self.actor_stats,
        }
        return stats, priority.numpy().astype(np.float64)

    # --- state ------------------------------------------------------------------------------------

    def _layers(self):
        """prefix -> {layer name: nn.Linear} of every network and copy, seabo's names."""
        q1, q2 = critic_layers(self.critic)
        tq1, tq2 = critic_layers(self.critic_target)
        return {
            "encoder": encoder_layers(self.encoder),
            "fixed_encoder": encoder_layers(self.fixed_encoder),
            "fixed_encoder_target": encoder_layers(self.fixed_encoder_target),
            "actor": actor_layers(self.actor),
            "target_actor": actor_layers(self.actor_target),
            "q1": q1,
            "q2": q2,
            "target_q1": tq1,
            "target_q2": tq2,
        }

    def _tensors(self):
        """Name -> parameter of every network and copy ([out, in] weights)."""
        named = {}
        for prefix, layers in self._layers().items():
            for name, m in layers.items():
                named[f"{prefix}.{name}.weight"], named[f"{prefix}.{name}.bias"] = m.weight, m.bias
        return named

    TRAINED = ("encoder", "actor", "q1", "q2")

    def _optimizer(self, prefix):
        return {
            "encoder": self.encoder_optimizer,
            "actor": self.actor_optimizer,
            "q1": self.critic_optimizer,
            "q2": self.critic_optimizer,
        }[prefix]

    def adam_steps(self, prefix, step=None):
        """The Adam steps of `prefix`'s optimiser after `step` updates (the learner's by default):
        the encoder's and the critics' `step`, the actor's `step // policy_freq`."""
        step = self.training_steps if step is None else step
        return step // self.cfg["policy_freq"] if prefix == "actor" else step

    def optimizer_steps(self):
        """The step count each Adam holds now (its parameters' largest; 0 before the first)."""
        opts = {"encoder": self.encoder_optimizer, "critic": self.critic_optimizer, "actor": self.actor_optimizer}
        return {k: int(max((float(st["step"]) for st in o.state.values() if st), default=0)) for k, o in opts.items()}

    def value_clip(self):
        """[max, min, max_target, min_target]."""
        return [float(self.max), float(self.min), float(self.max_target), float(self.min_target)]

    def named_state(self):
        """Every tensor as {"name", "shape", "values"}: the networks and copies, the Adam moments
        `adam_m.<name>` and `adam_v.<name>` of the encoder, the actor and the critics (PyTorch's
        exp_avg, exp_avg_sq; zeros before the first step), then `value_clip`."""
        named = self._tensors()

        def entry(name, t):
            return {"name": name, "shape": list(t.shape), "values": t.detach().reshape(-1).tolist()}

        out = [entry(k, t) for k, t in named.items()]
        for kind, key in (("adam_m", "exp_avg"), ("adam_v", "exp_avg_sq")):
            for k, t in named.items():
                if k.split(".")[0] in self.TRAINED:
                    st = self._optimizer(k.split(".")[0]).state.get(t)
                    out.append(entry(f"{kind}.{k}", st[key] if st else torch.zeros_like(t)))
        out.append({"name": "value_clip", "shape": [4], "values": self.value_clip()})
        return out

    def load_state(self, entries, step=0):
        """Sets every tensor from `named_state()`-shaped entries (the Adam moments where given,
        zeros otherwise) with `step` updates done: the next update is step + 1, each Adam resumes
        at its own count (`adam_steps`); moments of an optimiser that has not stepped must be zeros.
        The actor statistics start again at 0.0."""
        named = self._tensors()
        params, moments, clip = {}, {"adam_m": {}, "adam_v": {}}, None
        for e in entries:
            name, values = e["name"], torch.as_tensor(np.asarray(e["values"]), dtype=self.dtype).reshape(-1)
            if name == "value_clip":
                if values.numel() != 4:
                    raise ValueError(f"value_clip: {values.numel()} values, want 4 (max, min, max_target, min_target)")
                clip = [float(v) for v in values]
                continue
            kind, _, base = name.partition(".") if name.startswith("adam_") else ("", "", name)
            trained = base.split(".")[0] in self.TRAINED
            if base not in named or (kind and (kind not in moments or not trained)):
                raise ValueError(f"unknown tensor {name!r}; the parameters are {sorted(named)}")
            if values.numel() != named[base].numel():
                raise ValueError(f"{name}: {values.numel()} values for a tensor of {named[base].numel()}")
            (moments[kind] if kind else params)[base] = values.reshape(named[base].shape)
        missing = sorted(set(named) - set(params)) + ([] if clip is not None else ["value_clip"])
        if missing:
            raise ValueError(f"load_state: missing {missing}")
        for kind in moments.values():
            for k, v in kind.items():
                if self.adam_steps(k.split(".")[0], step) == 0 and torch.any(v != 0):
                    raise ValueError(f"load_state: non-zero Adam moments of {k} at step {step} (no Adam step yet)")
        with torch.no_grad():
            for k, v in params.items():
                named[k].copy_(v)
        for opt in (self.encoder_optimizer, self.actor_optimizer, self.critic_optimizer):
            opt.state.clear()
        for k, p in named.items():
            prefix = k.split(".")[0]
            n = self.adam_steps(prefix, step)
            if prefix not in self.TRAINED or n == 0:
                continue
            zeros = torch.zeros_like(p)
            self._optimizer(prefix).state[p] = {
                "step": torch.tensor(float(n)),
                "exp_avg": moments["adam_m"].get(k, zeros).clone(),
                "exp_avg_sq": moments["adam_v"].get(k, zeros).clone(),
            }
        self.max, self.min, self.max_target, self.min_target = clip
        self.training_steps = step
        self.actor_stats = dict.fromkeys(ACTOR_STATS, 0.0)

    load_named_state = load_state
