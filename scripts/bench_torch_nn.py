#!/usr/bin/env python3
"""PyTorch side of loop-nn's benchmarks W1-W3 (see crates/loop-nn/benches/nn.rs).

Same shapes and work as the Rust benchmarks, written the way PyTorch users write them (eager,
float32, CPU). Prints one JSON object per workload: {"name", "ms" (median per iteration),
"ms_min", "iters"}. Needs torch (not a project dependency: install it outside the repository and
point PYTHONPATH at it). Threads are pinned to 2 by default (--threads).
"""
import argparse
import copy
import itertools
import json
import math
import statistics
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


def timeit(fn, warmup_s, measure_s):
    """Median and minimum of per-iteration times over batches of iterations."""
    t_end = time.perf_counter() + warmup_s
    n = 0
    while time.perf_counter() < t_end or n < 3:
        fn()
        n += 1
    per = max(warmup_s / n, 1e-6)
    batch = max(1, int(0.05 / per))
    samples = []
    t_end = time.perf_counter() + measure_s
    while time.perf_counter() < t_end or len(samples) < 10:
        t0 = time.perf_counter()
        for _ in range(batch):
            fn()
        samples.append((time.perf_counter() - t0) / batch)
    return statistics.median(samples) * 1e3, min(samples) * 1e3, batch * len(samples)


class EnsembleLinear(nn.Module):
    """Weights [E, in, out], biases [E, 1, out]; one batched matmul."""

    def __init__(self, e, k, m):
        super().__init__()
        self.weight = nn.Parameter(torch.randn(e, k, m) / (2 * math.sqrt(k)))
        self.bias = nn.Parameter(torch.zeros(e, 1, m))

    def forward(self, x):
        return torch.baddbmm(self.bias, x, self.weight)


class Ensemble(nn.Module):
    def __init__(self, e, widths):
        super().__init__()
        self.layers = nn.ModuleList(
            EnsembleLinear(e, k, m) for k, m in zip(widths[:-1], widths[1:])
        )

    def forward(self, x):
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i + 1 < len(self.layers):
                x = F.silu(x)
        return x


W1_WIDTHS = [23, 200, 200, 200, 200, 36]


def w1_flops():
    return 2 * 5 * 1200 * sum(k * m for k, m in zip(W1_WIDTHS[:-1], W1_WIDTHS[1:]))


def bench_w1(args):
    net = Ensemble(5, W1_WIDTHS)
    x = torch.randn(5, 1200, 23)

    def step():
        with torch.no_grad():
            net(x)

    return timeit(step, args.warmup, args.measure)


def mlp(sizes, out_act=None):
    layers = []
    for i, (k, m) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(k, m))
        if i + 2 < len(sizes):
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Actor(nn.Module):
    def __init__(self, obs_dim, act_dim):
        super().__init__()
        self.net = mlp([obs_dim, 256, 256, 2 * act_dim])
        self.act_dim = act_dim

    def forward(self, obs):
        mu, log_std = self.net(obs).chunk(2, dim=-1)
        log_std = torch.clamp(log_std, -20, 2)
        std = torch.exp(log_std)
        u = mu + std * torch.randn_like(mu)
        logp = torch.distributions.Normal(mu, std).log_prob(u).sum(-1)
        logp -= (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1)
        return torch.tanh(u), logp


class Q(nn.Module):
    def __init__(self, in_dim):
        super().__init__()
        self.net = mlp([in_dim, 256, 256, 1])

    def forward(self, obs, act):
        return self.net(torch.cat([obs, act], dim=-1)).squeeze(-1)


