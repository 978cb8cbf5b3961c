"""Times the LAC learner's update in PyTorch: the same networks, batch and algorithm as the Rust
learner (learner/src/learner.rs), float32, one thread.

Run by `learner::bench` (which passes this file to `python -c` with the learner's shapes and
hyperparameters), or by hand:

    bench/.venv/bin/python bench/torch_update.py --seconds 5

Prints one JSON line: {"torch_updates_per_s": ..., "updates": ..., "torch_version": ...}. With
`--serve` it times one such round for every line read from standard input instead, after one
set-up and warm-up, so that the Rust bench can alternate rounds of its own with PyTorch's.
"""

import argparse
import copy
import json
import math
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.distributions import Normal

torch.set_num_threads(1)


def widths(s):
    return [int(w) for w in s.split(",") if w]


def parse():
    p = argparse.ArgumentParser()
    p.add_argument("--algorithm", default="sac", choices=["sac", "td3"])
    p.add_argument("--encoder", default="lstm", choices=["lstm", "last"])
    p.add_argument("--motion-dim", type=int, default=37)
    p.add_argument("--force-steps", type=int, default=25)
    p.add_argument("--force-channels", type=int, default=3)
    p.add_argument("--action-dim", type=int, default=9)
    p.add_argument("--lstm-hidden", type=int, default=16)
    p.add_argument("--force-features", type=int, default=3)
    p.add_argument("--actor-hidden", type=widths, default=[256, 256])
    p.add_argument("--critic-hidden", type=widths, default=[256, 256])
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--actor-lr", type=float, default=1e-3)
    p.add_argument("--critic-lr", type=float, default=5e-4)
    p.add_argument("--alpha-lr", type=float, default=3e-4)
    p.add_argument("--gamma", type=float, default=0.995)
    p.add_argument("--polyak", type=float, default=0.995)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--serve", action="store_true")
    return p.parse_args()


class Encoder(nn.Module):
    """Mixin body: `lstm` + `force_proj`, or the last force sample."""

    def make_encoder(self, a):
        if a.encoder == "lstm":
            self.lstm = nn.LSTM(a.force_channels, a.lstm_hidden, batch_first=True)
            self.force_proj = nn.Linear(a.lstm_hidden, a.force_features)
            return a.force_features
        return a.force_channels

    def features(self, forces):
        if hasattr(self, "lstm"):
            _, (h, _) = self.lstm(forces)
            return self.force_proj(h[-1])
        return forces[:, -1, :]


