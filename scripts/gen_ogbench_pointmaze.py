#!/usr/bin/env python3
"""Writes a pointmaze *navigate* dataset with OGBench's own MuJoCo maze (the
`ogbench` pip package), in OGBench's protocol, as an OGBench-format .npz.

Each episode starts at a random free cell (with the maze's start noise) and
heads for a random goal cell that is not a corridor; every step the action
is the unit vector toward the package's BFS oracle subgoal plus
N(0, noise^2), clipped to [-1, 1]; within the goal tolerance a new goal cell
is drawn. Episodes have a fixed length and end with terminals = 1.

  python3 scripts/gen_ogbench_pointmaze.py --out runs/ogbench-medium.npz
  dpx data inspect runs/ogbench-medium.npz
  dpx quickstart --data runs/ogbench-medium.npz --out runs/quickstart-ogbench

About 5 minutes per million rows on one core (the oracle is a BFS per step).
"""
import argparse
import sys
import time

import numpy as np
import ogbench


def goal_cells(maze_map):
    """Free cells that are not the middle of a straight corridor."""
    free = lambda i, j: maze_map[i, j] == 0
    cells = []
    for i in range(1, maze_map.shape[0] - 1):
        for j in range(1, maze_map.shape[1] - 1):
            if not free(i, j):
                continue
            vertical = free(i - 1, j) and free(i + 1, j) and not free(i, j - 1) and not free(i, j + 1)
            horizontal = free(i, j - 1) and free(i, j + 1) and not free(i - 1, j) and not free(i + 1, j)
            if not (vertical or horizontal):
                cells.append((i, j))
    return cells


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", required=True, help="output .npz")
    p.add_argument("--env", default="pointmaze-medium-navigate-v0", help="an OGBench pointmaze dataset name")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--episode-len", type=int, default=1001, help="rows per episode (OGBench: 1001)")
    p.add_argument("--noise", type=float, default=0.5, help="action noise std (OGBench navigate: 0.5)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()

    # The maze draws its position noise from numpy's global generator.
    np.random.seed(args.seed)
    rng = np.random.default_rng(args.seed)
    env = ogbench.make_env_and_datasets(
        args.env, env_only=True, terminate_at_goal=False, max_episode_steps=args.episode_len + 1
    )
    maze = env.unwrapped
    maze_map = maze.maze_map
    starts = [(i, j) for i in range(maze_map.shape[0]) for j in range(maze_map.shape[1]) if maze_map[i, j] == 0]
    goals = goal_cells(maze_map)
    pick = lambda cells: cells[rng.integers(len(cells))]

    rows = args.episodes * args.episode_len
    obs = np.zeros((rows, env.observation_space.shape[0]), np.float32)
    act = np.zeros((rows, env.action_space.shape[0]), np.float32)
    terminals = np.zeros(rows, np.float32)
    qpos = np.zeros((rows, maze.data.qpos.size), np.float32)
    qvel = np.zeros((rows, maze.data.qvel.size), np.float32)
    t0, r = time.time(), 0
    for ep in range(args.episodes):
        # Draws of different --seed share no episode's reset seed (up to a
        # million episodes each); --seed 0 keeps the seeds 0, 1, 2, ...
        ob, _ = env.reset(seed=args.seed * 1_000_000 + ep, options=dict(task_info=dict(init_ij=pick(starts), goal_ij=pick(goals))))
        goal_xy = np.array(maze.cur_goal_xy)
        for t in range(args.episode_len):
            xy = np.array(maze.get_xy())
            sub, _ = maze.get_oracle_subgoal(xy, goal_xy)
            d = sub - xy
            a = np.clip(d / (np.linalg.norm(d) + 1e-6) + rng.normal(0.0, args.noise, 2), -1.0, 1.0)
            obs[r], act[r], terminals[r] = ob, a, float(t + 1 == args.episode_len)
            qpos[r], qvel[r] = maze.data.qpos, maze.data.qvel
            r += 1
            ob, _, _, _, _ = env.step(a)
            if np.linalg.norm(np.array(maze.get_xy()) - goal_xy) <= maze._goal_tol:
                maze.set_goal(goal_ij=pick(goals))
                goal_xy = np.array(maze.cur_goal_xy)
        if (ep + 1) % 50 == 0 or ep + 1 == args.episodes:
            rate = r / (time.time() - t0)
            print(f"{ep + 1}/{args.episodes} episodes, {rate:.0f} rows/s, eta {(rows - r) / rate:.0f} s", file=sys.stderr)
    np.savez_compressed(args.out, observations=obs, actions=act, terminals=terminals, qpos=qpos, qvel=qvel)
    print(f"wrote {args.out}: {rows} rows, {args.episodes} episodes", file=sys.stderr)


if __name__ == "__main__":
    main()
