"""A PyTorch SMODICE update (Ma, Shi, Jayaraman and Bastani, ICML 2022, *Versatile Offline
Imitation from Observations and Examples via Regularized State-Occupancy Matching*) in the
authors' state-only setting, transcribed from their code, JasonMa2016/SMODICE:
`smodice_pytorch.py` (`SMODICE.train_step`, `v_loss`, `policy_loss`, `step`),
`discriminator_pytorch.py` (`Discriminator_SA` with `action_dim` 0: its `forward`,
`compute_grad_pen`, one minibatch of `update`, `predict_reward`), `networks_pytorch.py`
(`ValueNetwork`, `TanhNormalPolicy`, `weights_init_`), `run_oil_observations.py` (the
discriminator's training, the rewards of each minibatch, `target_entropy`) and
`configs/oil_observations_default.py` (the defaults: `state` True, `f` "kl"); the peer of
`bench_update.py --learner smodice` and the reference that tests/test_smodice_torch.py holds
seabo-learn's SMODICE update to.

The discriminator (`Discriminator_SA` of states: `state_trunk` Linear + Tanh, then `trunk`
Linear + Tanh, Linear to one logit; PyTorch's default initialisation) is trained before the
updates, one `disc_step` per minibatch of `Discriminator_SA.update`: `BCE-with-logits(d(expert),
1) + BCE-with-logits(d(data), 0) + disc_grad_penalty * mean (|d d(x) / d x|_2 - 1)^2` at `x =
mix * expert + (1 - mix) * data` (one uniform per row), the data minibatch truncated to the
expert's rows, one Adam step of `trunk.parameters()` only, as the authors' optimiser holds: the
first layer (`state_trunk`) keeps its initial weights.

The update is the authors' `train_step`, in their order: the reward of each row is the
discriminator's `log(D / (1 - D))` at its state (no gradient); `e_v = reward + not_done *
discount * V(s') - V(s)` (`not_done` the authors' `1 - terminal`); the value's loss `mean((1 -
discount) V(s0) + log mean exp(e_v))` (`f` "kl"; "chi": `mean(0.5 e_v^2 + e_v)` for the second
term); the weights `w_e = exp(e_v)` ("chi": `relu(e_v + 1)`), held; the policy's loss `-mean(w_e
log pi(a | s)) + ent_coeff * mean log pi(a~ | s)` at the data actions `a` and actions `a~ =
tanh(mean + std * noise)` sampled with `rsample`, `ent_coeff = exp(log_ent_coeff)` (from 1); the
coefficient's loss `mean(-log_ent_coeff * (log pi(a~ | s) + target_entropy))`, its factor held,
`target_entropy` `-action_dim` when None. Then the Adam steps of the value (PyTorch's coupled
`weight_decay` `v_l2_reg`: the gradient plus `v_l2_reg` times every value parameter), the policy
and the coefficient, each on its own loss, every gradient at the start-of-step parameters (the
coefficient's `zero_grad` before its backward drops the policy loss's gradient into it). With
`entropy_constraint` off, no entropy term, no coefficient and no step of it. The networks: the
value and the policy (`TanhNormalPolicy`: ReLU `linear1`, `linear2`, heads `mean_linear` and
`log_std_linear`, the mean clamped to `[-mean_clip, mean_clip]`, the log std to `[log_std_min,
log_std_max]`; `log pi(a | s)` that of `atanh(clamp(a, -1 + 1e-6, 1 - 1e-6))` under the Gaussian
less `sum log(1 - a^2 + 1e-6)`) are ReLU MLPs of two hidden layers, Xavier-uniform weights (gain
1) and zero biases (`weights_init_`). The deterministic action is `tanh(clamp(mean))`
(`deterministic_action`).

What differs from the authors, and nothing else:
- `update(batch, draws=)` takes the batch (the authors' `_sample_minibatch`, which the caller
  draws) and the standard normals of one update's `rsample` (`draws["noise"]`, [B, action_dim]:
  `a~ = tanh(mean + std * noise)`, the numbers `Normal.rsample` draws), and `disc_step(expert,
  data, mix=)` the mixing uniforms of its gradient penalty (`compute_grad_pen`'s `torch.rand(n,
  1)`), so that another implementation can be fed the same numbers; with None torch draws them
  from the learner's own generator (the authors': the global one).
- the reward is the discriminator's logit `d` itself, which `log(sigmoid(d)) - log(1 -
  sigmoid(d))` equals: the authors' form loses digits from d about 15 and is inf from about 17 in
  float32 (`1 - sigmoid(d)` rounds to 0).
- the discriminator's `action_trunk` (built by `Discriminator_SA` whatever `action_dim`, read only
  with actions) is not built; the discriminator's width is its own field `disc_hidden_size` (the
  authors': `hidden_sizes[0]`, the value's and the policy's width), and its minibatch size (the
  DataLoaders' 256), learning rate (3e-4) and penalty weight (`lambda_`, 10) are fields
  (`disc_batch_size`, `disc_lr`, `disc_grad_penalty`) with the authors' values as defaults; its
  Adam keeps PyTorch's other defaults (betas (0.9, 0.999), eps 1e-8).
- the Adam settings of the value, the policy and the coefficient are fields (`adam_beta1`,
  `adam_beta2`, `adam_eps`; the authors': PyTorch's defaults, the values of DEFAULTS).
- the networks' initialisation draws from `torch.manual_seed(seed)` in a forked RNG, the
  discriminator, the value and the policy in turn (the authors' come from the global generator,
  the discriminator's training drawing between the discriminator's and the others').
- training the discriminator is the caller's (the authors' `disc_iterations` passes over two
  DataLoaders: benchmarks/smodice_reference.py): `disc_step` is one minibatch of it; the states
  come normalised (the authors' `standardize_obs`: the caller's too); absorbing states
  (`absorbing_state`) are not offered (seabo leaves them out); nor are actions in the
  discriminator's input (`state` False), the `disc_type` ablations ("bc", "zero"), the mixture
  policy or action rescaling (actions are in [-1, 1], the authors' `action_space` None).
- `update` returns its statistics as floats: `w_e` the weights' mean (the authors return the
  tensor and average it when logging), and `reward_mean` the mean reward of the batch, which the
  authors do not report.
- with `entropy_constraint` off the coefficient is kept, never stepped, so that the state holds
  the same tensors either way (the authors create none).
- `dtype` float64 is offered (the authors': float32); the atanh clip's bound is then the float32
  number `1 - 1e-6` rounds to (0.99999898672...), the bound the authors' float32 clamp applies.
- the policy's two heads (mean, log std) are one output layer of `2 * action_dim` rows in the
  state (`named_state`, `load_state`), the mean's first, as seabo stores it.

The keyword arguments are the field names of seabo-learn's SMODICE config (DEFAULTS): the authors'
`gamma` is `discount`, `f` is `divergence`, `mean_range` and `logstd_range` are `mean_clip`,
`log_std_min`, `log_std_max`, `use_policy_entropy_constraint` is `entropy_constraint`; their
`actor_lr` (3e-5) is read by nothing in their code and is not a field; `disc_steps` is the
trainer's (the number of `disc_step` calls before the updates) and `normalize_states`,
`state_std_eps` and `backend` belong to seabo's trainer: accepted and ignored here.
"""

