#!/usr/bin/env python3
"""IQL written apart from dpx, in JAX, to tell a defect of dpx's IQL critic
from the limits of its budget: the same loss, networks, sampling and
optimizer as `dpx train critic --kind iql`, trained on the same data for the
same steps, then both scored on the same held-out episodes.

  python3 scripts/iql_reference.py split --data D.npz --out DIR
      DIR/train.npz (the first 95% of episodes) and DIR/eval.npz (the rest)
  python3 scripts/iql_reference.py train --data DIR/train.npz --steps S --out DIR/reference.npz
  python3 scripts/iql_reference.py to-dpx --reference DIR/reference.npz --out DIR/reference.json
      the reference's weights in dpx's layout, for `dpx import` (then `dpx export`)
  python3 scripts/iql_reference.py compare --eval DIR/eval.npz --bundle BUNDLE \\
      --reference DIR/reference.npz [--evals DIR/eval] --out RESULTS.json

What is the same as dpx's (trainer/src/train/critic.rs and batch.rs): goals
drawn as the start row itself (0.2), a geometric future row of its episode
with p = 1 - gamma (0.5) or a random valid row (0.3); reward success - 1
and mask 1 - success, success being the goal row the start row; V by the
0.9-expectile toward the minimum of the target twin Q on the dataset
action; each Q member toward r + gamma * mask * V(s', g) (the V of before
its update); Polyak targets at 0.005 after each step; observations and
goals standardized by the training set's mean and std (floored at 1e-3);
networks Linear -> exact GELU -> LayerNorm (eps 1e-6) per hidden layer,
Glorot-uniform weights, zero biases; Adam (0.9, 0.999, 1e-8) at a constant
3e-4; batch 256; gamma 0.99. Needs jax, numpy and onnxruntime (not the
tests' requirements: run it from a virtual environment of its own).

The comparison, on pairs (row i, goal row i + d) of held-out episodes with
d uniform in 1..200 inside the episode:
- rank correlation of min_e Q(s_i, a_i, s_{i+d}) with -d: does the critic
  order goals by how far the data says they are;
- action AUC: how often Q ranks the dataset's action above a uniform
  random one at the same (s, g), what reranking asks of a critic;
- the two critics' rank correlation with each other;
- with --evals, their rerank success in OGBench's MuJoCo environment: the
  `python/ogbench_eval.py` results of BC (`bc-n1.json`) and of each critic
  reranking the same proposer's N candidates (`dpx-nN.json`,
  `reference-nN.json`), both through `dpx-edge serve` with int8 bundles.
"""
import argparse
import json
import os
import platform
import sys
import time

import numpy as np

GAMMA = 0.99
EXPECTILE = 0.9
TAU = 0.005
LR = 3e-4
BATCH = 256
LAYER_NORM_EPS = 1e-6
GOALS = (0.2, 0.5, 0.3)  # the start itself, geometric future, random valid row
MAX_DISTANCE = 200


def load(path):
    d = np.load(path)
    obs = d["observations"].astype(np.float32)
    act = d["actions"].astype(np.float32)
    term = d["terminals"].astype(bool)
    if not term[-1]:
        sys.exit(f"{path}: the last row must end an episode")
    ends = np.flatnonzero(term)
    final = np.repeat(ends, np.diff(np.concatenate([[-1], ends])))
    return obs, act, term, final


def split(args):
    obs, act, term, _ = load(args.data)
    ends = np.flatnonzero(term)
    cut = ends[int(len(ends) * 0.95) - 1] + 1
    for name, sl in (("train", slice(0, cut)), ("eval", slice(cut, None))):
        np.savez(f"{args.out}/{name}.npz", observations=obs[sl], actions=act[sl],
                 terminals=term[sl].astype(np.float32))
    print(json.dumps({"train_rows": int(cut), "eval_rows": int(len(obs) - cut)}))


# ------------------------------------------------------------------ networks

