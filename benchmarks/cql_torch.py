"""A PyTorch CQL(H) update transcribed from CORL's `algorithms/offline/cql.py` (tinkoff-ai/CORL:
`ContinuousCQL.train`, `_alpha_and_alpha_loss`, `_policy_loss`, `_q_loss`, `TanhGaussianPolicy`,
`ReparameterizedTanhGaussian`, `FullyConnectedQFunction`, `Scalar`), hopper defaults: the peer of
`bench_update.py --learner cql` and the reference that tests/test_cql_torch.py holds seabo-learn's
CQL update to.

The update is CORL's, in CORL's order: every forward pass at the start-of-step parameters; the
entropy temperature's Adam step, the actor's (its trained `log_std_multiplier` and
`log_std_offset` scalars included), the critics'; with `lagrange` the multiplier's step inside the
Q loss; then the Polyak step of the target critics every `target_update_period` updates. The
initialisation is CORL's too: orthogonal critics (gain sqrt 2, output 1e-2, zero biases), an actor
with PyTorch's default hidden layers and a Xavier-uniform output of gain 1e-2.

What differs from CORL, and nothing else:
- `update(..., draws=)` takes the random numbers of one update (the standard normals of each
  reparameterised sample, the uniform random actions) instead of drawing them, so that another
  implementation can be fed the same numbers; with `draws=None` torch draws them, in CORL's order.
- the width (`hidden_size`) and depths (`actor_layers`, `critic_layers`) are parameters (CORL: 256,
  an actor of 3 hidden layers, critics of `q_n_hidden_layers` = 3).
- rewards become `r * reward_scale + reward_bias` inside the update (CORL transforms the dataset
  beforehand), and the batch carries `not_done` (CORL's `1 - dones`).
- `bc_steps` is not offered (0, CORL's configuration value); actions are in [-1, 1]
  (`max_action` 1, Hopper's).

The keyword arguments are the field names of seabo-learn's `CqlConfig`.
"""

import copy
import math

import torch
import torch.nn.functional as F
from torch import nn
from torch.distributions import Normal, TanhTransform, TransformedDistribution

DEFAULTS = {
    "hidden_size": 256,
    "actor_layers": 3,
    "critic_layers": 3,
    "discount": 0.99,
    "tau": 0.005,
    "target_update_period": 1,
    "actor_lr": 3e-5,
    "critic_lr": 3e-4,
    "alpha_multiplier": 1.0,
    "auto_entropy": True,
    "target_entropy": None,
    "backup_entropy": False,
    "n_actions": 10,
    "importance_sample": True,
    "lagrange": False,
    "target_action_gap": -1.0,
    "temperature": 1.0,
    "cql_alpha": 10.0,
    "max_target_backup": False,
    "clip_diff_min": None,
    "clip_diff_max": None,
    "log_std_multiplier": 1.0,
    "log_std_offset": -1.0,
    "reward_scale": 5.0,
    "reward_bias": -1.0,
    "batch_size": 256,
    "adam_beta1": 0.9,
    "adam_beta2": 0.999,
    "adam_eps": 1e-8,
}
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
# The statistics of one update (CORL's log_dict entries that seabo-learn reports too).
STATS = (
    "policy_loss",
    "log_pi",
    "alpha",
    "alpha_loss",
    "qf1_loss",
    "qf2_loss",
    "cql_qf1_diff",
    "cql_qf2_diff",
    "alpha_prime",
    "alpha_prime_loss",
    "average_qf1",
    "average_target_q",
)


def mlp(inp, out, hidden, layers):
    """`layers` hidden ReLU layers of `hidden` units, then a linear output."""
    mods = []
    for i in range(layers):
        mods += [nn.Linear(inp if i == 0 else hidden, hidden), nn.ReLU()]
    return nn.Sequential(*mods, nn.Linear(hidden, out))


