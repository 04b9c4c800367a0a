#!/usr/bin/env bash
# Is dpx's IQL critic right, or only short of budget? dpx's IQL critic and an
# independent one (scripts/iql_reference.py, JAX) trained on the same 95% of
# a dataset's episodes for the same steps, then:
# - both scored on the other 5% (goal ordering and action ranking, see that
#   script);
# - both reranking the same proposer's candidates in OGBench's MuJoCo
#   environment: the reference taken into a dpx checkpoint (`dpx import`),
#   each critic bundled in int8 with the proposer and served by `dpx-edge
#   serve`, EPISODES per task at each N of NS, BC (N = 1) beside them.
# The two critics train side by side, one per core (the proposer after
# dpx's); the results JSON goes to OUT.
#
#   PYTHON=VENV/bin/python3 scripts/compare-iql.sh DATA.npz DIR OUT.json
#
# PYTHON needs jax, numpy and onnxruntime (a virtual environment of its own:
# not the tests' requirements); DPX_PYTHON, else .venv's Python, runs the
# MuJoCo evaluations (the tests' requirements: ogbench). STEPS (32000, dpx
# bench learn's critic budget) sets the critics' steps, PROPOSER_STEPS
# (100000) the proposer's, ENV (pointmaze-medium-navigate-v0) the
# environment, NS ("4 16") the candidate counts, EPISODES (20) the episodes
# per task. DIR keeps the split, the runs, the bundles and the evaluations;
# a run started again takes up what DIR already holds at the same steps.
set -euo pipefail
data=${1:?usage: compare-iql.sh DATA.npz DIR OUT.json}
dir=${2:?usage: compare-iql.sh DATA.npz DIR OUT.json}
out=${3:?usage: compare-iql.sh DATA.npz DIR OUT.json}
steps=${STEPS:-32000}
proposer_steps=${PROPOSER_STEPS:-100000}
env=${ENV:-pointmaze-medium-navigate-v0}
ns=${NS:-4 16}
episodes=${EPISODES:-20}
python=${PYTHON:-python3}
eval_python=${DPX_PYTHON:-python3}
[ -n "${DPX_PYTHON:-}" ] || [ ! -x .venv/bin/python3 ] || eval_python=.venv/bin/python3
dpx=target/release/dpx
cargo build --release --quiet -p dpx-trainer -p dpx-edge-cli
mkdir -p "$dir/eval"

# Whether run folder $1 finished $2 steps.
finished() { [ -f "$1/timing.json" ] && grep -q "\"steps\":$2[,}]" "$1/timing.json"; }

[ -f "$dir/train.npz" ] || "$python" scripts/iql_reference.py split --data "$data" --out "$dir"
{
  finished "$dir/dpx-iql" "$steps" ||
    $dpx train critic --kind iql --data "$dir/train.npz" --steps "$steps" --out "$dir/dpx-iql" >/dev/null
  finished "$dir/proposer" "$proposer_steps" ||
    $dpx train proposer --data "$dir/train.npz" --steps "$proposer_steps" --out "$dir/proposer" >/dev/null
} &
dpx_job=$!
"$python" -c 'import numpy as np, sys; sys.exit(int(np.load(sys.argv[1])["steps"]) != int(sys.argv[2]))' \
  "$dir/reference.npz" "$steps" 2>/dev/null ||
  "$python" scripts/iql_reference.py train --data "$dir/train.npz" --steps "$steps" --out "$dir/reference.npz"
wait "$dpx_job"

"$python" scripts/iql_reference.py to-dpx --reference "$dir/reference.npz" --out "$dir/reference.json"
$dpx import --critic "$dir/reference.json" --like "$dir/dpx-iql" --out "$dir/reference-iql" >/dev/null
for critic in dpx reference; do
  bundle="$dir/bundle-$critic"
  $dpx export --proposer "$dir/proposer" --critic "$dir/$critic-iql" --out "$bundle" \
    --quant int8 --data "$dir/train.npz" >/dev/null
  service="compare-iql-$$-$critic"
  target/release/dpx-edge serve --bundle "$bundle" --service "$service" --backend native-int8 \
    > "$dir/eval/$critic.server.log" 2>&1 &
  server=$!
  trap 'kill $server 2>/dev/null' EXIT
  rows=$ns
  [ "$critic" = dpx ] && rows="1 $rows"
  for n in $rows; do
    name="$critic-n$n"
    [ "$n" = 1 ] && name=bc-n1
    # Through a temporary file: an evaluation cut short leaves no result.
    [ -f "$dir/eval/$name.json" ] || {
      "$eval_python" python/ogbench_eval.py --env "$env" --service "$service" --n "$n" \
        --episodes "$episodes" > "$dir/eval/$name.json.tmp"
      mv "$dir/eval/$name.json.tmp" "$dir/eval/$name.json"
    }
  done
  kill $server
  wait $server 2>/dev/null || true
done

cpu=$(target/release/dpx-edge bench --bundle "$dir/bundle-dpx" --n 1 --rounds 1 --backends native-f32 --json |
    "$python" -c 'import json, sys; print(json.load(sys.stdin)["cpu"])')
"$python" scripts/iql_reference.py compare --eval "$dir/eval.npz" --bundle "$dir/bundle-dpx" \
    --reference "$dir/reference.npz" --evals "$dir/eval" --cpu "$cpu" --dpx-run "$dir/dpx-iql" \
    --command "STEPS=$steps PROPOSER_STEPS=$proposer_steps ENV=$env NS=\"$ns\" EPISODES=$episodes scripts/compare-iql.sh $*" \
    --out "$out"