def init(rng, widths):
    """Glorot-uniform weights, zero biases, unit LayerNorm gain."""
    layers = []
    for k, (i, o) in enumerate(zip(widths[:-1], widths[1:])):
        limit = np.sqrt(6.0 / (i + o))
        layer = {"w": rng.uniform(-limit, limit, (i, o)).astype(np.float32), "b": np.zeros(o, np.float32)}
        if k < len(widths) - 2:
            layer["gamma"] = np.ones(o, np.float32)
            layer["beta"] = np.zeros(o, np.float32)
        layers.append(layer)
    return layers


def apply(jnp, jax, layers, x):
    for layer in layers[:-1]:
        h = jax.nn.gelu(x @ layer["w"] + layer["b"], approximate=False)
        mean = h.mean(-1, keepdims=True)
        var = ((h - mean) ** 2).mean(-1, keepdims=True)
        x = (h - mean) / jnp.sqrt(var + LAYER_NORM_EPS) * layer["gamma"] + layer["beta"]
    last = layers[-1]
    return (x @ last["w"] + last["b"])[..., 0]


# ------------------------------------------------------------------ training

class Sampler:
    def __init__(self, obs, act, term, final, rng):
        self.obs, self.act, self.final, self.rng = obs, act, final, rng
        self.valid = np.flatnonzero(~term)
        self.mean = obs.mean(0)
        self.std = np.maximum(obs.std(0), 1e-3)

    def norm(self, x):
        return (x - self.mean) / self.std

    def batch(self, rows):
        rng = self.rng
        i = self.valid[rng.integers(0, len(self.valid), rows)]
        p = rng.random(rows) * sum(GOALS)
        u = 1.0 - rng.random(rows)
        geometric = np.minimum(i + 1 + np.floor(np.log(u) / np.log(GAMMA)).astype(np.int64), self.final[i])
        random = self.valid[rng.integers(0, len(self.valid), rows)]
        g = np.where(p < GOALS[0], i, np.where(p < GOALS[0] + GOALS[1], geometric, random))
        success = (g == i).astype(np.float32)
        s, s_next, goal = self.norm(self.obs[i]), self.norm(self.obs[i + 1]), self.norm(self.obs[g])
        return (np.concatenate([s, goal, self.act[i]], 1), np.concatenate([s, goal], 1),
                np.concatenate([s_next, goal], 1), success - 1.0, 1.0 - success)


def train(args):
    import jax
    import jax.numpy as jnp

    obs, act, term, final = load(args.data)
    rng = np.random.default_rng(args.seed)
    sampler = Sampler(obs, act, term, final, rng)
    od, ad = obs.shape[1], act.shape[1]
    hidden = [int(w) for w in args.hidden.split(",")]
    q = [init(rng, [2 * od + ad] + hidden + [1]) for _ in range(2)]
    q = jax.tree.map(lambda *m: jnp.stack(m), *q)
    v = jax.tree.map(jnp.asarray, init(rng, [2 * od] + hidden + [1]))
    zeros = lambda tree: jax.tree.map(jnp.zeros_like, tree)
    state = {"q": q, "q_target": q, "v": v, "q_m": (zeros(q), zeros(q)), "v_m": (zeros(v), zeros(v)),
             "t": jnp.zeros((), jnp.float32)}
    q_all = jax.vmap(lambda p, x: apply(jnp, jax, p, x), in_axes=(0, None))

    def adam(params, grads, moments, t):
        m1 = jax.tree.map(lambda m, g: 0.9 * m + 0.1 * g, moments[0], grads)
        m2 = jax.tree.map(lambda m, g: 0.999 * m + 0.001 * g * g, moments[1], grads)
        params = jax.tree.map(
            lambda p, a, b: p - LR * (a / (1 - 0.9 ** t)) / (jnp.sqrt(b / (1 - 0.999 ** t)) + 1e-8),
            params, m1, m2)
        return params, (m1, m2)

    @jax.jit
    def step(state, qa, v_in, v_next, reward, mask):
        t = state["t"] + 1
        qmin = q_all(state["q_target"], qa).min(0)
        y = reward + GAMMA * mask * apply(jnp, jax, state["v"], v_next)

        def v_loss(v):
            diff = qmin - apply(jnp, jax, v, v_in)
            weight = jnp.where(diff < 0, 1 - EXPECTILE, EXPECTILE)
            return (weight * diff * diff).mean()

        def q_loss(q):
            return ((q_all(q, qa) - y) ** 2).mean(1).sum()

        lv, gv = jax.value_and_grad(v_loss)(state["v"])
        lq, gq = jax.value_and_grad(q_loss)(state["q"])
        v, v_m = adam(state["v"], gv, state["v_m"], t)
        q, q_m = adam(state["q"], gq, state["q_m"], t)
        q_target = jax.tree.map(lambda tp, p: (1 - TAU) * tp + TAU * p, state["q_target"], q)
        return {"q": q, "q_target": q_target, "v": v, "q_m": q_m, "v_m": v_m, "t": t}, lv, lq

    start = time.time()
    for k in range(1, args.steps + 1):
        state, lv, lq = step(state, *sampler.batch(BATCH))
        if k % 2000 == 0 or k == args.steps:
            print(f"step {k}: v_loss {float(lv):.4f}, q_loss {float(lq):.4f}, "
                  f"{k / (time.time() - start):.0f} steps/s", file=sys.stderr, flush=True)
    flat = {"mean": sampler.mean, "std": sampler.std, "hidden": np.array(hidden),
            "steps": np.array(args.steps), "seconds": np.array(time.time() - start)}
    for e in range(2):
        for li, layer in enumerate(state["q"]):
            for name, value in layer.items():
                flat[f"q{e}.{li}.{name}"] = np.asarray(value[e])
    np.savez(args.out, **flat)


