"""A PyTorch ReBRAC update, the same math as CORL's `algorithms/offline/rebrac.py` (the ReBRAC
authors' JAX code): a tanh actor and two critics of 3 hidden layers of 256 units, LayerNorm after
each hidden ReLU of the critics, Adam 1e-3 each, target policy smoothing (noise 0.2, clip 0.5),
the critic target penalised by `beta_critic * sum((a' - a_next)^2)`, the actor loss
`mean(beta_actor * sum((pi - a)^2) - lambda * min(Q1, Q2))` with `lambda = 1 / |min Q|.mean()`
detached, the actor and the Polyak targets on steps 1, 3, 5, ... (the actor target from the actor
before its step). Used as the peer in `bench_update.py --learner rebrac`."""

import copy

import torch
from torch import nn


def mlp(inp, out, hidden=256, layers=3, layernorm=False):
    mods = []
    for i in range(layers):
        mods += [nn.Linear(inp if i == 0 else hidden, hidden), nn.ReLU()]
        if layernorm:
            mods.append(nn.LayerNorm(hidden, eps=1e-6))
    return nn.Sequential(*mods, nn.Linear(hidden, out))


class TorchReBRAC:
    def __init__(self, obs_dim, act_dim, lr=1e-3, discount=0.99, tau=0.005, actor_bc=0.01, critic_bc=0.01):
        self.actor = mlp(obs_dim, act_dim)
        self.actor_target = copy.deepcopy(self.actor)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=lr)
        self.critics = nn.ModuleList([mlp(obs_dim + act_dim, 1, layernorm=True) for _ in range(2)])
        self.critics_target = copy.deepcopy(self.critics)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=lr)
        self.discount, self.tau, self.actor_bc, self.critic_bc = discount, tau, actor_bc, critic_bc
        self.it = 0

    def update(self, s, a, r, s2, not_done, a2_data):
        with torch.no_grad():
            noise = (torch.randn_like(a) * 0.2).clamp(-0.5, 0.5)
            a2 = (torch.tanh(self.actor_target(s2)) + noise).clamp(-1.0, 1.0)
            sa2 = torch.cat([s2, a2], 1)
            next_q = torch.min(*(c(sa2) for c in self.critics_target))
            next_q = next_q - self.critic_bc * ((a2 - a2_data) ** 2).sum(1, keepdim=True)
            y = r + not_done * self.discount * next_q
        sa = torch.cat([s, a], 1)
        critic_loss = sum(((c(sa) - y) ** 2).mean() for c in self.critics)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()

        if self.it % 2 == 0:
            old = [p.detach().clone() for p in self.actor.parameters()]
            pi = torch.tanh(self.actor(s))
            spi = torch.cat([s, pi], 1)
            q = torch.min(*(c(spi) for c in self.critics))
            lmbda = 1.0 / q.abs().mean().detach()
            actor_loss = (self.actor_bc * ((pi - a) ** 2).sum(1, keepdim=True) - lmbda * q).mean()
            self.actor_opt.zero_grad()
            actor_loss.backward()
            self.actor_opt.step()
            with torch.no_grad():
                for p, pt in zip(old, self.actor_target.parameters()):
                    pt.mul_(1 - self.tau).add_(self.tau * p)
                for p, pt in zip(self.critics.parameters(), self.critics_target.parameters()):
                    pt.mul_(1 - self.tau).add_(self.tau * p)
        self.it += 1
        return critic_loss
