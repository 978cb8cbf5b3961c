"""Independent PyTorch reference for the learner's SAC and TD3 updates.

Builds the LAC networks as torch.nn modules (names as in the Rust checkpoints), fills every
parameter, a fixed batch and the policy noise from closed-form formulas that
learner/tests/learner/reference.rs implements too, runs two updates of SAC and of TD3 in float64,
and prints JSON: the losses, the gradients (norm and four entries per tensor) of each update,
the parameters after the updates, and the modules' state_dict names and shapes.

    bench/.venv/bin/python bench/torch_reference.py > learner/tests/reference/updates.json

The printed file is committed as the fixture the Rust test compares against (1e-4 relative).
"""

import json
import math
import sys

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.distributions import Normal

torch.set_default_dtype(torch.float64)

M, T, C, A = 37, 25, 3, 9  # motion, force steps, force channels, actions (the real task)
H, FEAT, HIDDEN = 16, 3, [256, 256]  # Table I
B = 16  # a small batch keeps the fixture small
GAMMA, POLYAK = 0.995, 0.995
ACTOR_LR, CRITIC_LR, ALPHA_LR, ALPHA0 = 1e-3, 5e-4, 3e-4, 0.2
POLICY_NOISE, NOISE_CLIP, POLICY_DELAY = 0.2, 0.5, 2


def f32(values):
    """Rounds to float32 (what the Rust side holds), then widens for the float64 reference."""
    return torch.tensor(values, dtype=torch.float32).to(torch.float64)


def wave(n, phase, step, amp=1.0):
    return [amp * math.sin(phase + step * k) for k in range(n)]


