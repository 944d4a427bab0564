#!/usr/bin/env python3
"""PyTorch side of `loop-rl bench fit` (crates/loop-rl/src/bench_fit.rs; scripts/bench_fit.sh runs both).

The same training as `DynamicsModel::fit` (spec §2.3), written the way the PETS/LOOP PyTorch code
writes it (eager, float32, CPU): E members with weights [E, in, out] (one baddbmm per layer),
SiLU, mean and log-variance heads with the double-softplus bounds (-10, 0.5), Gaussian NLL
averaged over rows and dims and summed over members, per-layer L2 `decay * sum(W^2) / 2` in the
loss, Adam lr 1e-3, batch 256, a random 20 % hold-out (capped at 5000 rows), inputs standardised
on the training split, each member its own shuffle, early stopping when no member improves its
hold-out MSE by more than 1 % for 5 epochs, the best weights restored.

Reads the raw float32 files that `loop-rl bench fit --write-data DIR` writes (DIR/meta.json, obs.f32, actions.f32,
rewards.f32, next_obs.f32), so it needs torch only (no numpy). Prints one JSON object:
{"fixed_epochs", "fixed_seconds", "seconds_per_epoch", "fit_epochs", "fit_seconds",
"fit_seconds_per_epoch", "elite_holdout_mse"}. Threads are pinned with --threads (default 2).
torch is not a project dependency: install it outside the repository, point PYTHONPATH at it.
"""
import argparse
import json
import math
import os
import time

import torch
import torch.nn.functional as F


def load(d, name, cols):
    with open(os.path.join(d, name), "rb") as f:
        t = torch.frombuffer(bytearray(f.read()), dtype=torch.float32)
    return t.reshape(-1, cols) if cols > 1 else t


def trunc_normal(shape, std, gen):
    t = torch.empty(shape)
    torch.nn.init.trunc_normal_(t, 0.0, std, -2 * std, 2 * std, generator=gen)
    return t


class Ensemble(torch.nn.Module):
    def __init__(self, e, widths, out_dim, gen):
        super().__init__()
        self.w = torch.nn.ParameterList()
        self.b = torch.nn.ParameterList()
        for k, m in zip(widths[:-1], widths[1:]):
            self.w.append(torch.nn.Parameter(trunc_normal((e, k, m), 1 / (2 * math.sqrt(k)), gen)))
            self.b.append(torch.nn.Parameter(torch.zeros(e, 1, m)))
        self.d = out_dim
        self.register_buffer("min_lv", torch.full((out_dim,), -10.0))
        self.register_buffer("max_lv", torch.full((out_dim,), 0.5))

    def forward(self, x):
        for i, (w, b) in enumerate(zip(self.w, self.b)):
            x = torch.baddbmm(b, x, w)
            if i + 1 < len(self.w):
                x = F.silu(x)
        mean, raw = x[..., : self.d], x[..., self.d :]
        lv = self.max_lv - F.softplus(self.max_lv - raw)
        lv = self.min_lv + F.softplus(lv - self.min_lv)
        return mean, lv


def fit(net, opt, x, y, decays, args, max_epochs, patience, gen):
    """One training call; returns (epochs, seconds, kept hold-out MSE per member)."""
    t0 = time.perf_counter()
    n = x.shape[0]
    e = args.members
    n_hold = min(int(n * 0.2), 5000)
    perm = torch.randperm(n, generator=gen)
    hold, train = perm[:n_hold], perm[n_hold:]
    mu = x[train].mean(0, keepdim=True)
    sd = x[train].std(0, unbiased=False, keepdim=True)
    sd[sd < 1e-12] = 1.0
    xn = (x - mu) / sd
    xh, yh = xn[hold], y[hold]
    xt, yt = xn[train], y[train]
    nt = xt.shape[0]

    def holdout_mse():
        with torch.no_grad():
            mean, _ = net(xh.unsqueeze(0).expand(e, -1, -1))
            return ((mean - yh) ** 2).mean(dim=(1, 2))

    best = holdout_mse()
    snapshot = [p.detach().clone() for p in net.parameters()]
    since = 0
    epochs = 0
    for epoch in range(1, max_epochs + 1):
        idx = torch.stack([torch.randperm(nt, generator=gen) for _ in range(e)])
        for s in range(0, nt, args.batch):
            bi = idx[:, s : s + args.batch]
            xb, yb = xt[bi], yt[bi]
            mean, lv = net(xb)
            nll = (((mean - yb) ** 2) * torch.exp(-lv) + lv).mean(dim=(1, 2)).sum()
            l2 = sum(dc * (w**2).sum() / 2 for dc, w in zip(decays, net.w))
            loss = nll + l2
            opt.zero_grad()
            loss.backward()
            opt.step()
        epochs = epoch
        mse = holdout_mse()
        gain = (best - mse) / best
        improved = gain > 0.01
        if improved.any():
            best = torch.where(improved, mse, best)
            for p, snap in zip(net.parameters(), snapshot):
                snap[improved] = p.detach()[improved]
            since = 0
        else:
            since += 1
            if since >= patience:
                break
    with torch.no_grad():
        for p, snap in zip(net.parameters(), snapshot):
            p.copy_(snap)
    return epochs, time.perf_counter() - t0, best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True, help="directory written by the Rust benchmark")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--members", type=int, default=7)
    ap.add_argument("--elites", type=int, default=5)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--fixed-epochs", type=int, default=3)
    ap.add_argument("--max-epochs", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    with open(os.path.join(args.data, "meta.json")) as f:
        meta = json.load(f)
    od, ad = meta["obs_dim"], meta["act_dim"]
    obs = load(args.data, "obs.f32", od)
    act = load(args.data, "actions.f32", ad)
    rew = load(args.data, "rewards.f32", 1)
    nxt = load(args.data, "next_obs.f32", od)
    x = torch.cat([obs, act], 1)
    y = torch.cat([nxt - obs, rew.unsqueeze(1)], 1)
    widths = [od + ad] + meta["hidden"] + [2 * (od + 1)]
    decays = meta["weight_decay"]
    out = {}
    for phase, max_epochs, patience in [
        ("fixed", args.fixed_epochs, 10**9),
        ("fit", args.max_epochs, 5),
    ]:
        gen = torch.Generator().manual_seed(args.seed)
        net = Ensemble(args.members, widths, od + 1, gen)
        opt = torch.optim.Adam(net.parameters(), lr=1e-3)
        epochs, secs, mse = fit(net, opt, x, y, decays, args, max_epochs, patience, gen)
        if phase == "fixed":
            out.update(fixed_epochs=epochs, fixed_seconds=secs, seconds_per_epoch=secs / epochs)
        else:
            elite = torch.sort(mse).values[: args.elites].mean().item()
            out.update(
                fit_epochs=epochs,
                fit_seconds=secs,
                fit_seconds_per_epoch=secs / epochs,
                elite_holdout_mse=elite,
            )
    print(json.dumps(out))


if __name__ == "__main__":
    main()
