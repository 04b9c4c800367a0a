#!/usr/bin/env bash
# Is dpx's IQL critic right, or only short of budget? dpx's IQL critic and an
# independent one (scripts/iql_reference.py, JAX) trained on the same 95% of
# a dataset's episodes for the same steps, both scored on the other 5%
# (goal ordering and action ranking, see that script). The two trainings run
# side by side, one per core; the results JSON goes to OUT.
#
#   PYTHON=VENV/bin/python3 scripts/compare-iql.sh DATA.npz DIR OUT.json
#
# PYTHON needs jax, numpy and onnxruntime (a virtual environment of its own:
# not the tests' requirements). STEPS (32000, dpx bench learn's critic
# budget) overrides the steps; DIR keeps the split, both runs and the bundle.
set -euo pipefail
data=${1:?usage: compare-iql.sh DATA.npz DIR OUT.json}
dir=${2:?usage: compare-iql.sh DATA.npz DIR OUT.json}
out=${3:?usage: compare-iql.sh DATA.npz DIR OUT.json}
steps=${STEPS:-32000}
python=${PYTHON:-python3}
dpx=target/release/dpx
cargo build --release --quiet -p dpx-trainer -p dpx-edge-cli
mkdir -p "$dir"
"$python" scripts/iql_reference.py split --data "$data" --out "$dir"
# The bundle needs a proposer; the comparison never asks it anything.
$dpx train proposer --data "$dir/train.npz" --steps 1000 --out "$dir/proposer" >/dev/null
$dpx train critic --kind iql --data "$dir/train.npz" --steps "$steps" --out "$dir/dpx-iql" >/dev/null &
dpx_job=$!
"$python" scripts/iql_reference.py train --data "$dir/train.npz" --steps "$steps" --out "$dir/reference.npz"
wait "$dpx_job"
$dpx export --proposer "$dir/proposer" --critic "$dir/dpx-iql" --out "$dir/bundle" >/dev/null
cpu=$(target/release/dpx-edge bench --bundle "$dir/bundle" --n 1 --rounds 1 --backends native-f32 --json |
    "$python" -c 'import json, sys; print(json.load(sys.stdin)["cpu"])')
"$python" scripts/iql_reference.py compare --eval "$dir/eval.npz" --bundle "$dir/bundle" \
    --reference "$dir/reference.npz" --cpu "$cpu" --dpx-run "$dir/dpx-iql" \
    --command "STEPS=$steps scripts/compare-iql.sh $*" --out "$out"
