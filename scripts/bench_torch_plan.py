#!/usr/bin/env python3
"""PyTorch side of `loop-rl bench plan`: the same ARC arithmetic, eager, on CPU.

Table 3 settings (H 3, N 100 Gaussian candidates plus floor(0.05 N) = 5 from the actor, P 4,
5 iterations), 5 elite members of 4x200 SiLU (17 + 6 -> 2 (17 + 1)), 256x256 actor and twin
critic, random weights.
Per call: shift the warm start; roll the deterministic actor through the model (a random elite per
row and step); per iteration sample truncated Gaussians with the PETS variance bound, score every
candidate in every elite x particle (standardised inputs, one batched matmul per layer, the
double-softplus log-variance bounds, mean + exp(logvar / 2) eps, s + ds), terminal twin-Q on all
rows (Q1 only), average, exp((R - max R) / eta) weights, mean / variance update with momentum; draw
the executed candidate. Prints one JSON object like `loop-rl bench plan --json`.

As in loop-rl, the first model step is evaluated once per (member, candidate) and sampled P times
(its P particles share the input); `--naive` evaluates it once per particle as the authors' code.

Run with PYTHONPATH pointing at a PyTorch install; never installed by setup or CI.
"""

import argparse
import json
import math
import time

import torch
import torch.nn.functional as F


def ensemble(k, widths, gen):
    ws, bs = [], []
    for i, o in zip(widths[:-1], widths[1:]):
        std = 1.0 / (2.0 * math.sqrt(i))
        w = torch.empty(k, i, o)
        torch.nn.init.trunc_normal_(w, std=std, a=-2 * std, b=2 * std, generator=gen)
        ws.append(w)
        bs.append(torch.zeros(k, 1, o))
    return ws, bs


