#!/usr/bin/env python3
"""Which kernel paths a test run exercised, from the log the tests append to
with DPX_PATHS_LOG=FILE (see host/src/paths.rs).

Prints one row per kernel: the paths that ran and those skipped on this CPU.
With --require-simd it fails unless every kernel with a path for any x86-64
CPU with AVX2 ran its portable path and at least one SIMD path: on such a
CPU a kernel test that runs no SIMD path tests nothing the CPU runs. With
--require 'KERNEL=PATH,PATH' it fails unless KERNEL ran those paths.

    python3 scripts/check_paths.py target/paths.log --require-simd
    python3 scripts/check_paths.py LOG --require 'edge int8 matmul=dotprod,i8mm'
"""
import argparse
import sys

# Kernels that have an AVX2 path (the bf16 matmuls need AVX-512 BF16 or AMX).
WITH_AVX2_PATH = [
    "edge f32 matmul",
    "edge f32 network",
    "edge int8 matmul",
    "edge int8 network",
    "mlp elementwise",
]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", help="the file DPX_PATHS_LOG named")
    ap.add_argument("--require-simd", action="store_true",
                    help="fail unless each kernel with an AVX2 path ran portable and a SIMD path")
    ap.add_argument("--require", action="append", default=[], metavar="KERNEL=PATH,PATH",
                    help="fail unless KERNEL ran each of these paths")
    a = ap.parse_args()
    ran, skipped = {}, {}
    with open(a.log) as f:
        for line in f:
            kernel, path, outcome = line.rstrip("\n").split("\t")
            (ran if outcome == "ran" else skipped).setdefault(kernel, set()).add(path)
    kernels = sorted(set(ran) | set(skipped))
    width = max(len(k) for k in kernels) if kernels else 10
    print(f"{'kernel':<{width}}  ran | skipped on this CPU")
    for k in kernels:
        r, s = sorted(ran.get(k, set())), sorted(skipped.get(k, set()) - ran.get(k, set()))
        print(f"{k:<{width}}  {', '.join(r) or '-'} | {', '.join(s) or '-'}")
    failed = False
    if a.require_simd:
        missing = [k for k in WITH_AVX2_PATH
                   if "portable" not in ran.get(k, ()) or not (ran.get(k, set()) - {"portable"})]
        if missing:
            print(f"no portable or no SIMD path ran for: {', '.join(missing)}", file=sys.stderr)
            failed = True
    for spec in a.require:
        kernel, _, paths = spec.partition("=")
        absent = [p for p in paths.split(",") if p and p not in ran.get(kernel, set())]
        if absent:
            print(f"{kernel} did not run {', '.join(absent)}", file=sys.stderr)
            failed = True
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
