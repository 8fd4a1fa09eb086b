"""A PyTorch DemoDICE update (Kim et al., ICLR 2022, *DemoDICE: Offline Imitation Learning with
Supplementary Imperfect Demonstrations*) transcribed from the authors' TensorFlow code,
geon-hyeong/imitation-dice: `demodice.py` (`DemoDICE.update`), `utils.py` (`TanhActor`, `Critic`),
`lfd_mujoco.py` (the batches `update` is fed) and `config/default_config.py` (the defaults); the
peer of `bench_update.py --learner demodice` and the reference that tests/test_demodice_torch.py
holds seabo-learn's DemoDICE update to.

The update is the authors', in their order: every loss and every gradient at the start-of-step
parameters (one persistent gradient tape in theirs), then the Adam steps of nu, the cost and the
actor. Its parts:
- the cost `c(s, a)` (2 hidden ReLU layers, a last layer without bias) is a discriminator of expert
  rows (label 1) against union rows (label 0), tfgan's `minimax_discriminator_loss` without label
  smoothing, `mean softplus(-c(expert)) + mean softplus(c(union))`, plus `cost_grad_penalty` times
  the gradient penalty `mean (|d g / d x + EPS| - 1)^2` of `g = log(1 / (sigmoid(c) + EPS2) - 1 +
  EPS2)` at 2B mixed inputs: expert with union and shuffled union with union, one uniform per row
  shared by both halves;
- nu (the same network shape over states) minimises `(1 + alpha) logsumexp(adv / (1 + alpha)) +
  (1 - discount) mean nu(s0)` with `adv = -g(c(s, a)) + discount nu(s') - nu(s)` over the union
  rows (no terminal mask: the authors have none), plus `nu_grad_penalty` times `mean |d nu / d x +
  EPS|^2` at the union states, expert-union mixtures of the states and of the next states (3B rows);
- the actor (`TanhActor`: mean clipped to [-7, 7], log std to [-5, 2]) maximises the weighted log
  density `mean w log pi(a | s)` of the union actions, `w = exp(adv / (1 + alpha))` over its batch
  mean, the log density that of `atanh(clip(a, -1 + EPS, 1 - EPS))` under the Gaussian less
  `sum log(1 - a^2 + EPS)`;
- Keras's `he_normal` initialisation (a normal truncated at 2 standard deviations, standard
  deviation `sqrt(2 / fan_in) / 0.8796`) of every weight, zero biases.

What differs from the authors, and nothing else:
- `update(batch, draws=)` takes the random numbers of one update (the cost penalty's mixing
  uniforms `mix`, the permutation `shuffle` of `tf.random.shuffle`, nu's mixing uniforms `nu_mix`)
  instead of drawing them, so that another implementation can be fed the same numbers; with
  `draws=None` torch draws them, in the authors' order, from the learner's own generator.
- Adam is PyTorch's (`torch.optim.Adam`, as seabo's): its epsilon is added to the bias-corrected
  `sqrt(v_hat)`; Keras's Adam adds it to the uncorrected `sqrt(v)`, which is PyTorch's form with
  the epsilon `eps / sqrt(1 - beta2^t)` (about 32 eps at the first step, eps after ~10^4 steps).
  The default `adam_eps` is Keras's 1e-7.
- the states come as they are (the authors normalise them by the imperfect data's mean and std +
  1e-3 first, as seabo does); the constant-zero column that `lfd_mujoco.py` appends to every state
  (`using_absorbing` False, its default) is not appended. It changes no network output, but in the
  authors' code the two gradient penalties also see the input gradient along that column (its
  first-layer weights, which only the penalties train) and it adds one to the first layers'
  fan-in at initialisation.
- the actor's two Dense heads (mean, log std) are one output layer of `2 * action_dim` rows, the
  mean's first, as seabo stores it.
- the importance weights are computed as `exp(z - max z) / mean exp(z - max z)` (`z = adv / (1 +
  alpha)`), the same numbers as the authors' `exp(z) / mean exp(z)` up to rounding, without its
  overflow when `z` exceeds ~88 (float32).
- the discrete-action actor and the absorbing-state variant are not offered; actions are in
  [-1, 1] (MuJoCo's).
- the penalties' values are computed and reported whatever their coefficients (the authors skip
  nu's when its coefficient is None).

The keyword arguments are the field names of seabo-learn's DemoDICE config (DEFAULTS; the authors'
`gamma` is `discount`, their `grad_reg_coeffs` pair is `cost_grad_penalty`, `nu_grad_penalty`).
"""

