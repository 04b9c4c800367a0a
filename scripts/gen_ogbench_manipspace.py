#!/usr/bin/env python3
"""Writes an OGBench manipulation *play* dataset (cube-single-play,
cube-double-play, scene-play, puzzle-3x3-play, puzzle-4x4-play) with
OGBench's own MuJoCo environments and scripted oracles (the `ogbench` pip
package), in OGBench's protocol, as an OGBench-format .npz.

The protocol is that of OGBench's published play datasets: the environment
in data-collection mode, which draws a random task at reset and whenever the
current one is done; each task is carried out by the package's plan oracle
(`ogbench.manipspace.oracles.plan`: keyframes interpolated into a plan, plus
temporally smoothed noise, level 0.1, smoothing 0.5; for the puzzle the
gripper stays closed; the scene's tasks are the cube's, the buttons', the
drawer's and the window's, each with its oracle); a cube-stacking
probability per episode (cube-double: uniform in [0, 0.25]; the scene:
0.5); a scene episode in which the cube leaves the table, other than into
the drawer, drawn again; actions clipped to [-1, 1]; fixed-length
episodes, the last row of each with terminals = 1. OGBench publishes 1000
episodes x 1001 rows per dataset.

  python3 scripts/gen_ogbench_manipspace.py --env cube-single --out runs/cube-single-play.npz
  dpx data inspect runs/cube-single-play.npz

Each episode is drawn from its own seed (derived from --seed and its index),
so the file is the same whatever --workers is (on one machine: another
CPU's floating point gives other bits), and an interrupted run
resumes: each finished episode is kept in OUT.parts/ until the file is
written, and a run started again with the same arguments plays only the
episodes missing there. MuJoCo dominates the time:
190 to 360 rows/s per worker on the 2-core machines it was measured on, so
the full 1000 x 1001 rows take 47 to 90 minutes on one worker, about half
that on two. The rate is printed as it goes.
"""
import argparse
import json
import multiprocessing
import os
import shutil
import sys
import time

import gymnasium
import numpy as np

import ogbench.manipspace  # noqa: F401  (registers the environments)
from ogbench.manipspace.oracles.plan.button_plan import ButtonPlanOracle
from ogbench.manipspace.oracles.plan.cube_plan import CubePlanOracle
from ogbench.manipspace.oracles.plan.drawer_plan import DrawerPlanOracle
from ogbench.manipspace.oracles.plan.window_plan import WindowPlanOracle

# Name here -> the package's environment id.
ENVS = {
    "cube-single": "cube-single-v0",
    "cube-double": "cube-double-v0",
    "scene": "scene-v0",
    "puzzle-3x3": "puzzle-3x3-v0",
    "puzzle-4x4": "puzzle-4x4-v0",
}


def oracles(name, env, noise, smoothing):
    """The plan oracle for each kind of task the environment draws."""
    plan = dict(env=env, noise=noise, noise_smoothing=smoothing)
    if name.startswith("cube"):
        return {"cube": CubePlanOracle(**plan)}
    if name == "scene":
        return {
            "cube": CubePlanOracle(**plan),
            "button": ButtonPlanOracle(**plan),
            "drawer": DrawerPlanOracle(**plan),
            "window": WindowPlanOracle(**plan),
        }
    return {"button": ButtonPlanOracle(**plan, gripper_always_closed=True)}


def stacking_probability(name):
    """How often a new cube task stacks, drawn once per episode from numpy's
    seeded generator (the puzzle draws no cube tasks)."""
    if name == "cube-double":
        return np.random.uniform(0.0, 0.25)
    if name == "scene":
        return 0.5
    return 0.0


def healthy(name, qpos):
    """Whether a scene episode kept the cube where its goal images show it:
    never too far right, and too far left only inside the drawer."""
    if name != "scene":
        return True
    cube = np.asarray(qpos)[:, 14:17]
    in_drawer = (cube[:, 2] >= 0.06) & (cube[:, 2] <= 0.08)
    return not ((cube[:, 1] >= 0.29).any() or ((cube[:, 1] <= -0.3) & ~in_drawer).any())


def episode_seed(seed, ep, attempt=0):
    """Episode ep's own seed (its attempt-th draw, for scene episodes drawn
    again): episodes need no state from the ones before."""
    entropy = [seed, ep] if attempt == 0 else [seed, ep, attempt]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])


# One environment and its oracles per worker process (see `start_worker`).
WORKER = {}


def start_worker(args):
    env = gymnasium.make(
        ENVS[args.env], terminate_at_goal=False, mode="data_collection", max_episode_steps=args.episode_len
    )
    WORKER.update(args=args, env=env, agents=oracles(args.env, env, args.noise, args.noise_smoothing))