def to_dpx(args):
    """The reference's twin Q as `dpx import --critic` reads it: each
    member's layers flattened in dpx's order (weight [in][out] row-major,
    bias, then LayerNorm's gamma and beta), the standardization, the steps."""
    r = np.load(args.reference)
    layers = int(len(r["hidden"])) + 1
    members = []
    for e in range(2):
        flat = [r[f"q{e}.{li}.{k}"].astype(np.float32).ravel()
                for li in range(layers) for k in ("w", "b", "gamma", "beta") if f"q{e}.{li}.{k}" in r]
        members.append(np.concatenate(flat).tolist())
    out = {"members": members, "obs_mean": r["mean"].astype(np.float32).tolist(),
           "obs_std": r["std"].astype(np.float32).tolist(), "step": int(r["steps"])}
    with open(args.out, "w") as f:
        json.dump(out, f)


# ---------------------------------------------------------------- comparison

def reference_q(path):
    """min over the twin of the reference's Q, on raw (s, g, a)."""
    import jax
    import jax.numpy as jnp

    r = np.load(path)
    layers = int(len(r["hidden"])) + 1
    members = [[{k: jnp.asarray(r[f"q{e}.{li}.{k}"]) for k in ("w", "b", "gamma", "beta") if f"q{e}.{li}.{k}" in r}
                for li in range(layers)] for e in range(2)]

    def q(s, g, a):
        x = np.concatenate([(s - r["mean"]) / r["std"], (g - r["mean"]) / r["std"], a], 1)
        return np.min([np.asarray(apply(jnp, jax, m, x)) for m in members], 0)

    return q, {"steps": int(r["steps"]), "seconds": float(r["seconds"])}


def bundle_q(bundle):
    """min over the members of the bundle's f32 critic ONNX, on raw (s, g, a)."""
    import onnxruntime as ort

    m = json.load(open(f"{bundle}/manifest.json"))
    n = m["normalization"]
    om, os_ = np.array(n["obs_mean"], np.float32), np.array(n["obs_std"], np.float32)
    gm, gs = np.array(n["goal_mean"], np.float32), np.array(n["goal_std"], np.float32)
    name = next(f["name"] for f in m["files"] if f["role"] == "CriticOnnx")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(f"{bundle}/{name}", opts, providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0].name

    def q(s, g, a):
        x = np.concatenate([(s - om) / os_, (g - gm) / gs, a], 1).astype(np.float32)
        return sess.run(None, {inp: x})[0].min(1)

    return q


