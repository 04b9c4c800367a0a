#!/usr/bin/env python3
"""onnxruntime rows for `dpx-edge bench --with-onnxruntime`.

Times the same batched decision as dpx-edge (K proposer calls on N
candidates, one critic-ensemble call, argmax of the member minimum) on the
bundle's ONNX files with onnxruntime, CPU, one thread, and prints JSON rows:
backend "onnxruntime" (int8 graphs; "onnxruntime-f32" for the f32 ones), n,
p50_us, p99_us, max_us, decisions.
"""
import argparse
import json
import os
import sys
import time

import numpy as np
import onnxruntime as ort


def session(path):
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    # Exact integers on CPUs without VNNI too, as the native kernels compute
    # them (see ort_run.py).
    opts.add_session_config_entry("session.x64quantprecision", "1")
    return ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])


def files(bundle):
    with open(os.path.join(bundle, "manifest.json")) as f:
        manifest = json.load(f)
    by_role = {e["role"]: os.path.join(bundle, e["name"]) for e in manifest["files"]}
    return manifest, by_role


def decide(proposer, critic, ctx, n, action_dim, k_steps, rng):
    a = rng.standard_normal((n, action_dim), dtype=np.float32)
    rows = np.empty((n, ctx.shape[0] + action_dim + 1), dtype=np.float32)
    rows[:, : ctx.shape[0]] = ctx
    for k in range(k_steps):
        rows[:, ctx.shape[0] : -1] = a
        rows[:, -1] = k / k_steps
        a += proposer.run(None, {"x": rows})[0] / k_steps
    a = np.clip(a, -1.0, 1.0)
    q = critic.run(None, {"x": np.concatenate([np.broadcast_to(ctx, (n, ctx.shape[0])), a], axis=1)})[0]
    return int(np.argmax(q.min(axis=1)))


def bench(args):
    manifest, by_role = files(args.bundle)
    pairs = [("onnxruntime", "ProposerInt8Onnx", "CriticInt8Onnx"), ("onnxruntime-f32", "ProposerOnnx", "CriticOnnx")]
    rng = np.random.default_rng(0)
    ctx = rng.standard_normal(manifest["obs_dim"] + manifest["goal_dim"], dtype=np.float32)
    rows = []
    for name, p, c in pairs:
        if p not in by_role:
            continue
        proposer, critic = session(by_role[p]), session(by_role[c])
        for n in [int(v) for v in args.n.split(",")]:
            times = []
            for r in range(5 + args.rounds):
                t = time.perf_counter()
                decide(proposer, critic, ctx, n, manifest["action_dim"], manifest["flow_steps"], rng)
                if r >= 5:
                    times.append((time.perf_counter() - t) * 1e6)
            times.sort()
            pct = lambda q: times[round((len(times) - 1) * q)]
            rows.append(dict(backend=name, n=n, p50_us=pct(0.5), p99_us=pct(0.99), max_us=times[-1], decisions=len(times)))
    json.dump(rows, sys.stdout)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--bundle", required=True)
    p.add_argument("--n", default="1,2,4,8,16,32")
    p.add_argument("--rounds", type=int, default=200)
    args = p.parse_args()
    bench(args)


if __name__ == "__main__":
    main()
