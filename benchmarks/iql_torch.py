"""A PyTorch IQL update, written the way common PyTorch IQL code is (CORL's `iql.py`):
separate twin critics, value net and deterministic actor (256-256 ReLU MLPs), three Adam
optimisers, cosine schedule on the actor, Polyak targets. The math matches seabo-learn's
update; used as the peer in `bench_update.py`."""

import copy

import torch
from torch import nn


def mlp(inp, out, hidden=256):
    return nn.Sequential(
        nn.Linear(inp, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, out)
    )


class TorchIQL:
    def __init__(
        self,
        obs_dim,
        act_dim,
        steps=1_000_000,
        lr=3e-4,
        discount=0.99,
        tau=0.005,
        expectile=0.7,
        temperature=3.0,
        max_weight=100.0,
    ):
        self.q1, self.q2 = mlp(obs_dim + act_dim, 1), mlp(obs_dim + act_dim, 1)
        self.q1_t, self.q2_t = (
            copy.deepcopy(self.q1).requires_grad_(False),
            copy.deepcopy(self.q2).requires_grad_(False),
        )
        self.v = mlp(obs_dim, 1)
        self.actor = mlp(obs_dim, act_dim)
        self.q_opt = torch.optim.Adam(list(self.q1.parameters()) + list(self.q2.parameters()), lr=lr)
        self.v_opt = torch.optim.Adam(self.v.parameters(), lr=lr)
        self.a_opt = torch.optim.Adam(self.actor.parameters(), lr=lr)
        self.a_sched = torch.optim.lr_scheduler.CosineAnnealingLR(self.a_opt, steps)
        self.discount, self.tau, self.expectile = discount, tau, expectile
        self.temperature, self.max_weight = temperature, max_weight

    def update(self, s, a, r, s2, not_done):
        sa = torch.cat([s, a], 1)
        with torch.no_grad():
            q_t = torch.min(self.q1_t(sa), self.q2_t(sa))
            v_next = self.v(s2)
        v = self.v(s)
        diff = q_t - v
        w = torch.abs(self.expectile - (diff < 0).float())
        v_loss = (w * diff**2).mean()
        self.v_opt.zero_grad(set_to_none=True)
        v_loss.backward()
        self.v_opt.step()

        y = r + self.discount * not_done * v_next
        q_loss = ((self.q1(sa) - y) ** 2 + (self.q2(sa) - y) ** 2).mean()
        self.q_opt.zero_grad(set_to_none=True)
        q_loss.backward()
        self.q_opt.step()

        exp_adv = torch.exp(self.temperature * diff.detach()).clamp(max=self.max_weight)
        pi = torch.tanh(self.actor(s))
        a_loss = (exp_adv * ((pi - a) ** 2).sum(1, keepdim=True)).mean()
        self.a_opt.zero_grad(set_to_none=True)
        a_loss.backward()
        self.a_opt.step()
        self.a_sched.step()

        with torch.no_grad():
            for net, tgt in ((self.q1, self.q1_t), (self.q2, self.q2_t)):
                for p, pt in zip(net.parameters(), tgt.parameters()):
                    pt.mul_(1 - self.tau).add_(p, alpha=self.tau)
        return q_loss.item(), v_loss.item(), a_loss.item()
