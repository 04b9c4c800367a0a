#!/usr/bin/env python3
"""An example control loop: OGBench's pointmaze (MuJoCo) driven by a served
dpx policy.

Each step sends the observation and the task's goal to `dpx-edge serve
--service NAME` with a deadline, applies the answer, and holds the last
action when the answer is late or refused. Prints a JSON line: success,
steps, how many steps held the last action, and the answer latency p50/p99.
"""
import argparse
import json
import time

import numpy as np
import ogbench

from dpx_client import DpxClient, NoAnswer, Status


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--service", required=True)
    p.add_argument("--env", default="pointmaze-medium-navigate-v0")
    p.add_argument("--task", type=int, default=1)
    p.add_argument("--n", type=int, default=16)
    p.add_argument("--deadline-ms", type=float, default=50.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--spin", action="store_true", help="poll for each answer instead of sleeping on the event")
    args = p.parse_args()

    # OGBench's maze draws its start and goal noise from numpy's global
    # generator, not from the env's seeded one: seed both, or runs differ.
    np.random.seed(args.seed)
    env = ogbench.make_env_and_datasets(args.env, env_only=True)
    obs, info = env.reset(seed=args.seed, options=dict(task_id=args.task))
    goal = info["goal"]
    client = DpxClient(args.service, spin=args.spin)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    held, latencies, success, steps = 0, [], False, 0
    # The env's time limit (1000 steps for pointmaze) ends the episode.
    while True:
        steps += 1
        t0 = time.perf_counter()
        try:
            r = client.decide(obs, goal, n=args.n, noise_key=steps, deadline_s=args.deadline_ms / 1000)
            if r.status in (Status.OK, Status.LATE):
                action = np.array(r.action[: r.action_len], dtype=np.float32)
                latencies.append(time.perf_counter() - t0)
            else:
                held += 1
        except NoAnswer:
            held += 1
        obs, _, terminated, truncated, info = env.step(action)
        if info.get("success"):
            success = True
            break
        if terminated or truncated:
            break
    lat = np.array(latencies) * 1e6 if latencies else np.array([np.nan])
    print(json.dumps(dict(
        success=success, steps=steps, held=held,
        latency_us=dict(p50=float(np.percentile(lat, 50)), p99=float(np.percentile(lat, 99))),
    )))


if __name__ == "__main__":
    main()