import math

import torch
import torch.nn.functional as F
from torch import nn
from torch.distributions import Normal

DEFAULTS = {
    # the cost's input: "sa" (DemoDICE's (s, a)) or "ss" (LobsDICE's (s, s'), with the authors'
    # closed-form mu, whose network then enters no loss but its own penalty: see lobsdice.py)
    "cost_key": "sa",
    "hidden_size": 256,
    "batch_size": 512,
    "critic_lr": 3e-4,
    "actor_lr": 3e-4,
    "discount": 0.99,
    "alpha": 0.1,
    "cost_grad_penalty": 0.1,
    "nu_grad_penalty": 1e-4,
    "adam_eps": 1e-7,
}
EPS = 2.0**-23  # np.finfo(np.float32).eps
EPS2 = 1e-3
MEAN_MIN, MEAN_MAX = -7.0, 7.0
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0
HE_NORMAL_TRUNCATION = 0.87962566103423978  # the std of a standard normal truncated at +-2
# The statistics of one update: the authors' info_dict and the two penalties.
STATS = (
    "cost_loss",
    "nu_loss",
    "actor_loss",
    "cost_grad_penalty",
    "nu_grad_penalty",
    "expert_nu",
    "union_nu",
    "init_nu",
    "union_adv",
)
BATCH_KEYS = (
    "observations",
    "actions",
    "next_observations",
    "expert_observations",
    "expert_actions",
    "expert_next_observations",
    "initial_observations",
)
NETS = ("cost", "nu", "actor")


def mlp(inp, out, hidden, last_bias):
    """2 hidden ReLU layers of `hidden` units, then a linear output (with or without its bias)."""
    return nn.Sequential(
        nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, out, bias=last_bias)
    )


def linears(net):
    """The linear layers of an MLP, input first."""
    return [m for m in net if isinstance(m, nn.Linear)]


def he_normal_(weight, generator):
    """Keras's `he_normal` on a [out, in] weight: truncated at 2 std, std sqrt(2 / in) / 0.8796."""
    std = math.sqrt(2.0 / weight.shape[1]) / HE_NORMAL_TRUNCATION
    nn.init.trunc_normal_(weight, 0.0, std, -2.0 * std, 2.0 * std, generator=generator)


def log_odds_cost(logits):
    """The authors' cost `log(1 / (sigmoid(c) + EPS2) - 1 + EPS2)`: about -c, the log-odds of union."""
    return torch.log(1.0 / (torch.sigmoid(logits) + EPS2) - 1.0 + EPS2)


def importance_weights(adv, alpha):
    """`exp(adv / (1 + alpha))` over its mean (mean 1), computed without overflow."""
    z = adv / (1.0 + alpha)
    w = torch.exp(z - z.max())
    return w / w.mean()


