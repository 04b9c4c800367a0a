#!/usr/bin/env python3
"""The dataset's own distance field on a pointmaze navigate dataset: for one
task's goal, the steps from each free cell until the same episode first
enters the goal's cell, over every visit of the cell that has such an
arrival, as a low percentile (the data's better routes: what an
in-trajectory critic target can at best say) and as the visit count, in the
layout of `critic_field.py`'s maps.

A critic's field (`critic_field.py`) can be read against it: where the data
rates a cell nearer than its neighbour and the critic the other way round,
the error is the critic's, not the data's.

  python3 scripts/data_field.py --data FILE.npz --task 4
  python3 scripts/data_field.py --data FILE.npz --goal 6,1 --percentile 0

Episodes are cut at the dataset's `terminals` (every 1001 rows for the
quickstart's and OGBench's navigate datasets). --json prints one JSON object.
"""
import argparse
import json
import sys

import numpy as np
import ogbench


def cells_of(obs, env):
    """The maze cell (i, j) of each observation's position."""
    x0, y0 = env.ij_to_xy((0, 0))
    unit = env.ij_to_xy((1, 1))[0] - x0
    i = np.round((obs[:, 1] - y0) / unit).astype(int)
    j = np.round((obs[:, 0] - x0) / unit).astype(int)
    return i, j


def steps_to(goal, i, j, terminals):
    """Per row: steps until its episode first enters `goal`'s cell at or after it, -1 if never."""
    at = (i == goal[0]) & (j == goal[1])
    out = np.full(len(i), -1, dtype=np.int64)
    arrival = -1
    for t in range(len(i) - 1, -1, -1):
        if terminals[t]:
            arrival = -1
        if at[t]:
            arrival = t
        out[t] = arrival - t if arrival >= 0 else -1
    return out


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="the dataset (.npz, OGBench format)")
    p.add_argument("--env", default="pointmaze-medium-navigate-v0", help="an OGBench pointmaze environment")
    p.add_argument("--task", type=int, default=4, help="whose goal (1 to 5)")
    p.add_argument("--goal", help="I,J: this cell as the goal instead of the task's")
    p.add_argument("--percentile", type=float, default=10.0, help="of the steps to the goal over a cell's visits")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()

    env = ogbench.make_env_and_datasets(args.env, env_only=True).unwrapped
    if args.goal:
        goal = tuple(int(v) for v in args.goal.split(","))
    else:
        goal = tuple(int(v) for v in env.task_infos[args.task - 1]["goal_ij"])
    d = np.load(args.data)
    i, j = cells_of(d["observations"], env)
    steps = steps_to(goal, i, j, d["terminals"].astype(bool))
    maze = env.maze_map
    field, visits = [], []
    for r in range(maze.shape[0]):
        field.append([])
        visits.append([])
        for c in range(maze.shape[1]):
            here = steps[(i == r) & (j == c) & (steps >= 0)]
            wall = maze[r, c] == 1
            field[-1].append(None if wall or len(here) == 0 else float(np.percentile(here, args.percentile)))
            visits[-1].append(None if wall else int(len(here)))
    if args.json:
        json.dump(
            {"env": args.env, "goal_ij": list(goal), "percentile": args.percentile,
             "steps": field, "visits": visits},
            sys.stdout,
        )
        print()
        return
    print(f"{args.env}: goal {goal}; steps to the goal's cell "
          f"(percentile {args.percentile:g} over visits), and visits that reach it")
    for row_steps, row_visits in zip(field, visits):
        left = "".join("    ##" if v is None else f"{s:6.0f}" if s is not None else "     -" for s, v in zip(row_steps, row_visits))
        right = "".join("     ##" if v is None else f"{v:7d}" for v in row_visits)
        print(f"{left}    {right}")


if __name__ == "__main__":
    main()
