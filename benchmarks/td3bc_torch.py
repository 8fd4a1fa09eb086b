"""A PyTorch TD3+BC update as its authors wrote it (sfujim/TD3_BC, `TD3_BC.py`): a tanh actor and
one critic module holding twin Q networks (256-256 ReLU MLPs), one Adam each (3e-4), target policy
smoothing (noise 0.2, clip 0.5), the actor and the Polyak targets every second step, the actor
loss `-lambda * Q1.mean() + mse(pi, a)` with `lambda = alpha / |Q1|.mean()` detached. The math
matches seabo-learn's TD3+BC update; used as the peer in `bench_update.py --learner td3bc`."""

import copy

import torch
import torch.nn.functional as F
from torch import nn


class Actor(nn.Module):
    def __init__(self, obs_dim, act_dim, hidden=256):
        super().__init__()
        self.l1, self.l2, self.l3 = nn.Linear(obs_dim, hidden), nn.Linear(hidden, hidden), nn.Linear(hidden, act_dim)

    def forward(self, s):
        return torch.tanh(self.l3(F.relu(self.l2(F.relu(self.l1(s))))))


class Critic(nn.Module):
    def __init__(self, obs_dim, act_dim, hidden=256):
        super().__init__()
        self.l1, self.l2, self.l3 = (
            nn.Linear(obs_dim + act_dim, hidden),
            nn.Linear(hidden, hidden),
            nn.Linear(hidden, 1),
        )
        self.l4, self.l5, self.l6 = (
            nn.Linear(obs_dim + act_dim, hidden),
            nn.Linear(hidden, hidden),
            nn.Linear(hidden, 1),
        )

    def forward(self, s, a):
        sa = torch.cat([s, a], 1)
        q1 = self.l3(F.relu(self.l2(F.relu(self.l1(sa)))))
        q2 = self.l6(F.relu(self.l5(F.relu(self.l4(sa)))))
        return q1, q2

    def q1(self, s, a):
        sa = torch.cat([s, a], 1)
        return self.l3(F.relu(self.l2(F.relu(self.l1(sa)))))


class TorchTD3BC:
    def __init__(
        self,
        obs_dim,
        act_dim,
        lr=3e-4,
        discount=0.99,
        tau=0.005,
        policy_noise=0.2,
        noise_clip=0.5,
        policy_freq=2,
        alpha=2.5,
    ):
        self.actor = Actor(obs_dim, act_dim)
        self.actor_target = copy.deepcopy(self.actor)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=lr)
        self.critic = Critic(obs_dim, act_dim)
        self.critic_target = copy.deepcopy(self.critic)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=lr)
        self.discount, self.tau, self.alpha = discount, tau, alpha
        self.policy_noise, self.noise_clip, self.policy_freq = policy_noise, noise_clip, policy_freq
        self.total_it = 0

    def update(self, s, a, r, s2, not_done):
        self.total_it += 1
        with torch.no_grad():
            noise = (torch.randn_like(a) * self.policy_noise).clamp(-self.noise_clip, self.noise_clip)
            a2 = (self.actor_target(s2) + noise).clamp(-1.0, 1.0)
            tq1, tq2 = self.critic_target(s2, a2)
            y = r + not_done * self.discount * torch.min(tq1, tq2)
        q1, q2 = self.critic(s, a)
        critic_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()

        if self.total_it % self.policy_freq == 0:
            pi = self.actor(s)
            q = self.critic.q1(s, pi)
            lmbda = self.alpha / q.abs().mean().detach()
            actor_loss = -lmbda * q.mean() + F.mse_loss(pi, a)
            self.actor_opt.zero_grad()
            actor_loss.backward()
            self.actor_opt.step()
            with torch.no_grad():
                for net, tgt in ((self.critic, self.critic_target), (self.actor, self.actor_target)):
                    for p, pt in zip(net.parameters(), tgt.parameters()):
                        pt.copy_(self.tau * p + (1 - self.tau) * pt)
        return critic_loss