import numpy as np
import torch
import torch.nn.functional as F
from torch import autograd, nn
from torch.distributions import Normal

DEFAULTS = {
    "hidden_size": 256,
    "batch_size": 512,
    "lr": 3e-4,
    "discount": 0.99,
    "divergence": "kl",
    "v_l2_reg": 1e-4,
    "mean_clip": 7.24,
    "log_std_min": -5.0,
    "log_std_max": 2.0,
    "entropy_constraint": True,
    "target_entropy": None,
    "adam_beta1": 0.9,
    "adam_beta2": 0.999,
    "adam_eps": 1e-8,
    "disc_hidden_size": 256,
    "disc_steps": 4000,
    "disc_batch_size": 256,
    "disc_lr": 3e-4,
    "disc_grad_penalty": 10.0,
    # the trainer's: accepted, not read
    "normalize_states": True,
    "state_std_eps": 1e-10,
    "backend": None,
}
EPS = 1e-6  # TanhNormalPolicy's eps
ATANH_BOUND = float(np.float32(1.0 - EPS))  # the authors' float32 clamp bound, 0.99999898672...
# The statistics of one update (the authors' loss_result, w_e averaged, and the batch's mean
# reward); ENTROPY_STATS only with entropy_constraint.
STATS = (
    "v_loss",
    "v_loss0",
    "v_loss1",
    "policy_loss",
    "negative_entropy_loss",
    "ent_coeff",
    "ent_coeff_loss",
    "w_e",
    "reward_mean",
)
ENTROPY_STATS = ("ent_coeff", "ent_coeff_loss")
# The statistics of one discriminator step: its loss (the penalty weighted in) and the penalty
# `mean (|grad| - 1)^2` unweighted.
DISC_STATS = ("disc_loss", "disc_grad_penalty")
BATCH_KEYS = ("observations", "actions", "next_observations", "not_done", "initial_observations")