class Actor(Encoder):
    def __init__(self, a, stochastic):
        super().__init__()
        d = a.motion_dim + self.make_encoder(a)
        layers = []
        for w in a.actor_hidden:
            layers += [nn.Linear(d, w), nn.ReLU()]
            d = w
        self.mlp = nn.Sequential(*layers)
        self.mu = nn.Linear(d, a.action_dim)
        if stochastic:
            self.log_std = nn.Linear(d, a.action_dim)

    def forward(self, motion, forces, eps=None):
        h = self.mlp(torch.cat([motion, self.features(forces)], 1))
        mu = self.mu(h)
        if eps is None:
            return torch.tanh(mu), None
        std = torch.clamp(self.log_std(h), -20.0, 2.0).exp()
        u = mu + std * eps
        logp = Normal(mu, std).log_prob(u).sum(1) - (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(1)
        return torch.tanh(u), logp


class Critic(Encoder):
    def __init__(self, a):
        super().__init__()
        d = a.motion_dim + self.make_encoder(a) + a.action_dim
        layers = []
        for w in a.critic_hidden:
            layers += [nn.Linear(d, w), nn.ReLU()]
            d = w
        layers.append(nn.Linear(d, 1))
        self.mlp = nn.Sequential(*layers)

    def forward(self, motion, forces, action):
        return self.mlp(torch.cat([motion, self.features(forces), action], 1)).squeeze(1)


def polyak(online, target, rho):
    with torch.no_grad():
        for p, pt in zip(online.parameters(), target.parameters()):
            pt.mul_(rho).add_((1 - rho) * p)


def main():
    a = parse()
    torch.manual_seed(0)
    n, cap = a.batch, 4096
    replay = {
        "motion": torch.randn(cap, a.motion_dim),
        "forces": 5 * torch.randn(cap, a.force_steps, a.force_channels),
        "action": torch.tanh(0.5 * torch.randn(cap, a.action_dim)),
        "reward": torch.randn(cap),
        "done": (torch.arange(cap) % 50 == 49).float(),
        "next_motion": torch.randn(cap, a.motion_dim),
        "next_forces": 5 * torch.randn(cap, a.force_steps, a.force_channels),
    }
    sac = a.algorithm == "sac"
    actor, c1, c2 = Actor(a, sac), Critic(a), Critic(a)
    t1, t2 = copy.deepcopy(c1), copy.deepcopy(c2)
    ta = copy.deepcopy(actor)
    for m in (t1, t2, ta):
        m.requires_grad_(False)
    actor_opt = torch.optim.Adam(actor.parameters(), lr=a.actor_lr)
    critic_params = list(c1.parameters()) + list(c2.parameters())
    critic_opt = torch.optim.Adam(critic_params, lr=a.critic_lr)
    log_alpha = torch.tensor([math.log(0.2)], requires_grad=True)
    alpha_opt = torch.optim.Adam([log_alpha], lr=a.alpha_lr)
    target_entropy = -float(a.action_dim)
    it = [0]

    def update():
        idx = torch.randint(0, cap, (n,))
        b = {k: v[idx] for k, v in replay.items()}
        alpha = log_alpha.exp().detach()
        it[0] += 1
        with torch.no_grad():
            if sac:
                a2, logp2 = actor(b["next_motion"], b["next_forces"], torch.randn(n, a.action_dim))
            else:
                a2, _ = ta(b["next_motion"], b["next_forces"])
                a2 = (a2 + (0.2 * torch.randn(n, a.action_dim)).clamp(-0.5, 0.5)).clamp(-1, 1)
            qt = torch.min(t1(b["next_motion"], b["next_forces"], a2), t2(b["next_motion"], b["next_forces"], a2))
            if sac:
                qt = qt - alpha * logp2
            y = b["reward"] + a.gamma * (1 - b["done"]) * qt
        q1 = c1(b["motion"], b["forces"], b["action"])
        q2 = c2(b["motion"], b["forces"], b["action"])
        loss_q = ((q1 - y) ** 2).mean() + ((q2 - y) ** 2).mean()
        critic_opt.zero_grad(set_to_none=True)
        loss_q.backward()
        critic_opt.step()
        if sac or it[0] % 2 == 0:
            for p in critic_params:
                p.requires_grad_(False)
            if sac:
                a_pi, logp = actor(b["motion"], b["forces"], torch.randn(n, a.action_dim))
                q_pi = torch.min(c1(b["motion"], b["forces"], a_pi), c2(b["motion"], b["forces"], a_pi))
                loss_pi = (alpha * logp - q_pi).mean()
            else:
                a_pi, _ = actor(b["motion"], b["forces"])
                loss_pi = -c1(b["motion"], b["forces"], a_pi).mean()
            actor_opt.zero_grad(set_to_none=True)
            loss_pi.backward()
            actor_opt.step()
            for p in critic_params:
                p.requires_grad_(True)
            if sac:
                loss_a = -(log_alpha * (logp.detach() + target_entropy)).mean()
                alpha_opt.zero_grad(set_to_none=True)
                loss_a.backward()
                alpha_opt.step()
            polyak(c1, t1, a.polyak)
            polyak(c2, t2, a.polyak)
            if not sac:
                polyak(actor, ta, a.polyak)

    def timed_round():
        start, updates = time.perf_counter(), 0
        while updates == 0 or time.perf_counter() - start < a.seconds:
            update()
            updates += 1
        elapsed = time.perf_counter() - start
        print(json.dumps({
            "torch_updates_per_s": updates / elapsed,
            "updates": updates,
            "seconds": elapsed,
            "torch_version": torch.__version__,
            "threads": torch.get_num_threads(),
        }), flush=True)

    for _ in range(5):
        update()
    if a.serve:
        for _ in sys.stdin:
            timed_round()
    else:
        timed_round()


if __name__ == "__main__":
    main()