class TorchDemoDICE:
    """The authors' `DemoDICE` with its networks; `config`: seabo-learn DemoDICE fields (DEFAULTS)."""

    def __init__(self, obs_dim, action_dim, dtype=torch.float32, seed=0, **config):
        unknown = sorted(set(config) - set(DEFAULTS))
        if unknown:
            raise TypeError(f"TorchDemoDICE: unknown option(s) {unknown}; the options are {sorted(DEFAULTS)}")
        self.cfg = c = {**DEFAULTS, **config}
        self.obs_dim, self.action_dim, self.dtype = obs_dim, action_dim, dtype
        self.generator = torch.Generator().manual_seed(seed)
        h = c["hidden_size"]
        if c["cost_key"] not in ("sa", "ss"):
            raise ValueError(f"TorchDemoDICE: cost_key must be 'sa' or 'ss', got {c['cost_key']!r}")
        cost_in = 2 * obs_dim if c["cost_key"] == "ss" else obs_dim + action_dim
        self.cost = mlp(cost_in, 1, h, last_bias=False).to(dtype)
        self.nu = mlp(obs_dim, 1, h, last_bias=False).to(dtype)
        self.actor = mlp(obs_dim, 2 * action_dim, h, last_bias=True).to(dtype)
        with torch.no_grad():
            for net in (self.cost, self.nu, self.actor):
                for m in linears(net):
                    he_normal_(m.weight, self.generator)
                    if m.bias is not None:
                        m.bias.zero_()
        self.total_it = 0

        def adam(net, lr):
            return torch.optim.Adam(net.parameters(), lr=lr, betas=(0.9, 0.999), eps=c["adam_eps"])

        self.opts = {
            "cost": adam(self.cost, c["critic_lr"]),
            "nu": adam(self.nu, c["critic_lr"]),
            "actor": adam(self.actor, c["actor_lr"]),
        }

    def net(self, name):
        return {"cost": self.cost, "nu": self.nu, "actor": self.actor}[name]

    def value(self, net, x):
        """`Critic.call`: the [N] outputs of a one-output network."""
        return net(x).reshape(-1)

    def log_prob(self, obs, actions):
        """`TanhActor.get_log_prob`: [B] log densities of the given (tanh-space) actions."""
        mean, log_std = torch.split(self.actor(obs), self.action_dim, dim=-1)
        mean = torch.clamp(mean, MEAN_MIN, MEAN_MAX)
        log_std = torch.clamp(log_std, LOG_STD_MIN, LOG_STD_MAX)
        pretanh = torch.atanh(torch.clamp(actions, -1.0 + EPS, 1.0 - EPS))
        pretanh_log_prob = Normal(mean, torch.exp(log_std)).log_prob(pretanh).sum(-1)
        return pretanh_log_prob - torch.log(1.0 - actions**2 + EPS).sum(-1)

    def draw(self, b):
        """One update's random numbers from the learner's generator, in the authors' order:
        the cost penalty's uniforms, the shuffle's permutation, nu's uniforms."""
        g = self.generator
        mix = torch.rand(b, generator=g, dtype=self.dtype)
        shuffle = torch.randperm(b, generator=g)
        nu_mix = torch.rand(b, generator=g, dtype=self.dtype)
        return {"mix": mix, "shuffle": shuffle, "nu_mix": nu_mix}

    def _batch(self, batch):
        """The batch as [rows, dim] tensors of this learner's dtype, its row counts checked."""
        missing = [k for k in BATCH_KEYS if k not in batch]
        if missing:
            raise ValueError(f"batch: missing {missing} (give {list(BATCH_KEYS)})")
        out = {}
        for k in BATCH_KEYS:
            dim = self.action_dim if k.endswith("actions") else self.obs_dim
            out[k] = torch.as_tensor(batch[k], dtype=self.dtype).reshape(-1, dim)
        b = out["observations"].shape[0]
        for k in BATCH_KEYS[:-1]:
            if out[k].shape[0] != b:
                raise ValueError(f"batch[{k!r}] has {out[k].shape[0]} rows, observations {b}")
        if out["initial_observations"].shape[0] == 0:
            raise ValueError("batch: no initial_observations")
        return out

    def _draws(self, draws, b):
        """The given draws as tensors, their lengths and the permutation checked; drawn if None."""
        if draws is None:
            return self.draw(b)
        missing = [k for k in ("mix", "shuffle", "nu_mix") if k not in draws]
        if missing:
            raise ValueError(f"draws: missing {missing} (give mix, shuffle, nu_mix)")
        out = {k: torch.as_tensor(draws[k], dtype=self.dtype).reshape(-1) for k in ("mix", "nu_mix")}
        out["shuffle"] = torch.as_tensor(draws["shuffle"], dtype=torch.long).reshape(-1)
        for k, t in out.items():
            if t.numel() != b:
                raise ValueError(f"draws[{k!r}] has {t.numel()} numbers, this batch needs {b}")
        if not torch.equal(torch.sort(out["shuffle"]).values, torch.arange(b)):
            raise ValueError(f"draws['shuffle'] is not a permutation of 0..{b - 1}")
        return out

    def losses(self, batch, draws=None):
        """The three losses of `DemoDICE.update` (with their graphs) and the tensors they come from."""
        c = self.cfg
        x = self._batch(batch)
        d = self._draws(draws, x["observations"].shape[0])
        s, a, s2 = x["observations"], x["actions"], x["next_observations"]
        es, ea, es2 = x["expert_observations"], x["expert_actions"], x["expert_next_observations"]

        # the cost: a discriminator of expert rows against union rows, with its gradient penalty
        if c["cost_key"] == "ss":  # LobsDICE: the expert's state transitions
            expert_in, union_in = torch.cat([es, es2], -1), torch.cat([s, s2], -1)
        else:
            expert_in, union_in = torch.cat([es, ea], -1), torch.cat([s, a], -1)
        expert_logits, union_logits = self.value(self.cost, expert_in), self.value(self.cost, union_in)
        mix = d["mix"].unsqueeze(-1)
        mixed = torch.cat(
            [mix * expert_in + (1 - mix) * union_in, mix * union_in[d["shuffle"]] + (1 - mix) * union_in], 0
        ).requires_grad_(True)
        g_mixed = log_odds_cost(self.value(self.cost, mixed))
        (grad,) = torch.autograd.grad(g_mixed.sum(), mixed, create_graph=True)
        cost_gp = torch.mean((torch.linalg.vector_norm(grad + EPS, dim=-1) - 1.0) ** 2)
        discriminator = F.softplus(-expert_logits).mean() + F.softplus(union_logits).mean()
        cost_loss = discriminator + c["cost_grad_penalty"] * cost_gp
        union_cost = log_odds_cost(union_logits).detach()

        # nu: the log-sum-exp of the advantages, the initial states' term, its gradient penalty
        init_nu = self.value(self.nu, x["initial_observations"])
        expert_nu = self.value(self.nu, es)
        union_nu, union_next_nu = self.value(self.nu, s), self.value(self.nu, s2)
        adv = -union_cost + c["discount"] * union_next_nu - union_nu
        k = 1.0 + c["alpha"]
        nu_mix = d["nu_mix"].unsqueeze(-1)
        inter = torch.cat([s, nu_mix * es + (1 - nu_mix) * s, nu_mix * es2 + (1 - nu_mix) * s2], 0)
        inter = inter.requires_grad_(True)
        (nu_grad,) = torch.autograd.grad(self.value(self.nu, inter).sum(), inter, create_graph=True)
        nu_gp = torch.mean(torch.sum((nu_grad + EPS) ** 2, dim=-1))
        nu_loss = k * torch.logsumexp(adv / k, 0) + (1 - c["discount"]) * init_nu.mean() + c["nu_grad_penalty"] * nu_gp

        # the actor: weighted behaviour cloning of the union actions
        weights = importance_weights(adv, c["alpha"]).detach()
        log_prob = self.log_prob(s, a)
        actor_loss = -torch.mean(weights * log_prob)
        return {
            "cost_loss": cost_loss,
            "nu_loss": nu_loss,
            "actor_loss": actor_loss,
            "cost_grad_penalty": cost_gp,
            "nu_grad_penalty": nu_gp,
            "discriminator_loss": discriminator,
            "expert_nu": expert_nu.mean(),
            "union_nu": union_nu.mean(),
            "init_nu": init_nu.mean(),
            "union_adv": adv.mean(),
            "adv": adv,
            "weights": weights,
            "log_prob": log_prob,
            "union_cost": union_cost,
        }

    def update(self, batch, draws=None):
        """One `DemoDICE.update` on a batch (a dict of BATCH_KEYS, [B, dim] or flat row-major):
        every gradient at the start-of-step parameters, then Adam on nu, the cost, the actor."""
        self.total_it += 1
        out = self.losses(batch, draws)
        grads = {}
        for name, loss in (("nu", "nu_loss"), ("cost", "cost_loss"), ("actor", "actor_loss")):
            params = list(self.net(name).parameters())
            grads[name] = torch.autograd.grad(out[loss], params, retain_graph=True)
        for name in ("nu", "cost", "actor"):
            for p, g in zip(self.net(name).parameters(), grads[name]):
                p.grad = g.detach()
            self.opts[name].step()
            self.opts[name].zero_grad(set_to_none=True)
        return {k: out[k].item() for k in STATS}

    def _tensors(self):
        """Name -> parameter of every trained tensor, seabo's names ([out, in] weights)."""
        named = {}
        for prefix in NETS:
            for l, m in enumerate(linears(self.net(prefix))):
                named[f"{prefix}.{l}.weight"] = m.weight
                if m.bias is not None:
                    named[f"{prefix}.{l}.bias"] = m.bias
        return named

    def _moments(self):
        """id(parameter) -> (exp_avg, exp_avg_sq) of every optimiser's state so far."""
        return {id(p): (st["exp_avg"], st["exp_avg_sq"]) for o in self.opts.values() for p, st in o.state.items() if st}

    def named_state(self):
        """Every tensor as {"name", "shape", "values"}: the parameters, then the Adam moments
        `adam_m.<name>` and `adam_v.<name>` of each (PyTorch's exp_avg, exp_avg_sq; zeros before
        the first step)."""
        named = self._tensors()
        moments = self._moments()

        def entry(name, t):
            return {"name": name, "shape": list(t.shape), "values": t.detach().reshape(-1).tolist()}

        out = [entry(k, t) for k, t in named.items()]
        for k, t in named.items():
            m, v = moments.get(id(t), (torch.zeros_like(t),) * 2)
            out += [entry(f"adam_m.{k}", m), entry(f"adam_v.{k}", v)]
        return out

    def load_state(self, entries, step=0):
        """Sets every parameter from `named_state()`-shaped entries and, where given, the Adam
        moments, with `step` updates taken before (Adam's bias correction); at step 0 the moments
        must be zeros."""
        named = self._tensors()
        params, moments = {}, {"adam_m": {}, "adam_v": {}}
        for e in entries:
            name, values = e["name"], torch.as_tensor(e["values"], dtype=self.dtype)
            kind, _, base = name.partition(".") if name.startswith("adam_") else ("", "", name)
            if base not in named or (kind and kind not in moments):
                raise ValueError(f"unknown tensor {name!r}; the parameters are {sorted(named)}")
            if values.numel() != named[base].numel():
                raise ValueError(f"{name}: {values.numel()} values for a tensor of {named[base].numel()}")
            values = values.reshape(named[base].shape)
            (moments[kind] if kind else params)[base] = values
        missing = sorted(set(named) - set(params))
        if missing:
            raise ValueError(f"load_state: missing {missing}")
        if step == 0 and any(torch.any(v != 0) for m in moments.values() for v in m.values()):
            raise ValueError("load_state: non-zero Adam moments at step 0")
        with torch.no_grad():
            for k, v in params.items():
                named[k].copy_(v)
        for name, opt in self.opts.items():
            opt.state.clear()
            if step == 0:
                continue
            for p in self.net(name).parameters():
                k = next(n for n, t in named.items() if t is p)
                zeros = torch.zeros_like(p)
                opt.state[p] = {
                    "step": torch.tensor(float(step)),
                    "exp_avg": moments["adam_m"].get(k, zeros).clone(),
                    "exp_avg_sq": moments["adam_v"].get(k, zeros).clone(),
                }
        self.total_it = step

    load_named_state = load_state
