#!/usr/bin/env python3
"""PyTorch reference of dpx's training steps, for `dpx bench train`.

The same networks (hidden layers Linear -> exact GELU -> LayerNorm(eps 1e-6),
a plain Linear last), batch, losses and optimizer (Adam, lr 3e-4) as dpx's
trainer, one thread, in float32:

  proposer           flow matching: MSE of v(s, g, x_t, t) against x1 - x0
  critic-transitive  twin critic, two target forwards on the 2B midpoint
                     halves, target = product of the halves (exact gamma^m
                     for one-step halves), expectile and distance weights,
                     BCE on logits, Adam, Polyak (tau 0.005)
  critic-iql         twin Q and V: V by expectile regression toward the
                     targets' min, Q toward r + gamma mask V(s'), Adam over
                     both, Polyak of the Q targets
  critic-q-learning  twin Q toward r + gamma mask max over K' = 8 banked
                     proposer candidates of the targets' min, Adam, Polyak;
                     plus the bank's renewal: K = 10 Euler steps of a frozen
                     proposer (same width) for batch / 8 transitions x K'

Batches are drawn ahead of time (a pool cycled through), so this measures
the step alone; dpx's figures include sampling its batches from a dataset.
Adam is PyTorch's fused CPU Adam where available, Polyak `_foreach_lerp_`:
the fastest stock forms.

Needs `torch` (a multi-GB install, only for this benchmark):
  python3 -m venv torch-venv && torch-venv/bin/pip install torch numpy
  torch-venv/bin/python scripts/torch_train_bench.py --json
"""

import argparse
import json
import math
import os
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

DIMS = {"pointmaze": (2, 2), "paper": (29, 8)}  # (obs = goal dim, action dim)
CASES = ("proposer", "critic-transitive", "critic-iql", "critic-q-learning")
GAMMA, TAU, EXPECTILE_TRL, LAMBDA, EXPECTILE_IQL, LR = 0.99, 0.005, 0.7, 0.7, 0.9, 3e-4
# Q-learning's backup: candidates per next state, Euler steps, uses per banked transition.
BACKUP_CANDIDATES, FLOW_STEPS, REUSE = 8, 10, 8


def mlp(inp, width, depth, out):
    layers, w = [], inp
    for _ in range(depth):
        layers += [nn.Linear(w, width), nn.GELU(approximate="none"), nn.LayerNorm(width, eps=1e-6)]
        w = width
    layers.append(nn.Linear(w, out))
    net = nn.Sequential(*layers)
    for m in net:
        if isinstance(m, nn.Linear):
            nn.init.xavier_uniform_(m.weight)
            nn.init.zeros_(m.bias)
    return net


def adam(params):
    try:
        return torch.optim.Adam(params, lr=LR, fused=True)
    except (RuntimeError, TypeError):
        return torch.optim.Adam(params, lr=LR)


def polyak(target, online):
    with torch.no_grad():
        torch._foreach_lerp_(list(target.parameters()), list(online.parameters()), TAU)


def adam_step(opt, loss, targets=(), online=()):
    """One Adam step on `loss`, then each target network's Polyak update."""
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    for t, o in zip(targets, online):
        polyak(t, o)


def proposer(od, ad, width, batch, pool):
    net = mlp(2 * od + ad + 1, width, 3, ad)
    opt = adam(net.parameters())
    data = []
    for _ in range(pool):
        s, g = torch.randn(batch, od), torch.randn(batch, od)
        x1 = torch.rand(batch, ad) * 2 - 1
        x0, t = torch.randn(batch, ad), torch.rand(batch, 1)
        x = torch.cat([s, g, (1 - t) * x0 + t * x1, t], 1)
        data.append((x, x1 - x0))

    def step(k):
        x, target = data[k % pool]
        loss = F.mse_loss(net(x), target)
        adam_step(opt, loss)

    return step


def twin(inp, width, members=2):
    online = nn.ModuleList(mlp(inp, width, 3, 1) for _ in range(members))
    target = nn.ModuleList(mlp(inp, width, 3, 1) for _ in range(members))
    target.load_state_dict(online.state_dict())
    for p in target.parameters():
        p.requires_grad_(False)
    return online, target


def critic_transitive(od, ad, width, batch, pool):
    inp = 2 * od + ad
    online, target = twin(inp, width)
    opt = adam(online.parameters())
    log_gamma = math.log(GAMMA)
    data = []
    for _ in range(pool):
        main, halves = torch.randn(batch, inp), torch.randn(2 * batch, inp)
        k = torch.randint(0, 200, (batch,))
        m = torch.where(k >= 2, 1 + (torch.rand(batch) * (k - 1).clamp(min=1)).long(), torch.zeros_like(k))
        m = torch.minimum(m, k)
        data.append((main, halves, m.float(), (k - m).float()))

    def step(j):
        main, halves, m1, m2 = data[j % pool]
        loss = 0.0
        with torch.no_grad():
            tq = [torch.sigmoid(t(halves)).view(batch, 2) for t in target]
        for net, q_halves in zip(online, tq):
            logit = net(main).view(batch)
            with torch.no_grad():
                first = torch.where(m1 <= 1, GAMMA ** m1, q_halves[:, 0])
                second = torch.where(m2 <= 1, GAMMA ** m2, q_halves[:, 1])
                y = (first * second).clamp(1e-6, 1.0)
                d = torch.log(y) / log_gamma
                up = y > torch.sigmoid(logit)
                w = torch.where(up, EXPECTILE_TRL, 1 - EXPECTILE_TRL) * (1.0 / (1.0 + d)) ** LAMBDA
            loss = loss + (w * F.binary_cross_entropy_with_logits(logit, y, reduction="none")).mean()
        adam_step(opt, loss, target, online)

    return step