def linears(net):
    """The linear layers of an MLP, input first."""
    return [m for m in net if isinstance(m, nn.Linear)]


def init_weights(net, orthogonal):
    """CORL's `init_module_weights`."""
    if orthogonal:
        for m in linears(net)[:-1]:
            nn.init.orthogonal_(m.weight, gain=math.sqrt(2))
            nn.init.constant_(m.bias, 0.0)
        nn.init.orthogonal_(net[-1].weight, gain=1e-2)
    else:
        nn.init.xavier_uniform_(net[-1].weight, gain=1e-2)
    nn.init.constant_(net[-1].bias, 0.0)


def repeat_rows(t, n):
    """CORL's `extend_and_repeat(t, 1, n)`: sample i of row r at [r, i]."""
    return t.unsqueeze(1).repeat_interleave(n, dim=1)


def critic(net, obs, actions):
    """CORL's `FullyConnectedQFunction.forward`: [B] values, or [B, N] for [B, N, A] actions."""
    if actions.ndim == 3 and obs.ndim == 2:
        b = obs.shape[0]
        obs = repeat_rows(obs, actions.shape[1]).reshape(-1, obs.shape[-1])
        q = torch.squeeze(net(torch.cat([obs, actions.reshape(-1, actions.shape[-1])], dim=-1)), dim=-1)
        return q.reshape(b, -1)
    return torch.squeeze(net(torch.cat([obs, actions], dim=-1)), dim=-1)


def soft_update(target, source, tau):
    """CORL's `soft_update`."""
    for tp, sp in zip(target.parameters(), source.parameters()):
        tp.data.copy_((1 - tau) * tp.data + tau * sp.data)