def play_episode(ep):
    """Episode ep's columns: its first healthy draw."""
    for attempt in range(100):
        columns = play_attempt(ep, attempt)
        if healthy(WORKER["args"].env, columns["qpos"]):
            return columns
    raise RuntimeError(f"episode {ep}: no healthy draw in 100 attempts")


def play_attempt(ep, attempt):
    """One draw of episode ep's columns."""
    args, env, agents = WORKER["args"], WORKER["env"], WORKER["agents"]
    seed = episode_seed(args.seed, ep, attempt)
    # The oracles' noise and the task draws use numpy's global generator.
    np.random.seed(seed)
    ob, info = env.reset(seed=seed)
    p_stack = stacking_probability(args.env)
    agent = agents[info["privileged/target_task"]]
    agent.reset(ob, info)
    columns = {k: [] for k in ("observations", "actions", "terminals", "qpos", "qvel")}
    if hasattr(env.unwrapped, "_cur_button_states"):
        columns["button_states"] = []
    for t in range(args.episode_len):
        action = np.clip(np.asarray(agent.select_action(ob, info)), -1.0, 1.0)
        next_ob, _, _, _, info = env.step(action)
        if agent.done:
            # The task is carried out: the environment draws the next one.
            agent_ob, agent_info = env.unwrapped.set_new_target(p_stack=p_stack)
            agent = agents[agent_info["privileged/target_task"]]
            agent.reset(agent_ob, agent_info)
        columns["observations"].append(ob)
        columns["actions"].append(action)
        columns["terminals"].append(t + 1 == args.episode_len)
        columns["qpos"].append(info["prev_qpos"])
        columns["qvel"].append(info["prev_qvel"])
        if "button_states" in columns:
            columns["button_states"].append(info["prev_button_states"])
        ob = next_ob
    dtypes = {"terminals": np.float32, "button_states": np.int64}
    return {k: np.asarray(v, dtype=dtypes.get(k, np.float32)) for k, v in columns.items()}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", required=True, choices=sorted(ENVS), help="which manipulation environment")
    p.add_argument("--out", required=True, help="output .npz")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--episode-len", type=int, default=1001, help="rows per episode (OGBench: 1001)")
    p.add_argument("--noise", type=float, default=0.1, help="plan noise level (OGBench play: 0.1)")
    p.add_argument("--noise-smoothing", type=float, default=0.5, help="plan noise smoothing (OGBench play: 0.5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=1, help="processes, one per core (the file does not depend on it)")
    args = p.parse_args()
    if args.workers < 1:
        p.error("--workers must be at least 1")

    parts = args.out + ".parts"
    os.makedirs(parts, exist_ok=True)
    check_parts(parts, args)
    missing = [ep for ep in range(args.episodes) if not os.path.exists(part_path(parts, ep))]
    t0 = time.time()
    done = args.episodes - len(missing)
    if done:
        print(f"resuming: {done} episodes kept in {parts}", file=sys.stderr)
    with multiprocessing.Pool(args.workers, initializer=start_worker, initargs=(args,)) as pool:
        for played, (ep, columns) in enumerate(pool.imap_unordered(play_numbered, missing), 1):
            tmp = part_path(parts, ep) + ".tmp.npz"
            np.savez(tmp, **columns)
            os.replace(tmp, part_path(parts, ep))
            if played % 10 == 0 or played == len(missing):
                rate = played * args.episode_len / (time.time() - t0)
                print(f"\r{done + played}/{args.episodes} episodes, {rate:.0f} rows/s", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    episodes = []
    for ep in range(args.episodes):
        with np.load(part_path(parts, ep)) as f:
            episodes.append({k: f[k] for k in f.files})
    arrays = {k: np.concatenate([e[k] for e in episodes]) for k in episodes[0]}
    np.savez_compressed(args.out, **arrays)
    shutil.rmtree(parts)
    rows = len(arrays["terminals"])
    print(f"wrote {args.out}: {rows} rows in {time.time() - t0:.0f} s", file=sys.stderr)


def play_numbered(ep):
    return ep, play_episode(ep)


def part_path(parts, ep):
    return os.path.join(parts, f"episode-{ep:05d}.npz")


def check_parts(parts, args):
    """Refuses to resume from episodes played with other arguments."""
    made_with = {k: v for k, v in vars(args).items() if k not in ("workers", "episodes")}
    stamp = os.path.join(parts, "arguments.json")
    if os.path.exists(stamp):
        with open(stamp) as f:
            kept = json.load(f)
        if kept != made_with:
            sys.exit(f"{parts} holds episodes made with {kept}, not {made_with}: remove it or change --out")
    else:
        with open(stamp, "w") as f:
            json.dump(made_with, f)


if __name__ == "__main__":
    main()