def stats_names(entropy_constraint=True):
    """The statistics `update` reports."""
    return STATS if entropy_constraint else tuple(k for k in STATS if k not in ENTROPY_STATS)


def weights_init_(m):
    """The authors' `weights_init_`: Xavier-uniform weights (gain 1), zero biases."""
    if isinstance(m, nn.Linear):
        nn.init.xavier_uniform_(m.weight, gain=1)
        nn.init.constant_(m.bias, 0)


def atanh(z):
    """The authors' `atanh`: `0.5 (log(1 + z) - log(1 - z))`."""
    return 0.5 * (torch.log(1 + z) - torch.log(1 - z))


class Discriminator(nn.Module):
    """The authors' `Discriminator_SA` of states (`action_dim` 0): `trunk(state_trunk(s))`, one logit."""

    def __init__(self, state_dim, hidden_dim=256):
        super().__init__()
        self.state_trunk = nn.Sequential(nn.Linear(state_dim, hidden_dim), nn.Tanh())
        self.trunk = nn.Sequential(nn.Linear(hidden_dim, hidden_dim), nn.Tanh(), nn.Linear(hidden_dim, 1))

    def forward(self, state):
        return self.trunk(self.state_trunk(state))


class ValueNetwork(nn.Module):
    """The authors' `ValueNetwork`: [N, 1] values."""

    def __init__(self, num_inputs, hidden_sizes):
        super().__init__()
        self.linear1 = nn.Linear(num_inputs, hidden_sizes[0])
        self.linear2 = nn.Linear(hidden_sizes[0], hidden_sizes[1])
        self.linear3 = nn.Linear(hidden_sizes[1], 1)
        self.apply(weights_init_)

    def forward(self, state):
        x = F.relu(self.linear1(state))
        x = F.relu(self.linear2(x))
        return self.linear3(x)