def critic_iql(od, ad, width, batch, pool):
    inp = 2 * od + ad
    online, target = twin(inp, width)
    value = mlp(2 * od, width, 3, 1)
    opt = adam(list(online.parameters()) + list(value.parameters()))
    data = []
    for _ in range(pool):
        success = torch.rand(batch) < 0.2
        data.append(
            (
                torch.randn(batch, inp),
                torch.randn(batch, 2 * od),
                torch.randn(batch, 2 * od),
                success.float() - 1.0,
                1.0 - success.float(),
            )
        )

    def step(j):
        qa, v_in, v_next, reward, mask = data[j % pool]
        with torch.no_grad():
            qmin = torch.minimum(*(t(qa).view(batch) for t in target))
            vn = value(v_next).view(batch)
        v = value(v_in).view(batch)
        diff = qmin - v
        weight = torch.where(diff < 0, 1 - EXPECTILE_IQL, EXPECTILE_IQL)
        v_loss = (weight * diff * diff).mean()
        y = reward + GAMMA * mask * vn
        q_loss = sum(F.mse_loss(net(qa).view(batch), y) for net in online)
        loss = v_loss + q_loss
        adam_step(opt, loss, target, online)

    return step


def critic_q_learning(od, ad, width, batch, pool):
    inp, k = 2 * od + ad, BACKUP_CANDIDATES
    online, target = twin(inp, width)
    frozen = mlp(2 * od + ad + 1, width, 3, ad)
    for p in frozen.parameters():
        p.requires_grad_(False)
    opt = adam(online.parameters())
    fresh = -(-batch // REUSE) * k
    data = []
    for _ in range(pool):
        success = torch.rand(batch) < 0.2
        qa, nxt, ctx = torch.randn(batch, inp), torch.randn(batch * k, inp), torch.randn(fresh, 2 * od)
        data.append((qa, nxt, ctx, success.float() - 1.0, 1.0 - success.float()))

    def step(j):
        qa, nxt, ctx, reward, mask = data[j % pool]
        with torch.no_grad():
            a = torch.randn(fresh, ad)
            for n in range(FLOW_STEPS):
                t = torch.full((fresh, 1), n / FLOW_STEPS)
                a = a + frozen(torch.cat([ctx, a, t], 1)) / FLOW_STEPS
            a.clamp_(-1.0, 1.0)
            qn = torch.minimum(*(t(nxt).view(batch, k) for t in target)).max(1).values
            y = reward + GAMMA * mask * qn
        loss = sum(F.mse_loss(net(qa).view(batch), y) for net in online)
        adam_step(opt, loss, target, online)

    return step


BUILD = {
    "proposer": proposer,
    "critic-transitive": critic_transitive,
    "critic-iql": critic_iql,
    "critic-q-learning": critic_q_learning,
}


def measure(case, dims, width, batch, seconds, warmup, sync):
    od, ad = DIMS[dims]
    step = BUILD[case](od, ad, width, batch, pool=16)
    for k in range(warmup):
        step(k)
    if sync:
        # `dpx bench train` starts both timed runs at once.
        print("ready", flush=True)
        sys.stdin.readline()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        step(n)
        n += 1
    return n / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cases", default=",".join(CASES), help="comma-separated: " + ", ".join(CASES))
    ap.add_argument("--dims", default="pointmaze,paper", help="comma-separated: pointmaze (2, 2, 2), paper (29, 29, 8)")
    ap.add_argument("--widths", default="256,512", help="hidden widths (3 layers each)")
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--seconds", type=float, default=5.0, help="timed seconds per case")
    ap.add_argument("--warmup", type=int, default=20, help="untimed steps per case")
    ap.add_argument("--cpu", type=int, help="pin to this core")
    ap.add_argument("--json", action="store_true", help='print {"results": [...]}')
    ap.add_argument("--sync", action="store_true", help="before each timed run, print 'ready' and wait for a line on stdin")
    a = ap.parse_args()
    torch.set_num_threads(1)
    if a.cpu is not None:
        os.sched_setaffinity(0, {a.cpu})
    results = []
    for case in a.cases.split(","):
        for dims in a.dims.split(","):
            for width in (int(w) for w in a.widths.split(",")):
                sps = measure(case, dims, width, a.batch, a.seconds, a.warmup, a.sync)
                results.append({"case": case, "dims": dims, "width": width, "batch": a.batch, "steps_per_s": sps})
                if not a.json:
                    print(f"{case:<18} {dims:<9} {width:>4}  {sps:8.1f} steps/s", flush=True)
    if a.json:
        json.dump({"results": results, "torch": torch.__version__}, sys.stdout)
        print()


if __name__ == "__main__":
    main()