def forward(ws, bs, x, hidden):
    # x: [k, rows, in] (or [rows, in], shared by the members)
    for i, (w, b) in enumerate(zip(ws, bs)):
        if x.dim() == 2:
            x = torch.matmul(x, w) + b
        else:
            x = torch.baddbmm(b, x, w)
        if i + 1 < len(ws):
            x = hidden(x)
    return x


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--env-dims", default="17,6")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--calls", type=int, default=60)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument(
        "--naive",
        action="store_true",
        help="evaluate the first step once per particle (as the authors' code) instead of once per candidate",
    )
    args = ap.parse_args()
    o, a = (int(v) for v in args.env_dims.split(","))
    torch.set_num_threads(args.threads)
    gen = torch.Generator().manual_seed(0)
    torch.manual_seed(1)

    H, N, P, iters, beta, eta, alpha, gamma = 3, 100, 4, 5, 0.05, 1.0, 0.1, 0.99
    K = 5
    # spec §2.4 step 3 (and the authors' ARC): N Gaussian sequences plus floor(beta*N) actor ones
    n_act = int(math.floor(beta * N))
    n_gauss = N
    C = n_gauss + n_act
    d = o + a
    mw, mb = ensemble(K, [d, 200, 200, 200, 200, 2 * (o + 1)], gen)
    qw, qb = ensemble(2, [d, 256, 256, 1], gen)
    # terminal_q = q1: only the first critic is evaluated
    q1w = [w[0] for w in qw]
    q1b = [b[0] for b in qb]
    aw, ab = ensemble(1, [o, 256, 256, 2 * a], gen)
    aw = [w[0] for w in aw]
    ab = [b[0, 0] for b in ab]
    in_mean = torch.empty(d).uniform_(-0.1, 0.1, generator=gen)
    in_inv_std = torch.empty(d).uniform_(0.5, 2.0, generator=gen)
    lo_lv = torch.full((o + 1,), -10.0)
    hi_lv = torch.full((o + 1,), 0.5)
    low, high = -torch.ones(a), torch.ones(a)
    init_var = ((high - low) ** 2 / 16).expand(H, a).clone()
    obs = torch.empty(o).uniform_(-1, 1, generator=gen)
    solution = torch.zeros(H, a)

    def model_step(s, u, particles=1):
        # s: [K, rows, o], u: [K, rows, a]; with particles > 1 each input row is sampled
        # `particles` times (rows r*particles + p of the output).
        x = (torch.cat([s, u], -1) - in_mean) * in_inv_std
        y = forward(mw, mb, x, F.silu)
        mean, lv = y[..., : o + 1], y[..., o + 1 :]
        lv = hi_lv - F.softplus(hi_lv - lv)
        lv = lo_lv + F.softplus(lv - lo_lv)
        std = torch.exp(0.5 * lv)
        if particles > 1:
            mean = mean.repeat_interleave(particles, 1)
            std = std.repeat_interleave(particles, 1)
            s = s.repeat_interleave(particles, 1)
        y = mean + std * torch.randn_like(mean)
        return s + y[..., :o], y[..., o]

    def actor_det(s):
        y = forward(aw, ab, s, F.relu)
        return torch.tanh(y[..., :a]) * (high - low) / 2 + (high + low) / 2

    def plan():
        nonlocal solution
        mean = torch.cat([solution[1:], solution[-1:]], 0)
        var = init_var.clone()
        # actor candidates
        s = obs.expand(n_act, o)
        acts = []
        for t in range(H):
            u = actor_det(s)
            acts.append(u)
            if t + 1 < H:
                nxt, _ = model_step(s.expand(K, n_act, o), u.expand(K, n_act, a))
                pick = torch.randint(0, K, (n_act,))
                s = nxt[pick, torch.arange(n_act)]
        actor_seq = torch.stack(acts, 1)  # [n_act, H, a]
        s0 = obs.expand(K, C * P, o)
        for _ in range(iters):
            bound = torch.minimum((mean - low) / 2, (high - mean) / 2).clamp_min(0)
            std = torch.minimum(var, bound**2).sqrt()
            z = torch.empty(n_gauss, H, a)
            torch.nn.init.trunc_normal_(z, a=-2.0, b=2.0)
            gauss = (mean + std * z).clamp(low, high)
            cand = torch.cat([actor_seq, gauss], 0)  # [C, H, a]
            rows = cand.repeat_interleave(P, 0).unsqueeze(0).expand(K, C * P, H, a)
            s = s0
            ret = torch.zeros(K, C * P)
            disc = 1.0
            for t in range(H - 1):
                if t == 0 and not args.naive:
                    # all particles of a candidate share (s0, a_1): one forward per candidate
                    first = cand[:, 0].unsqueeze(0).expand(K, C, a)
                    s, r = model_step(obs.expand(K, C, o), first, P)
                else:
                    s, r = model_step(s, rows[:, :, t])
                ret = ret + disc * r
                disc *= gamma
            q = forward(q1w, q1b, torch.cat([s, rows[:, :, H - 1]], -1).reshape(-1, d), F.relu)
            ret = ret + disc * q[:, 0].reshape(K, C * P)
            score = ret.reshape(K, C, P).mean(-1).mean(0)
            w = torch.softmax((score - score.max()) / eta, 0)
            new_mean = (w[:, None, None] * cand).sum(0)
            new_var = (w[:, None, None] * (cand - new_mean) ** 2).sum(0)
            var = alpha * var + (1 - alpha) * new_var
            mean = new_mean
        pick = torch.multinomial(w, 1).item()
        solution = cand[pick].clone()
        return solution[0]

    times = []
    checksum = 0.0
    with torch.no_grad():
        for i in range(args.warmup + args.calls):
            t = time.perf_counter()
            act = plan()
            dt = time.perf_counter() - t
            checksum += float(act.sum())
            if i >= args.warmup:
                times.append(dt)
    times.sort()
    med = times[len(times) // 2]
    print(
        json.dumps(
            {
                "bench": "plan",
                "impl": "pytorch",
                "first_step": "per particle" if args.naive else "per candidate",
                "torch": torch.__version__,
                "threads": torch.get_num_threads(),
                "calls": args.calls,
                "hz": 1.0 / med,
                "ms_per_call": med * 1e3,
                "ms_p10": times[len(times) // 10] * 1e3,
                "ms_p90": times[len(times) * 9 // 10] * 1e3,
                "checksum": checksum,
            }
        )
    )


if __name__ == "__main__":
    main()