class TanhNormalPolicy(nn.Module):
    """The authors' `TanhNormalPolicy` (no action rescaling)."""

    def __init__(self, num_inputs, num_actions, hidden_sizes, mean_range, logstd_range, eps=EPS):
        super().__init__()
        self.linear1 = nn.Linear(num_inputs, hidden_sizes[0])
        self.linear2 = nn.Linear(hidden_sizes[0], hidden_sizes[1])
        self.mean_linear = nn.Linear(hidden_sizes[1], num_actions)
        self.log_std_linear = nn.Linear(hidden_sizes[1], num_actions)
        self.apply(weights_init_)
        self.mean_min, self.mean_max = mean_range
        self.logstd_min, self.logstd_max = logstd_range
        self.eps = eps

    def dist(self, state):
        """The pre-tanh Gaussian `Normal(clamp(mean), exp(clamp(log_std)))` at [B, obs] states."""
        x = F.relu(self.linear1(state))
        x = F.relu(self.linear2(x))
        mean = torch.clamp(self.mean_linear(x), self.mean_min, self.mean_max)
        logstd = torch.clamp(self.log_std_linear(x), self.logstd_min, self.logstd_max)
        return Normal(mean, torch.exp(logstd))

    def forward(self, state, noise):
        """`forward`'s sample with the standard normals `noise` ([B, A]) given: the action, its
        pre-tanh value, its [B, 1] log density, the pre-tanh Gaussian."""
        dist = self.dist(state)
        pretanh_action = dist.loc + noise * dist.scale  # Normal.rsample with its eps = noise
        action = torch.tanh(pretanh_action)
        log_prob = self.log_prob(dist, pretanh_action, is_pretanh_action=True)
        return action, pretanh_action, log_prob, dist

    def log_prob(self, dist, action, is_pretanh_action=True):
        """`log_prob`: the [B, 1] log density of tanh-space `action` (or of tanh of a pre-tanh one)."""
        if is_pretanh_action:
            pretanh_action = action
            action = torch.tanh(pretanh_action)
        else:
            pretanh_action = atanh(torch.clamp(action, -ATANH_BOUND, ATANH_BOUND))
        log_prob = dist.log_prob(pretanh_action) - torch.log(1 - action**2 + self.eps)
        return log_prob.sum(1, keepdim=True)

    def deterministic_action(self, state):
        return torch.tanh(self.dist(state).loc)


