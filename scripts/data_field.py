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

--at I,J looks at one cell instead: its visits grouped by the direction of
the dataset's action there, with the same percentile per direction, the
data's own order of the moves out of that cell (`critic_field.py --at`
prints the critic's).

  python3 scripts/data_field.py --data FILE.npz --task 4 --at 6,5

Episodes are cut at the dataset's `terminals` (every 1001 rows for the
quickstart's and OGBench's navigate datasets). --json prints one JSON object.
"""
import argparse
import json
import math
import sys

import numpy as np
import ogbench

# A move's direction, by the angle of its (dx, dy): x grows with the
# column, y with the row, so rows are printed top to bottom.
ARROWS = [">", "v", "<", "^"]


def quarter_of(dx, dy):
    """The index in ARROWS of the direction of (dx, dy); an exact diagonal (a
    clipped action's (1, 1)) goes to the even quarter, as round() does."""
    return int(round(math.atan2(dy, dx) / (math.pi / 2))) % 4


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
    p.add_argument("--at", help="I,J: this cell's visits by the direction of their action instead of the map")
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
    if args.at:
        at = tuple(int(v) for v in args.at.split(","))
        moves_at(at, goal, i, j, steps, d["actions"], args)
        return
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


def moves_at(at, goal, i, j, steps, actions, args):
    """Prints, per direction of the dataset's action in cell `at`, the visits that reach `goal` and their percentile."""
    here = (i == at[0]) & (j == at[1]) & (steps >= 0)
    way = np.array([quarter_of(dx, dy) for dx, dy in actions[here, :2]], dtype=np.int64)
    by = {}
    for k, arrow in enumerate(ARROWS):
        s = steps[here][way == k]
        by[arrow] = {"visits": int(len(s)), "steps": float(np.percentile(s, args.percentile)) if len(s) else None}
    if args.json:
        json.dump({"env": args.env, "goal_ij": list(goal), "at": list(at), "percentile": args.percentile, "moves": by},
                  sys.stdout)
        print()
        return
    print(f"{args.env}: at {at}, goal {goal}; visits by the direction of their action, "
          f"steps to the goal's cell (percentile {args.percentile:g})")
    for arrow, m in by.items():
        steps_text = "-" if m["steps"] is None else f"{m['steps']:.0f}"
        print(f"  {arrow} {m['visits']:7d} visits, {steps_text:>5} steps")


if __name__ == "__main__":
    main()