class Actor(nn.Module):
    def __init__(self, stochastic):
        super().__init__()
        self.lstm = nn.LSTM(C, H, batch_first=True)
        self.force_proj = nn.Linear(H, FEAT)
        layers, d = [], M + FEAT
        for w in HIDDEN:
            layers += [nn.Linear(d, w), nn.ReLU()]
            d = w
        self.mlp = nn.Sequential(*layers)
        self.mu = nn.Linear(d, A)
        if stochastic:
            self.log_std = nn.Linear(d, A)

    def trunk(self, motion, forces):
        _, (h, _) = self.lstm(forces)
        return self.mlp(torch.cat([motion, self.force_proj(h[-1])], 1))

    def forward(self, motion, forces, eps=None):
        h = self.trunk(motion, forces)
        mu = self.mu(h)
        if eps is None:
            return torch.tanh(mu), None
        std = torch.clamp(self.log_std(h), -20.0, 2.0).exp()
        dist = Normal(mu, std)
        u = mu + std * eps  # rsample with the given noise
        logp = dist.log_prob(u).sum(1) - (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(1)
        return torch.tanh(u), logp


class Critic(nn.Module):
    def __init__(self):
        super().__init__()
        self.lstm = nn.LSTM(C, H, batch_first=True)
        self.force_proj = nn.Linear(H, FEAT)
        layers, d = [], M + FEAT + A
        for w in HIDDEN:
            layers += [nn.Linear(d, w), nn.ReLU()]
            d = w
        layers.append(nn.Linear(d, 1))
        self.mlp = nn.Sequential(*layers)

    def forward(self, motion, forces, action):
        _, (h, _) = self.lstm(forces)
        return self.mlp(torch.cat([motion, self.force_proj(h[-1]), action], 1)).squeeze(1)


def fill(modules):
    """Every parameter from the formula, tensors numbered in sorted full-name order."""
    named = sorted((f"{prefix}.{n}", p) for prefix, m in modules.items() for n, p in m.named_parameters())
    with torch.no_grad():
        for t, (name, p) in enumerate(named):
            scale = 0.5 / math.sqrt(p.shape[1]) if p.dim() == 2 else 0.1
            p.copy_(f32(wave(p.numel(), 0.37 + 1.9 * t, 0.713, scale)).reshape(p.shape))


def batch():
    def mat(rows, cols, phase, step, amp=1.0):
        return f32(wave(rows * cols, phase, step, amp)).reshape(rows, cols)

    return {
        "motion": mat(B, M, 1.1, 0.37),
        "forces": mat(B, T * C, 2.3, 0.21, 5.0).reshape(B, T, C),
        "action": mat(B, A, 0.7, 0.53, 0.9),
        "reward": f32(wave(B, 0.2, 1.3)),
        "done": f32([1.0 if b % 5 == 4 else 0.0 for b in range(B)]),
        "next_motion": mat(B, M, 1.9, 0.41),
        "next_forces": mat(B, T * C, 0.4, 0.29, 5.0).reshape(B, T, C),
    }


def noise(update, which, amp):
    """The standard-normal stand-in of update `update` (0-based): `next` or `pi`."""
    phase = {"next": 0.9, "pi": 2.1}[which] + 0.5 * update
    return f32(wave(B * A, phase, 0.77 if which == "next" else 0.67, amp)).reshape(B, A)


def summary(t):
    flat = t.detach().reshape(-1)
    n = flat.numel()
    idx = [0, n // 3, (2 * n) // 3, n - 1]
    return {"norm": flat.norm().item(), "at": [[i, flat[i].item()] for i in idx]}


def grads(modules):
    return {f"{prefix}.{n}": summary(p.grad) for prefix, m in modules.items() for n, p in m.named_parameters()}


def params(modules):
    return {f"{prefix}.{n}": summary(p) for prefix, m in modules.items() for n, p in m.named_parameters()}


def polyak(online, target):
    with torch.no_grad():
        for p, pt in zip(online.parameters(), target.parameters()):
            pt.mul_(POLYAK).add_((1 - POLYAK) * p)


def copy_of(module, make):
    other = make()
    other.load_state_dict(module.state_dict())
    return other


def sac():
    actor, c1, c2 = Actor(True), Critic(), Critic()
    fill({"actor": actor, "critic1": c1, "critic2": c2})
    t1, t2 = copy_of(c1, Critic), copy_of(c2, Critic)
    log_alpha = torch.tensor([math.log(ALPHA0)], dtype=torch.float32).to(torch.float64).requires_grad_()
    actor_opt = torch.optim.Adam(actor.parameters(), lr=ACTOR_LR)
    critic_opt = torch.optim.Adam(list(c1.parameters()) + list(c2.parameters()), lr=CRITIC_LR)
    alpha_opt = torch.optim.Adam([log_alpha], lr=ALPHA_LR)
    bt = batch()
    out = []
    for u in range(2):
        alpha = log_alpha.exp().detach()
        with torch.no_grad():
            a2, logp2 = actor(bt["next_motion"], bt["next_forces"], noise(u, "next", 1.2))
            qt = torch.min(t1(bt["next_motion"], bt["next_forces"], a2), t2(bt["next_motion"], bt["next_forces"], a2))
            y = bt["reward"] + GAMMA * (1 - bt["done"]) * (qt - alpha * logp2)
        q1 = c1(bt["motion"], bt["forces"], bt["action"])
        q2 = c2(bt["motion"], bt["forces"], bt["action"])
        critic_loss = ((q1 - y) ** 2).mean() + ((q2 - y) ** 2).mean()
        critic_opt.zero_grad()
        critic_loss.backward()
        critic_grads = grads({"critic1": c1, "critic2": c2})
        critic_opt.step()

        a_pi, logp = actor(bt["motion"], bt["forces"], noise(u, "pi", 1.2))
        q_pi = torch.min(c1(bt["motion"], bt["forces"], a_pi), c2(bt["motion"], bt["forces"], a_pi))
        actor_loss = (alpha * logp - q_pi).mean()
        actor_opt.zero_grad()
        actor_loss.backward()
        actor_grads = grads({"actor": actor})
        actor_opt.step()

        alpha_loss = -(log_alpha * (logp + (-A)).detach()).mean()
        alpha_opt.zero_grad()
        alpha_loss.backward()
        alpha_opt.step()
        polyak(c1, t1)
        polyak(c2, t2)
        out.append({
            "critic_loss": critic_loss.item(),
            "actor_loss": actor_loss.item(),
            "alpha_loss": alpha_loss.item(),
            "alpha": alpha.item(),
            "critic_grads": critic_grads,
            "actor_grads": actor_grads,
        })
    final = params({"actor": actor, "critic1": c1, "critic2": c2, "critic1_target": t1, "critic2_target": t2})
    final["log_alpha"] = summary(log_alpha)
    return {"updates": out, "final": final}


def td3():
    actor, c1, c2 = Actor(False), Critic(), Critic()
    fill({"actor": actor, "critic1": c1, "critic2": c2})
    ta, t1, t2 = copy_of(actor, lambda: Actor(False)), copy_of(c1, Critic), copy_of(c2, Critic)
    actor_opt = torch.optim.Adam(actor.parameters(), lr=ACTOR_LR)
    critic_opt = torch.optim.Adam(list(c1.parameters()) + list(c2.parameters()), lr=CRITIC_LR)
    bt = batch()
    out = []
    for u in range(2):
        with torch.no_grad():
            a2, _ = ta(bt["next_motion"], bt["next_forces"])
            smooth = (POLICY_NOISE * noise(u, "next", 3.0)).clamp(-NOISE_CLIP, NOISE_CLIP)
            a2 = (a2 + smooth).clamp(-1.0, 1.0)
            qt = torch.min(t1(bt["next_motion"], bt["next_forces"], a2), t2(bt["next_motion"], bt["next_forces"], a2))
            y = bt["reward"] + GAMMA * (1 - bt["done"]) * qt
        q1 = c1(bt["motion"], bt["forces"], bt["action"])
        q2 = c2(bt["motion"], bt["forces"], bt["action"])
        critic_loss = ((q1 - y) ** 2).mean() + ((q2 - y) ** 2).mean()
        critic_opt.zero_grad()
        critic_loss.backward()
        record = {"critic_loss": critic_loss.item(), "critic_grads": grads({"critic1": c1, "critic2": c2})}
        critic_opt.step()
        if (u + 1) % POLICY_DELAY == 0:
            a_pi, _ = actor(bt["motion"], bt["forces"])
            actor_loss = -c1(bt["motion"], bt["forces"], a_pi).mean()
            actor_opt.zero_grad()
            actor_loss.backward()
            record["actor_loss"] = actor_loss.item()
            record["actor_grads"] = grads({"actor": actor})
            actor_opt.step()
            polyak(c1, t1)
            polyak(c2, t2)
            polyak(actor, ta)
        out.append(record)
    final = params({"actor": actor, "critic1": c1, "critic2": c2, "critic1_target": t1,
                    "critic2_target": t2, "actor_target": ta})
    return {"updates": out, "final": final}


def names():
    mods = {"actor": Actor(True), "critic1": Critic(), "critic2": Critic()}
    return {f"{p}.{k}": list(v.shape) for p, m in mods.items() for k, v in m.state_dict().items()}


def main():
    result = {
        "_comment": "Printed by `bench/.venv/bin/python bench/torch_reference.py` (torch "
        + torch.__version__ + ", float64); compared by learner/tests/learner/reference.rs.",
        "names": names(),
        "sac": sac(),
        "td3": td3(),
    }
    json.dump(result, sys.stdout, indent=1)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