class TorchCQL:
    """CORL's `ContinuousCQL` with its networks; `cfg`: seabo-learn `CqlConfig` fields (DEFAULTS)."""

    def __init__(self, obs_dim, act_dim, dtype=torch.float32, **cfg):
        unknown = sorted(set(cfg) - set(DEFAULTS))
        if unknown:
            raise TypeError(f"TorchCQL: unknown option(s) {unknown}; the options are {sorted(DEFAULTS)}")
        self.cfg = c = {**DEFAULTS, **cfg}
        self.obs_dim, self.act_dim, self.dtype = obs_dim, act_dim, dtype
        self.target_entropy = -float(act_dim) if c["target_entropy"] is None else c["target_entropy"]
        self.clip_min = -math.inf if c["clip_diff_min"] is None else c["clip_diff_min"]
        self.clip_max = math.inf if c["clip_diff_max"] is None else c["clip_diff_max"]
        h = c["hidden_size"]
        self.actor = mlp(obs_dim, 2 * act_dim, h, c["actor_layers"]).to(dtype)
        init_weights(self.actor, orthogonal=False)
        self.log_std_multiplier = nn.Parameter(torch.tensor(c["log_std_multiplier"], dtype=dtype))
        self.log_std_offset = nn.Parameter(torch.tensor(c["log_std_offset"], dtype=dtype))
        self.q1, self.q2 = (mlp(obs_dim + act_dim, 1, h, c["critic_layers"]).to(dtype) for _ in range(2))
        for q in (self.q1, self.q2):
            init_weights(q, orthogonal=True)
        self.target_q1, self.target_q2 = copy.deepcopy(self.q1), copy.deepcopy(self.q2)
        self.log_alpha = nn.Parameter(torch.tensor(0.0, dtype=dtype))
        self.log_alpha_prime = nn.Parameter(torch.tensor(1.0, dtype=dtype))
        self.total_it = 0
        self._optimizers()

    def _optimizers(self):
        c = self.cfg

        def adam(params, lr):
            return torch.optim.Adam(params, lr=lr, betas=(c["adam_beta1"], c["adam_beta2"]), eps=c["adam_eps"])

        self.actor_opt = adam(self.actor_params(), c["actor_lr"])
        self.q1_opt = adam(self.q1.parameters(), c["critic_lr"])
        self.q2_opt = adam(self.q2.parameters(), c["critic_lr"])
        self.alpha_opt = adam([self.log_alpha], c["actor_lr"])
        self.alpha_prime_opt = adam([self.log_alpha_prime], c["critic_lr"])

    def actor_params(self):
        """What the actor's optimiser trains (CORL's `actor.parameters()`)."""
        return [*self.actor.parameters(), self.log_std_multiplier, self.log_std_offset]

    def policy(self, obs, eps=None, repeat=None):
        """CORL's `TanhGaussianPolicy.forward`: tanh-Gaussian actions and their log densities;
        the pre-tanh sample is `mean + eps * std` (Normal.rsample's) for given standard normals."""
        if repeat is not None:
            obs = repeat_rows(obs, repeat)
        mean, log_std = torch.split(self.actor(obs), self.act_dim, dim=-1)
        log_std = self.log_std_multiplier * log_std + self.log_std_offset
        std = torch.exp(torch.clamp(log_std, LOG_STD_MIN, LOG_STD_MAX))
        dist = TransformedDistribution(Normal(mean, std), TanhTransform(cache_size=1))
        if eps is None:
            actions = dist.rsample()
        else:
            actions = dist.transforms[0](mean + eps.reshape(mean.shape) * std)
        return actions, torch.sum(dist.log_prob(actions), dim=-1)

    def _alpha_and_alpha_loss(self, obs, log_pi):
        if self.cfg["auto_entropy"]:
            alpha_loss = -(self.log_alpha * (log_pi + self.target_entropy).detach()).mean()
            return self.log_alpha.exp() * self.cfg["alpha_multiplier"], alpha_loss
        return obs.new_tensor(self.cfg["alpha_multiplier"]), obs.new_tensor(0.0)

    def _policy_loss(self, obs, new_actions, alpha, log_pi):
        q_new = torch.min(critic(self.q1, obs, new_actions), critic(self.q2, obs, new_actions))
        return (alpha * log_pi - q_new).mean()

    def _td_target(self, s2, r, not_done, alpha, eps, log):
        """The TD target of `_q_loss` (its `max_target_backup` and `backup_entropy` variants)."""
        n = self.cfg["n_actions"]
        if self.cfg["max_target_backup"]:
            a2, next_log_pi = self.policy(s2, eps, repeat=n)
            target_q, idx = torch.max(torch.min(critic(self.target_q1, s2, a2), critic(self.target_q2, s2, a2)), dim=-1)
            next_log_pi = torch.gather(next_log_pi, -1, idx.unsqueeze(-1)).squeeze(-1)
        else:
            a2, next_log_pi = self.policy(s2, eps)
            target_q = torch.min(critic(self.target_q1, s2, a2), critic(self.target_q2, s2, a2))
        if self.cfg["backup_entropy"]:
            target_q = target_q - alpha * next_log_pi
        target_q = target_q.unsqueeze(-1)
        log["average_target_q"] = target_q.mean().item()
        return (r + not_done * self.cfg["discount"] * target_q.detach()).squeeze(-1)

    def _cql_diffs(self, s, a, s2, q_pred, draws):
        """`_q_loss`'s conservative penalties: the clipped mean log-sum-exp gap of each critic."""
        c, n = self.cfg, self.cfg["n_actions"]
        b, ad = a.shape[0], a.shape[-1]
        if "random" in draws:
            random_actions = draws["random"].reshape(b, n, ad)
        else:
            random_actions = a.new_empty((b, n, ad), requires_grad=False).uniform_(-1, 1)
        cur_a, cur_lp = (t.detach() for t in self.policy(s, draws.get("current"), repeat=n))
        next_a, next_lp = (t.detach() for t in self.policy(s2, draws.get("next_repeat"), repeat=n))
        diffs = []
        for net, qp in zip((self.q1, self.q2), q_pred):
            q_rand, q_cur, q_next = (critic(net, s, x) for x in (random_actions, cur_a, next_a))
            if c["importance_sample"]:
                random_density = math.log(0.5**ad)
                cat = torch.cat([q_rand - random_density, q_next - next_lp, q_cur - cur_lp], dim=1)
            else:
                cat = torch.cat([q_rand, torch.unsqueeze(qp, 1), q_next, q_cur], dim=1)
            ood = torch.logsumexp(cat / c["temperature"], dim=1) * c["temperature"]
            diffs.append(torch.clamp(ood - qp, self.clip_min, self.clip_max).mean())
        return diffs

    def _q_loss(self, s, a, s2, r, not_done, alpha, draws, log):
        """CORL's `_q_loss` (with `lagrange`, the multiplier's Adam step inside)."""
        c = self.cfg
        q_pred = (critic(self.q1, s, a), critic(self.q2, s, a))
        td_target = self._td_target(s2, r, not_done, alpha, draws.get("next"), log)
        qf1_loss, qf2_loss = (F.mse_loss(q, td_target.detach()) for q in q_pred)
        diffs = self._cql_diffs(s, a, s2, q_pred, draws)
        if c["lagrange"]:
            alpha_prime = torch.clamp(torch.exp(self.log_alpha_prime), min=0.0, max=1000000.0)
            cql_min = [alpha_prime * c["cql_alpha"] * (d - c["target_action_gap"]) for d in diffs]
            self.alpha_prime_opt.zero_grad()
            alpha_prime_loss = (-cql_min[0] - cql_min[1]) * 0.5
            alpha_prime_loss.backward(retain_graph=True)
            self.alpha_prime_opt.step()
        else:
            cql_min = [d * c["cql_alpha"] for d in diffs]
            alpha_prime_loss, alpha_prime = s.new_tensor(0.0), s.new_tensor(0.0)
        log.update(
            qf1_loss=qf1_loss.item(),
            qf2_loss=qf2_loss.item(),
            average_qf1=q_pred[0].mean().item(),
            cql_qf1_diff=diffs[0].item(),
            cql_qf2_diff=diffs[1].item(),
            alpha_prime_loss=alpha_prime_loss.item(),
            alpha_prime=alpha_prime.item(),
        )
        return qf1_loss + qf2_loss + cql_min[0] + cql_min[1]

    def _draws(self, draws, b):
        """The given draws as tensors of this learner's dtype, their lengths checked ({}: none)."""
        if draws is None:
            return {}
        n, a = self.cfg["n_actions"], self.act_dim
        want = {"pi": b * a, "next": b * a * (n if self.cfg["max_target_backup"] else 1)}
        want.update(random=b * n * a, current=b * n * a, next_repeat=b * n * a)
        out = {}
        for k, size in want.items():
            if k not in draws:
                raise ValueError(f"draws: {k!r} is missing (give {sorted(want)})")
            out[k] = torch.as_tensor(draws[k], dtype=self.dtype).reshape(-1)
            if out[k].numel() != size:
                raise ValueError(f"draws[{k!r}] has {out[k].numel()} numbers, this batch needs {size}")
        return out

    def update(self, s, a, r, s2, not_done, draws=None):
        """One CORL `train` step on a batch (`r`, `not_done`: [B] or [B, 1]); its statistics."""
        c = self.cfg
        self.total_it += 1
        draws = self._draws(draws, s.shape[0])
        r = r.reshape(-1, 1) * c["reward_scale"] + c["reward_bias"]
        not_done = not_done.reshape(-1, 1)
        new_actions, log_pi = self.policy(s, draws.get("pi"))
        alpha, alpha_loss = self._alpha_and_alpha_loss(s, log_pi)
        policy_loss = self._policy_loss(s, new_actions, alpha, log_pi)
        log = {
            "log_pi": log_pi.mean().item(),
            "policy_loss": policy_loss.item(),
            "alpha_loss": alpha_loss.item(),
            "alpha": alpha.item(),
        }
        qf_loss = self._q_loss(s, a, s2, r, not_done, alpha, draws, log)
        if c["auto_entropy"]:
            self.alpha_opt.zero_grad()
            alpha_loss.backward()
            self.alpha_opt.step()
        self.actor_opt.zero_grad()
        policy_loss.backward()
        self.actor_opt.step()
        self.q1_opt.zero_grad()
        self.q2_opt.zero_grad()
        qf_loss.backward(retain_graph=True)
        self.q1_opt.step()
        self.q2_opt.step()
        if self.total_it % c["target_update_period"] == 0:
            soft_update(self.target_q1, self.q1, c["tau"])
            soft_update(self.target_q2, self.q2, c["tau"])
        return {k: log[k] for k in STATS}

    def _tensors(self):
        """Name -> tensor of every parameter and target (seabo's names), and the trained names."""
        named = {}
        for prefix, net in (("actor", self.actor), ("q1", self.q1), ("q2", self.q2)):
            for l, m in enumerate(linears(net)):
                named[f"{prefix}.{l}.weight"], named[f"{prefix}.{l}.bias"] = m.weight, m.bias
            if prefix == "actor":
                named["actor.log_std_multiplier"] = self.log_std_multiplier
                named["actor.log_std_offset"] = self.log_std_offset
        named["log_alpha"], named["log_alpha_prime"] = self.log_alpha, self.log_alpha_prime
        trained = list(named)
        for prefix, net in (("target_q1", self.target_q1), ("target_q2", self.target_q2)):
            for l, m in enumerate(linears(net)):
                named[f"{prefix}.{l}.weight"], named[f"{prefix}.{l}.bias"] = m.weight, m.bias
        return named, trained

    def _moments(self):
        """id(parameter) -> (exp_avg, exp_avg_sq) of every optimiser's state so far."""
        opts = (self.actor_opt, self.q1_opt, self.q2_opt, self.alpha_opt, self.alpha_prime_opt)
        return {id(p): (st["exp_avg"], st["exp_avg_sq"]) for o in opts for p, st in o.state.items()}

    def named_state(self):
        """Every tensor as {"name", "shape", "values"} (parameters, targets, then the Adam moments
        `adam_m.<name>` and `adam_v.<name>` of every trained tensor, zeros before its first step)."""
        named, trained = self._tensors()
        moments = self._moments()

        def entry(name, t):
            return {"name": name, "shape": list(t.shape) or [1], "values": t}

        out = [entry(k, t) for k, t in named.items()]
        for k in trained:
            m, v = moments.get(id(named[k]), (torch.zeros_like(named[k]),) * 2)
            out += [entry(f"adam_m.{k}", m), entry(f"adam_v.{k}", v)]
        for e in out:
            e["values"] = e["values"].detach().reshape(-1).tolist()
        return out

    def load_named_state(self, entries):
        """Sets the parameters and targets from `named_state()`-shaped entries; Adam moments must be
        zeros (the optimisers start afresh)."""
        named, _ = self._tensors()
        seen = set()
        for e in entries:
            name, values = e["name"], torch.as_tensor(e["values"], dtype=self.dtype)
            if name.startswith(("adam_m.", "adam_v.")):
                if torch.any(values != 0):
                    raise ValueError(f"{name}: Adam moments cannot be loaded (load a state before its first step)")
                continue
            if name not in named:
                raise ValueError(f"unknown tensor {name!r}; the names are {sorted(named)}")
            if values.numel() != named[name].numel():
                raise ValueError(f"{name}: {values.numel()} values for a tensor of {named[name].numel()}")
            with torch.no_grad():
                named[name].copy_(values.reshape(named[name].shape))
            seen.add(name)
        missing = sorted(set(named) - seen)
        if missing:
            raise ValueError(f"load_named_state: missing {missing}")