def bench_w2(args):
    obs_dim, act_dim, n = 17, 6, 256
    actor = Actor(obs_dim, act_dim)
    q1, q2 = Q(obs_dim + act_dim), Q(obs_dim + act_dim)
    q1_t, q2_t = copy.deepcopy(q1), copy.deepcopy(q2)
    for p in itertools.chain(q1_t.parameters(), q2_t.parameters()):
        p.requires_grad = False
    q_params = list(itertools.chain(q1.parameters(), q2.parameters()))
    log_alpha = torch.zeros((), requires_grad=True)
    pi_opt = torch.optim.Adam(actor.parameters(), lr=3e-4)
    q_opt = torch.optim.Adam(q_params, lr=3e-4)
    a_opt = torch.optim.Adam([log_alpha], lr=3e-4)
    target_entropy = -act_dim
    obs, next_obs = torch.randn(n, obs_dim), torch.randn(n, obs_dim)
    act = torch.tanh(torch.randn(n, act_dim))
    rew, done = torch.randn(n), torch.zeros(n)
    gamma, tau = 0.99, 0.005
    targ_pairs = list(zip(itertools.chain(q1_t.parameters(), q2_t.parameters()), q_params))

    def step():
        alpha = log_alpha.detach().exp()
        # Critics.
        with torch.no_grad():
            a2, logp2 = actor(next_obs)
            tq = torch.min(q1_t(next_obs, a2), q2_t(next_obs, a2))
            y = rew + gamma * (1 - done) * (tq - alpha * logp2)
        loss_q = ((q1(obs, act) - y) ** 2).mean() + ((q2(obs, act) - y) ** 2).mean()
        q_opt.zero_grad()
        loss_q.backward()
        q_opt.step()
        # Actor, with the critics frozen.
        for p in q_params:
            p.requires_grad = False
        a, logp = actor(obs)
        loss_pi = (alpha * logp - torch.min(q1(obs, a), q2(obs, a))).mean()
        pi_opt.zero_grad()
        loss_pi.backward()
        pi_opt.step()
        for p in q_params:
            p.requires_grad = True
        # Temperature.
        loss_a = -(log_alpha * (logp.detach() + target_entropy)).mean()
        a_opt.zero_grad()
        loss_a.backward()
        a_opt.step()
        # Polyak.
        with torch.no_grad():
            for pt, p in targ_pairs:
                pt.mul_(1 - tau)
                pt.add_(tau * p)

    return timeit(step, args.warmup, args.measure)


def bench_w3(args):
    net = Ensemble(5, W1_WIDTHS)
    d = 18
    max_lv, min_lv = torch.full((d,), 0.5), torch.full((d,), -10.0)
    decays = [2.5e-5, 5e-5, 7.5e-5, 7.5e-5, 1e-4]
    groups = [{"params": [layer.weight], "weight_decay": wd} for layer, wd in zip(net.layers, decays)]
    groups.append({"params": [layer.bias for layer in net.layers], "weight_decay": 0.0})
    opt = torch.optim.Adam(groups, lr=1e-3)
    x, y = torch.randn(5, 256, 23), torch.randn(5, 256, d)

    def step():
        out = net(x)
        mean, raw = out[..., :d], out[..., d:]
        lv = max_lv - F.softplus(max_lv - raw)
        lv = min_lv + F.softplus(lv - min_lv)
        loss = (((mean - y) ** 2) * torch.exp(-lv) + lv).mean(dim=(1, 2)).sum()
        opt.zero_grad()
        loss.backward()
        opt.step()

    return timeit(step, args.warmup, args.measure)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--warmup", type=float, default=1.0, help="seconds per workload")
    ap.add_argument("--measure", type=float, default=3.0, help="seconds per workload")
    ap.add_argument("--only", default="w1,w2,w3")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    benches = {"w1": bench_w1, "w2": bench_w2, "w3": bench_w3}
    for name in args.only.split(","):
        ms, ms_min, iters = benches[name](args)
        rec = {"name": name, "ms": ms, "ms_min": ms_min, "iters": iters,
               "torch": torch.__version__, "threads": torch.get_num_threads()}
        if name == "w1":
            rec["gflops"] = w1_flops() / (ms * 1e-3) / 1e9
        print(json.dumps(rec), flush=True)


if __name__ == "__main__":
    main()
