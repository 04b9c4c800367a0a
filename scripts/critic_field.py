#!/usr/bin/env python3
"""The critic's value field of a served pointmaze bundle: for one task's
goal, asks `dpx-edge serve --service NAME` for a decision at the centre of
every free cell of the maze and prints, per cell, the critic's value of the
best of N proposer candidates (the `score` of the answer) and the direction
of that pick, as two maps side by side.

Where the field has a local maximum that is not the goal (a cell rated
higher than every cell it opens onto), greedy reranking holds the agent
there: that is how a critic fails a task whose way round is long.

  dpx-edge serve --bundle DIR --service field &
  python3 scripts/critic_field.py --service field --task 4

--at I,J looks at one cell instead: many decisions there at N = 2, each
pick's value grouped by the pick's direction, so that the critic's order of
the proposer's moves out of that cell shows (the pick of two is the one the
critic rates higher, so each direction's mean is that of its better draws).

  python3 scripts/critic_field.py --service field --task 4 --at 6,5

With --data FILE.npz (the dataset the bundle was trained on) it also counts
the dataset's own actions in that cell by the same directions.

The score's scale depends on the critic (a logit of gamma^distance for the
transitive critic, a value in steps for IQL and Q-learning); only its order
between cells matters here. --json prints the same as one JSON object.
"""
import argparse
import json
import os
import sys

import numpy as np
import ogbench

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "python"))
from dpx_client import DpxClient, Status  # noqa: E402
from data_field import ARROWS, cells_of, quarter_of  # noqa: E402


def field(client, maze, ij_to_xy, goal, n):
    """Per cell (row, column): (score, arrow), or None for a wall."""
    cells = []
    for i, row in enumerate(maze):
        out = []
        for j, wall in enumerate(row):
            if wall:
                out.append(None)
                continue
            obs = np.array(ij_to_xy((i, j)), dtype=np.float32)
            r = client.decide(obs, goal, n=n, select=0, noise_key=i * len(row) + j)
            if r.status not in (Status.OK, Status.LATE):
                raise RuntimeError(f"cell ({i},{j}): the service answered {Status(r.status).name}")
            out.append((float(r.score), ARROWS[quarter_of(r.action[0], r.action[1])]))
        cells.append(out)
    return cells


def moves_at(client, obs, goal, draws):
    """Per direction of the pick of N = 2 at `obs`: (count, mean value)."""
    by = {a: [] for a in ARROWS}
    for k in range(draws):
        r = client.decide(obs, goal, n=2, select=0, noise_key=1_000_000 + k)
        if r.status not in (Status.OK, Status.LATE):
            raise RuntimeError(f"draw {k}: the service answered {Status(r.status).name}")
        by[ARROWS[quarter_of(r.action[0], r.action[1])]].append(float(r.score))
    return {a: (len(v), float(np.mean(v)) if v else None) for a, v in by.items()}


def dataset_moves_at(path, env, ij):
    """Per direction: how many of the dataset's actions in cell `ij` point that way."""
    d = np.load(path)
    i, j = cells_of(d["observations"], env)
    here = d["actions"][(i == ij[0]) & (j == ij[1])]
    counts = {a: 0 for a in ARROWS}
    for dx, dy in here[:, :2]:
        counts[ARROWS[quarter_of(dx, dy)]] += 1
    return counts


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--service", required=True, help="the name `dpx-edge serve --service` was given")
    p.add_argument("--env", default="pointmaze-medium-navigate-v0", help="an OGBench pointmaze environment")
    p.add_argument("--task", type=int, default=4, help="whose goal (1 to 5)")
    p.add_argument("--n", type=int, default=32, help="candidates per decision")
    p.add_argument("--at", help="I,J: the critic's order of the moves out of this one cell")
    p.add_argument("--draws", type=int, default=400, help="decisions at the --at cell")
    p.add_argument("--data", help="with --at: the dataset, whose actions in that cell are counted too")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()

    env = ogbench.make_env_and_datasets(args.env, env_only=True).unwrapped
    task = env.task_infos[args.task - 1]
    goal = np.array(task["goal_xy"], dtype=np.float32)
    if args.at:
        ij = tuple(int(v) for v in args.at.split(","))
        obs = np.array(env.ij_to_xy(ij), dtype=np.float32)
        moves = moves_at(DpxClient(args.service), obs, goal, args.draws)
        data = dataset_moves_at(args.data, env, ij) if args.data else None
        if args.json:
            out = {"env": args.env, "task": args.task, "at": list(ij), "moves": moves}
            if data:
                out["dataset_moves"] = data
            json.dump(out, sys.stdout)
            print()
            return
        print(f"{args.env} task {args.task}: at {ij}, goal {task['goal_ij']}; picks of N = 2 by direction")
        for a, (count, mean) in moves.items():
            line = f"  {a}  {count:4d} picks" + (f", mean value {mean:.2f}" if count else "")
            if data:
                line += f"   (dataset: {100 * data[a] / max(1, sum(data.values())):.0f}% of its actions here)"
            print(line)
        return
    cells = field(DpxClient(args.service), env.maze_map, env.ij_to_xy, goal, args.n)
    if args.json:
        json.dump(
            {
                "env": args.env,
                "task": args.task,
                "start_ij": list(task["init_ij"]),
                "goal_ij": list(task["goal_ij"]),
                "n": args.n,
                "score": [[c and c[0] for c in row] for row in cells],
                "pick": [[c and c[1] for c in row] for row in cells],
            },
            sys.stdout,
        )
        print()
        return
    print(f"{args.env} task {args.task}: start {task['init_ij']}, goal {task['goal_ij']}; best of N = {args.n}")
    for row in cells:
        scores = "".join("    ##" if c is None else f"{c[0]:6.1f}" for c in row)
        picks = "".join(" #" if c is None else " " + c[1] for c in row)
        print(scores, "   ", picks)


if __name__ == "__main__":
    main()
