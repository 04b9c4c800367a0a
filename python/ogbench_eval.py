#!/usr/bin/env python3
"""OGBench's evaluation protocol, driven by a served dpx policy: the five
tasks of an OGBench environment (MuJoCo, the `ogbench` pip package), E
episodes each, every action asked of `dpx-edge serve --service NAME`.

Each step sends the observation and the task's goal with a deadline and
applies the answer; when the answer is late or refused, the last action is
held. An episode ends on `info['success']` or the environment's step limit.
Episodes are seeded by (seed, task, episode), so two policies meet the same
starts and goals. Prints one JSON object: mean success, per-task success,
held actions, answer latency and, per task, the mean over decisions of the
critic's value of the executed candidate (`score_per_task`: how high the
pick is rated, which rises with N whether or not success does).

  dpx-edge serve --bundle models/pointmaze-medium --service my-policy &
  python3 python/ogbench_eval.py --service my-policy --episodes 20
"""
import argparse
import collections
import json
import math
import sys
import time

import numpy as np
import ogbench

from dpx_client import DpxClient, NoAnswer, Status

SELECT = {"critic": 0, "random": 1}

# One episode: whether it succeeded, its steps, how many held the last
# action, each answer's latency in s, the critic's value of each executed
# answer.
Episode = collections.namedtuple("Episode", "success steps held latencies scores")


def seedable_action_space(env):
    """Makes `env.unwrapped.action_space` one space that `run_episode` can
    seed. OGBench's manipulation environments settle each goal scene with a
    few `self.action_space.sample()` steps, and their `action_space` is a
    property that builds a new, unseeded space on every access: without this
    the goal observation's arm pose differs on every reset."""
    base = env.unwrapped
    if isinstance(getattr(type(base), "action_space", None), property):
        space = base.action_space
        base.__class__ = type(type(base).__name__, (type(base),), {"action_space": property(lambda self: space)})
    return env


def run_episode(env, client, task, seed, n, select, deadline_s, key_base):
    """One episode of `task`, as an `Episode`."""
    # OGBench's maze draws its start and goal noise from numpy's global
    # generator, not from the env's seeded one; the manipulation
    # environments' goal scenes come from the action space's: seed all.
    np.random.seed(seed)
    env.unwrapped.action_space.seed(seed)
    obs, info = env.reset(seed=seed, options=dict(task_id=task))
    goal = info["goal"]
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    held, latencies, scores, steps = 0, [], [], 0
    while True:
        steps += 1
        t0 = time.perf_counter()
        try:
            r = client.decide(obs, goal, n=n, select=select, noise_key=key_base + steps, deadline_s=deadline_s)
            if r.status in (Status.OK, Status.LATE):
                action = np.array(r.action[: r.action_len], dtype=np.float32)
                latencies.append(time.perf_counter() - t0)
                if math.isfinite(r.score):  # NaN: the critic was not asked (N = 1, random)
                    scores.append(r.score)
            else:
                held += 1
        except NoAnswer:
            held += 1
        obs, _, terminated, truncated, info = env.step(action)
        if info.get("success"):
            return Episode(True, steps, held, latencies, scores)
        if terminated or truncated:
            return Episode(False, steps, held, latencies, scores)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--service", required=True, help="the name `dpx-edge serve --service` was given")
    p.add_argument("--env", default="pointmaze-medium-navigate-v0", help="an OGBench dataset/environment name")
    p.add_argument("--tasks", default="1,2,3,4,5")
    p.add_argument("--episodes", type=int, default=20, help="episodes per task")
    p.add_argument("--n", type=int, default=16, help="candidates per decision (1 = plain BC)")
    p.add_argument("--select", choices=sorted(SELECT), default="critic", help="critic's pick or a uniform one")
    p.add_argument("--deadline-ms", type=float, default=50.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--spin", action="store_true", help="poll for each answer instead of sleeping on the event")
    p.add_argument("--progress", action="store_true", help="one line per episode on stderr")
    args = p.parse_args()

    env = seedable_action_space(ogbench.make_env_and_datasets(args.env, env_only=True))
    client = DpxClient(args.service, spin=args.spin)
    tasks = [int(t) for t in args.tasks.split(",")]
    per_task, score_per_task, held, steps, latencies = [], [], 0, 0, []
    for task in tasks:
        wins, task_scores = 0, []
        for ep in range(args.episodes):
            seed = args.seed * 1_000_003 + task * 10_007 + ep
            e = run_episode(
                env, client, task, seed, args.n, SELECT[args.select], args.deadline_ms / 1000, seed << 12
            )
            wins += e.success
            held, steps = held + e.held, steps + e.steps
            latencies += e.latencies
            task_scores += e.scores
            if args.progress:
                outcome = "success" if e.success else "failure"
                print(f"task {task} episode {ep + 1}: {outcome} in {e.steps} steps", file=sys.stderr)
        per_task.append(wins / args.episodes)
        score_per_task.append(float(np.mean(task_scores)) if task_scores else None)
    lat = np.array(latencies) * 1e6 if latencies else np.array([np.nan])
    print(json.dumps(dict(
        env=args.env, n=args.n, select=args.select, episodes_per_task=args.episodes, seed=args.seed,
        success=float(np.mean(per_task)), per_task=per_task, steps=steps, held=held,
        score_per_task=score_per_task,
        latency_us=dict(p50=float(np.percentile(lat, 50)), p99=float(np.percentile(lat, 99))),
    )))


if __name__ == "__main__":
    main()