class TorchSMODICE:
    """The authors' `SMODICE` with its discriminator; `config`: seabo-learn SMODICE fields (DEFAULTS)."""

    def __init__(self, obs_dim, action_dim, dtype=torch.float32, seed=0, **config):
        unknown = sorted(set(config) - set(DEFAULTS))
        if unknown:
            raise TypeError(f"TorchSMODICE: unknown option(s) {unknown}; the options are {sorted(DEFAULTS)}")
        self.cfg = c = {**DEFAULTS, **config}
        if c["divergence"] not in ("kl", "chi"):
            raise ValueError(f"TorchSMODICE: divergence must be 'kl' or 'chi', got {c['divergence']!r}")
        self.obs_dim, self.action_dim, self.dtype = obs_dim, action_dim, dtype
        self.generator = torch.Generator().manual_seed(seed)
        h = (c["hidden_size"],) * 2
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.disc = Discriminator(obs_dim, c["disc_hidden_size"]).to(dtype)
            self.value = ValueNetwork(obs_dim, h).to(dtype)
            mean_range = (-c["mean_clip"], c["mean_clip"])
            logstd_range = (c["log_std_min"], c["log_std_max"])
            self.policy = TanhNormalPolicy(obs_dim, action_dim, h, mean_range, logstd_range).to(dtype)
        self.log_ent_coeff = torch.zeros(1, dtype=dtype, requires_grad=True)
        self.target_entropy = -float(action_dim) if c["target_entropy"] is None else float(c["target_entropy"])
        betas = (c["adam_beta1"], c["adam_beta2"])
        self.optimizers = {
            "v": torch.optim.Adam(
                self.value.parameters(), c["lr"], betas=betas, eps=c["adam_eps"], weight_decay=c["v_l2_reg"]
            ),
            "policy": torch.optim.Adam(self.policy.parameters(), c["lr"], betas=betas, eps=c["adam_eps"]),
            "ent_coeff": torch.optim.Adam([self.log_ent_coeff], c["lr"], betas=betas, eps=c["adam_eps"]),
        }
        self.disc_optimizer = self._fresh_disc_optimizer()
        self.iteration = 0

    def _fresh_disc_optimizer(self):
        """The discriminator's Adam (its `trunk` only), from zero moments at step 0."""
        return torch.optim.Adam(self.disc.trunk.parameters(), lr=self.cfg["disc_lr"])

    # --- the discriminator ------------------------------------------------------------------------

    def _rows(self, x, dim):
        return torch.as_tensor(x, dtype=self.dtype).reshape(-1, dim)

    def reward(self, observations):
        """`predict_reward` of [N, obs] (normalised) states: [N, 1] logits, no gradient."""
        with torch.no_grad():
            return self.disc(self._rows(observations, self.obs_dim))

    def disc_losses(self, expert, data, mix):
        """One minibatch of `Discriminator_SA.update`: its loss (with its graph), the unweighted
        penalty; `data` truncated to `expert`'s rows."""
        expert = self._rows(expert, self.obs_dim)
        n = expert.shape[0]
        data = self._rows(data, self.obs_dim)
        if data.shape[0] < n or n == 0:
            raise ValueError(f"disc_step: {n} expert rows and {data.shape[0]} data rows (give at least as many)")
        data = data[:n]
        policy_d, expert_d = self.disc(data), self.disc(expert)
        expert_loss = F.binary_cross_entropy_with_logits(expert_d, torch.ones_like(expert_d))
        policy_loss = F.binary_cross_entropy_with_logits(policy_d, torch.zeros_like(policy_d))
        gail_loss = expert_loss + policy_loss
        # compute_grad_pen
        alpha = mix.reshape(n, 1).expand_as(expert)
        mixup_data = (alpha * expert + (1 - alpha) * data).requires_grad_(True)
        disc = self.disc(mixup_data)
        (grad,) = autograd.grad(disc, mixup_data, torch.ones_like(disc), create_graph=True, retain_graph=True)
        grad_pen = (grad.norm(2, dim=1) - 1).pow(2).mean()
        return gail_loss + self.cfg["disc_grad_penalty"] * grad_pen, grad_pen

    def disc_step(self, expert, data, mix=None):
        """One discriminator minibatch step on `expert` rows and as many `data` rows (extra rows
        cut off, as the authors truncate the offline minibatch), with the penalty's mixing
        uniforms `mix` (n; drawn from the learner's generator if None): DISC_STATS."""
        n = self._rows(expert, self.obs_dim).shape[0]
        if mix is None:
            mix = torch.rand(n, 1, generator=self.generator, dtype=self.dtype)
        mix = torch.as_tensor(mix, dtype=self.dtype).reshape(-1)
        if mix.numel() != n:
            raise ValueError(f"disc_step: {mix.numel()} mixing uniforms for {n} expert rows")
        loss, grad_pen = self.disc_losses(expert, data, mix)
        params = list(self.disc.trunk.parameters())
        grads = autograd.grad(loss, params)  # the authors' backward: trunk's gradients (the optimiser's)
        for p, g in zip(params, grads):
            p.grad = g.detach()
        self.disc_optimizer.step()
        self.disc_optimizer.zero_grad(set_to_none=True)
        return {"disc_loss": loss.item(), "disc_grad_penalty": grad_pen.item()}

    # --- one update -------------------------------------------------------------------------------

    def act(self, obs):
        """The deterministic actions `tanh(clamp(mean))` of [N, obs] (normalised) observations."""
        with torch.no_grad():
            return self.policy.deterministic_action(self._rows(obs, self.obs_dim))

    def draw(self, b):
        """One update's standard normals of `rsample` ([B, A]) from the learner's generator."""
        return {"noise": torch.randn(b, self.action_dim, generator=self.generator, dtype=self.dtype)}

    def _batch(self, batch):
        """The batch as [rows, dim] tensors of this learner's dtype (not_done [B, 1])."""
        missing = [k for k in BATCH_KEYS if k not in batch]
        if missing:
            raise ValueError(f"batch: missing {missing} (give {list(BATCH_KEYS)})")
        dims = {"actions": self.action_dim, "not_done": 1}
        out = {k: self._rows(batch[k], dims.get(k, self.obs_dim)) for k in BATCH_KEYS}
        b = out["observations"].shape[0]
        for k in BATCH_KEYS[:-1]:
            if out[k].shape[0] != b:
                raise ValueError(f"batch[{k!r}] has {out[k].shape[0]} rows, observations {b}")
        if out["initial_observations"].shape[0] == 0:
            raise ValueError("batch: no initial_observations")
        return out

    def _draws(self, draws, b):
        if draws is None:
            return self.draw(b)
        if "noise" not in draws:
            raise ValueError("draws: give 'noise', the standard normals of rsample [B, action_dim]")
        noise = torch.as_tensor(draws["noise"], dtype=self.dtype)
        if noise.numel() != b * self.action_dim:
            raise ValueError(f"draws['noise'] has {noise.numel()} numbers, this batch needs {b * self.action_dim}")
        return {"noise": noise.reshape(b, self.action_dim)}

    def losses(self, batch, draws=None):
        """`train_step`'s losses (with their graphs) and the tensors they come from."""
        c = self.cfg
        x = self._batch(batch)
        noise = self._draws(draws, x["observations"].shape[0])["noise"]
        observation, action = x["observations"], x["actions"]
        reward = self.reward(observation)
        gamma = c["discount"]

        # Shared network values
        initial_v_values = self.value(x["initial_observations"])
        v_values = self.value(observation)
        next_v_values = self.value(x["next_observations"])
        e_v = reward + x["not_done"] * gamma * next_v_values - v_values

        # v_loss
        v_loss0 = (1 - gamma) * initial_v_values
        if c["divergence"] == "kl":
            v_loss1 = torch.log(torch.mean(torch.exp(e_v)))
        else:
            v_loss1 = torch.mean(0.5 * e_v**2 + e_v)
        v_loss = torch.mean(v_loss0 + v_loss1)

        w_e = (torch.exp(e_v) if c["divergence"] == "kl" else torch.relu(e_v + 1)).detach()

        # policy_loss
        _, _, sampled_action_log_prob, dist = self.policy(observation, noise)
        negative_entropy_loss = torch.mean(sampled_action_log_prob)
        action_log_prob = self.policy.log_prob(dist, action, is_pretanh_action=False)
        policy_loss = -torch.mean(w_e * action_log_prob)
        out = {}
        if c["entropy_constraint"]:
            ent_coeff = torch.exp(self.log_ent_coeff).squeeze(0)
            policy_loss = policy_loss + ent_coeff * negative_entropy_loss
            ent_coeff_loss = -self.log_ent_coeff * (sampled_action_log_prob + self.target_entropy).detach()
            out.update(ent_coeff=ent_coeff, ent_coeff_loss=torch.mean(ent_coeff_loss))
        out.update(
            v_loss=v_loss,
            v_loss0=torch.mean(v_loss0),
            v_loss1=torch.mean(v_loss1),
            policy_loss=policy_loss,
            negative_entropy_loss=negative_entropy_loss,
            w_e=w_e.mean(),
            reward_mean=reward.mean(),
            # the tensors
            reward=reward,
            e_v=e_v,
            weights=w_e,
            action_log_prob=action_log_prob,
            sampled_action_log_prob=sampled_action_log_prob,
            noise=noise,
        )
        return out

    def update(self, batch, draws=None):
        """One `train_step` on a batch (a dict of BATCH_KEYS, [rows, dim] or flat row-major, the
        states normalised): the Adam steps of the value, the policy and the entropy coefficient,
        each on its own loss; the statistics `stats_names(entropy_constraint)`."""
        out = self.losses(batch, draws)
        stats = {k: out[k].item() for k in stats_names(self.cfg["entropy_constraint"])}
        opt = self.optimizers
        opt["v"].zero_grad()
        out["v_loss"].backward()
        opt["v"].step()
        opt["policy"].zero_grad()
        out["policy_loss"].backward()  # also into log_ent_coeff's grad, cleared below unread
        opt["policy"].step()
        if self.cfg["entropy_constraint"]:
            opt["ent_coeff"].zero_grad()
            out["ent_coeff_loss"].backward()
            opt["ent_coeff"].step()
        self.log_ent_coeff.grad = None
        self.iteration += 1
        return stats

    # --- state ------------------------------------------------------------------------------------

    def _layout(self):
        """seabo's name -> the parameters it stacks along its first axis ([out, in] weights)."""
        v, p, d = self.value, self.policy, self.disc
        layers = {
            "value.0": [v.linear1],
            "value.1": [v.linear2],
            "value.2": [v.linear3],
            "actor.0": [p.linear1],
            "actor.1": [p.linear2],
            "actor.2": [p.mean_linear, p.log_std_linear],
        }
        named = {}
        for name, ms in layers.items():
            named[f"{name}.weight"] = [m.weight for m in ms]
            named[f"{name}.bias"] = [m.bias for m in ms]
        named["log_ent_coeff"] = [self.log_ent_coeff]
        for name, m in (("disc.0", d.state_trunk[0]), ("disc.1", d.trunk[0]), ("disc.2", d.trunk[2])):
            named[f"{name}.weight"], named[f"{name}.bias"] = [m.weight], [m.bias]
        return named

    TRAINED = ("value.", "actor.", "log_ent_coeff")  # the tensors with Adam moments in the state

    def _moments(self):
        """id(parameter) -> (exp_avg, exp_avg_sq) of the learner's optimisers' state so far."""
        return {
            id(p): (st["exp_avg"], st["exp_avg_sq"])
            for o in self.optimizers.values()
            for p, st in o.state.items()
            if st
        }

    def named_state(self):
        """Every tensor as {"name", "shape", "values"}: the parameters, then the Adam moments
        `adam_m.<name>` and `adam_v.<name>` of the value's, the actor's and `log_ent_coeff`
        (PyTorch's exp_avg, exp_avg_sq; zeros before the first step). The discriminator's
        moments are not in it (its training starts from fresh ones)."""
        named = self._layout()
        moments = self._moments()

        def entry(name, parts):
            t = torch.cat([q.detach() for q in parts], 0)
            return {"name": name, "shape": list(t.shape), "values": t.reshape(-1).tolist()}

        out = [entry(k, ps) for k, ps in named.items()]
        for k, ps in named.items():
            if k.startswith(self.TRAINED):
                for i, kind in enumerate(("adam_m", "adam_v")):
                    out.append(entry(f"{kind}.{k}", [moments.get(id(q), (torch.zeros_like(q),) * 2)[i] for q in ps]))
        return out

    def load_state(self, entries, step=0):
        """Sets every parameter from `named_state()`-shaped entries and, where given, the Adam
        moments, with `step` updates taken before (Adam's bias correction); at step 0 the moments
        must be zeros. The discriminator's Adam starts afresh."""
        named = self._layout()
        params, moments = {}, {"adam_m": {}, "adam_v": {}}
        for e in entries:
            name, values = e["name"], torch.as_tensor(np.asarray(e["values"]), dtype=self.dtype).reshape(-1)
            kind, _, base = name.partition(".") if name.startswith("adam_") else ("", "", name)
            if base not in named or (kind and (kind not in moments or not base.startswith(self.TRAINED))):
                raise ValueError(f"unknown tensor {name!r}; the parameters are {sorted(named)}")
            size = sum(q.numel() for q in named[base])
            if values.numel() != size:
                raise ValueError(f"{name}: {values.numel()} values for a tensor of {size}")
            parts = torch.split(values, [q.numel() for q in named[base]])
            (moments[kind] if kind else params)[base] = [v.reshape(q.shape) for v, q in zip(parts, named[base])]
        missing = sorted(set(named) - set(params))
        if missing:
            raise ValueError(f"load_state: missing {missing}")
        if step == 0 and any(torch.any(v != 0) for m in moments.values() for vs in m.values() for v in vs):
            raise ValueError("load_state: non-zero Adam moments at step 0")
        with torch.no_grad():
            for k, vs in params.items():
                for q, v in zip(named[k], vs):
                    q.copy_(v)
        for opt in self.optimizers.values():
            opt.state.clear()
        if step > 0:
            for k, ps in named.items():
                if not k.startswith(self.TRAINED):
                    continue
                opt = self.optimizers[{"value": "v", "actor": "policy"}.get(k.split(".")[0], "ent_coeff")]
                for i, q in enumerate(ps):
                    zeros = torch.zeros_like(q)
                    opt.state[q] = {
                        "step": torch.tensor(float(step)),
                        "exp_avg": moments["adam_m"][k][i].clone() if k in moments["adam_m"] else zeros.clone(),
                        "exp_avg_sq": moments["adam_v"][k][i].clone() if k in moments["adam_v"] else zeros.clone(),
                    }
        self.disc_optimizer = self._fresh_disc_optimizer()
        self.iteration = step

    load_named_state = load_state
