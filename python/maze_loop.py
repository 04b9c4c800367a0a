#!/usr/bin/env python3
"""An example control loop: OGBench's pointmaze (MuJoCo) driven by a served
dpx policy, one episode.

Each step sends the observation and the task's goal to `dpx-edge serve
--service NAME` with a deadline, applies the answer, and holds the last
action when the answer is late or refused. Prints a JSON line: success,
steps, how many steps held the last action, and the answer latency p50/p99.
`ogbench_eval.py` runs the same loop over all five tasks.
"""
import argparse
import json

import numpy as np
import ogbench

from dpx_client import DpxClient
from ogbench_eval import run_episode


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

    env = ogbench.make_env_and_datasets(args.env, env_only=True)
    client = DpxClient(args.service, spin=args.spin)
    e = run_episode(env, client, args.task, args.seed, args.n, 0, args.deadline_ms / 1000, 0)
    lat = np.array(e.latencies) * 1e6 if e.latencies else np.array([np.nan])
    print(json.dumps(dict(
        success=e.success, steps=e.steps, held=e.held,
        latency_us=dict(p50=float(np.percentile(lat, 50)), p99=float(np.percentile(lat, 99))),
    )))


if __name__ == "__main__":
    main()
