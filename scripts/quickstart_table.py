#!/usr/bin/env python3
"""Markdown table of quickstart summaries (`dpx quickstart --json` output or
`summary.json` files), one row per run; with --mean, the mean of the runs'
successes under them.

  python3 scripts/quickstart_table.py --mean results/quickstart/f32-seed*.json
"""
import argparse
import json
import sys


def pct(x):
    return f"{100 * x:.1f}%"


def tasks(xs):
    return " ".join(f"{100 * x:.0f}" for x in xs)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("summaries", nargs="+", help="summary JSON files")
    p.add_argument("--mean", action="store_true", help="add a row with the mean success of the runs")
    args = p.parse_args()
    runs = []
    for path in args.summaries:
        with open(path) as f:
            runs.append(json.load(f))
    print("| run | seed | engine | BC (N = 1) | random among 16 | rerank among 16 | rerank per task | train s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for path, s in zip(args.summaries, runs):
        name = path.rsplit("/", 1)[-1].removesuffix(".json")
        ok = s["success"]
        print(
            f"| {name} | {s['seed']} | {s['engine']} | {pct(ok['bc'])} | {pct(ok['random'])} | "
            f"**{pct(ok['rerank'])}** | {tasks(s['per_task']['rerank'])} | {s['budget']['train_seconds']:.0f} |"
        )
    if args.mean:
        mean = {k: sum(s["success"][k] for s in runs) / len(runs) for k in ("bc", "random", "rerank")}
        print(f"| mean of {len(runs)} | | | {pct(mean['bc'])} | {pct(mean['random'])} | **{pct(mean['rerank'])}** | | |")


if __name__ == "__main__":
    sys.exit(main())
