#!/usr/bin/env python3
"""Prints the README's OGBench results table (markdown) from the
`results.json` files that `dpx bench learn` wrote, beside the published
numbers for the same environments, and a second table with what each
network's training cost.

  python3 scripts/ogbench_table.py results/ogbench/*/results.json
"""
import argparse
import json

# OGBench's published success (%, 8 seeds) for the environments dpx runs.
PUBLISHED = {
    "pointmaze-medium-navigate-v0": "GCBC 9, GCIQL 53, QRL 82, HIQL 79",
    "puzzle-3x3-play-v0": "GCIQL 95",
    "cube-single-play-v0": "GCIQL 68",
}

# results.json's critic names, with the table's names for them.
CRITICS = {"iql": "IQL", "transitive": "transitive", "q-learning": "Q-learning"}


def pct(row):
    return f"{100 * row['success_mean']:.0f} ± {100 * row['success_std']:.0f}"


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("results", nargs="+", help="results.json files of dpx bench learn")
    args = p.parse_args()
    runs = [json.load(open(f)) for f in args.results]

    print("| environment | seeds | FM-BC (N = 1) | random among 16 | " + " | ".join(f"BC + {name} (best N)" for name in CRITICS.values()) + " | published (OGBench) |")
    print("| --- " * (5 + len(CRITICS)) + "|")
    for r in runs:
        table = [x for x in r["rows"] if not x["sweep"]]
        find = lambda method, critic=None: next(
            (x for x in table if x["method"] == method and x["critic"] == critic), None
        )
        env = r["env"]
        loss = r["budget"].get("transitive_loss")
        if loss and loss != "bce":
            # Runs that differ only in their transitive critic are told apart
            # by its loss and steps.
            steps = r["budget"]["critic_steps"]
            steps = steps["transitive"] if isinstance(steps, dict) else steps
            env += f" (transitive: {loss}, {steps:,} steps)"
        cells = [env, ",".join(map(str, r["seeds"])), pct(find("bc")), pct(find("random"))]
        for c in CRITICS:
            x = find("rerank", c)
            cells.append(f"{pct(x)} (N = {x['n']})" if x else "-")
        cells.append(PUBLISHED.get(r["env"], "-"))
        print("| " + " | ".join(cells) + " |")

    print()
    print("| environment | network | steps | width | steps/s | minutes per seed |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in runs:
        b = r["budget"]
        for name, sps in b["steps_per_s"].items():
            proposer = name == "proposer"
            if proposer:
                steps = b["proposer_steps"]
            elif isinstance(b["critic_steps"], dict):
                steps = b["critic_steps"][name]
            else:  # results.json from before each critic had its own steps
                steps = b["critic_steps"]
            hidden = b["proposer_hidden"] if proposer else b["critic_hidden"]
            width = " x ".join(map(str, hidden))
            label = name
            if name == "q-learning" and b.get("backup_candidates"):
                label += f" (K' = {b['backup_candidates']})"
            if name == "transitive" and b.get("transitive_loss", "bce") != "bce":
                label += f" ({b['transitive_loss']})"
            minutes = b["train_seconds"][name] / 60
            print(f"| {r['env']} | {label} | {steps} | {width} | {sps:.0f} | {minutes:.1f} |")


if __name__ == "__main__":
    main()
