#!/usr/bin/env bash
# The quickstart on a dataset made with OGBench's own MuJoCo maze, then the
# same bundle evaluated in OGBench's MuJoCo environment through `dpx-edge
# serve` and the Python client: BC (N = 1), random among 16, critic rerank
# among 16, five tasks x EPISODES each. Prints one JSON line per row.
#
#   scripts/quickstart-ogbench.sh [OUT] (SEED=0 EPISODES=20 by default;
#   PRECISION=auto for the bf16 budget where the CPU has bf16 matmuls;
#   DPX_PYTHON, else .venv's Python, else python3, runs the Python parts)
set -euo pipefail
out=${1:-runs/quickstart-ogbench}
seed=${SEED:-0}
episodes=${EPISODES:-20}
precision=${PRECISION:-f32}
python=${DPX_PYTHON:-python3}
[ -n "${DPX_PYTHON:-}" ] || [ ! -x .venv/bin/python3 ] || python=.venv/bin/python3
cargo build --release --quiet
mkdir -p "$out"
data="$out/pointmaze-medium-navigate.npz"
[ -f "$data" ] || "$python" scripts/gen_ogbench_pointmaze.py --out "$data" --seed "$seed"
# The quickstart's own table goes to stderr, so stdout stays JSON lines.
[ -f "$out/summary.json" ] || target/release/dpx quickstart --data "$data" --out "$out" --seed "$seed" --precision "$precision" >&2

service="ogbench-check-$$"
target/release/dpx-edge serve --bundle "$out/bundle" --service "$service" &
server=$!
trap 'kill $server' EXIT
for row in "1 critic" "16 random" "16 critic"; do
  set -- $row
  r=$("$python" python/ogbench_eval.py --service "$service" --n "$1" --select "$2" --episodes "$episodes" --seed "$seed")
  echo "{\"row\": \"n=$1 $2\", \"mujoco\": $r}"
done