def reranks(folder):
    """BC's and each critic's success per N from `python/ogbench_eval.py`'s
    results in `folder`."""
    def result(name):
        r = json.load(open(f"{folder}/{name}.json"))
        return {"success": r["success"], "per_task": r["per_task"]}

    bc = json.load(open(f"{folder}/bc-n1.json"))
    ns = sorted({int(n.rsplit("-n", 1)[1][:-5]) for n in os.listdir(folder) if n.startswith("dpx-n")})
    return {"env": bc["env"], "episodes_per_task": bc["episodes_per_task"], "seed": bc["seed"],
            "bc": result("bc-n1"),
            "critics": {c: {str(n): result(f"{c}-n{n}") for n in ns} for c in ("dpx", "reference")}}


def spearman(a, b):
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def compare(args):
    obs, act, term, final = load(args.eval)
    rng = np.random.default_rng(args.seed)
    valid = np.flatnonzero(~term)
    i = valid[rng.integers(0, len(valid), args.pairs)]
    d = np.minimum(rng.integers(1, MAX_DISTANCE + 1, args.pairs), final[i] - i)
    keep = d >= 1
    i, d = i[keep], d[keep]
    s, g, a = obs[i], obs[i + d], act[i]
    rand = rng.uniform(-1, 1, a.shape).astype(np.float32)
    ref_q, ref_info = reference_q(args.reference)
    critics = {"dpx": bundle_q(args.bundle), "reference": ref_q}
    out = {"command": args.command or " ".join(["python3", "scripts/iql_reference.py"] + sys.argv[1:]),
           "cpu": args.cpu or platform.processor() or platform.machine(),
           "pairs": int(len(i)), "max_distance": MAX_DISTANCE, "critics": {}}
    values = {}
    for name, q in critics.items():
        qd, qr = q(s, g, a), q(s, g, rand)
        values[name] = qd
        out["critics"][name] = {
            "distance_rank_correlation": spearman(qd, -d),
            "action_auc": float((qd > qr).mean() + 0.5 * (qd == qr).mean()),
            "mean_q": float(qd.mean()),
            "mean_q_of_distance": float((-(1 - GAMMA ** d) / (1 - GAMMA)).mean()),
        }
    out["critics"]["reference"].update(ref_info)
    if args.dpx_run:
        run = json.load(open(f"{args.dpx_run}/config.json"))["run"]
        out["critics"]["dpx"]["steps"] = run["steps"]
    out["dpx_vs_reference_rank_correlation"] = spearman(values["dpx"], values["reference"])
    if args.evals:
        out["rerank"] = reranks(args.evals)
    text = json.dumps(out, indent=1)
    if args.out:
        open(args.out, "w").write(text + "\n")
    print(text)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="action", required=True)
    s = sub.add_parser("split", help="hold out the last 5%% of episodes")
    s.add_argument("--data", required=True)
    s.add_argument("--out", required=True, help="folder for train.npz and eval.npz")
    t = sub.add_parser("train", help="train the reference IQL critic")
    t.add_argument("--data", required=True)
    t.add_argument("--steps", type=int, required=True)
    t.add_argument("--hidden", default="256,256,256")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", required=True, help="the reference's weights, .npz")
    d = sub.add_parser("to-dpx", help="write the reference's weights for `dpx import --critic`")
    d.add_argument("--reference", required=True, help="the reference's weights (.npz from train)")
    d.add_argument("--out", required=True, help="the JSON to write")
    c = sub.add_parser("compare", help="score dpx's critic and the reference on held-out episodes")
    c.add_argument("--eval", required=True, help="held-out episodes (.npz from split)")
    c.add_argument("--bundle", required=True, help="a bundle with dpx's IQL critic (dpx export)")
    c.add_argument("--reference", required=True, help="the reference's weights (.npz from train)")
    c.add_argument("--pairs", type=int, default=20000)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--evals", help="a folder of ogbench_eval.py results to add their rerank success from")
    c.add_argument("--cpu", help="the CPU to name in the results (dpx's name for it)")
    c.add_argument("--dpx-run", help="the run folder of dpx's critic (its steps go in the results)")
    c.add_argument("--command", help="the command to record (scripts/compare-iql.sh's)")
    c.add_argument("--out", help="write the results JSON here too")
    args = p.parse_args()
    {"split": split, "train": train, "to-dpx": to_dpx, "compare": compare}[args.action](args)


if __name__ == "__main__":
    main()
