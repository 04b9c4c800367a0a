#!/usr/bin/env bash
# Which critic makes reranking work within a CPU budget? One dataset, one
# frozen proposer, several critics trained for the same number of steps, each
# evaluated as critic reranking among 16 on the same episodes; BC and random
# selection among 16 as references. Prints one JSON line per row.
#
#   scripts/compare-critics.sh [OUT] (STEPS=30000 EPISODES=20 by default)
set -euo pipefail
out=${1:-runs/critics}
steps=${STEPS:-30000}
episodes=${EPISODES:-20}
dpx=target/release/dpx
cargo build --release --quiet
mkdir -p "$out"
[ -f "$out/data.npz" ] || $dpx data gen --env pointmaze-medium --out "$out/data.npz"
[ -f "$out/proposer/checkpoint.postcard" ] || $dpx train proposer --data "$out/data.npz" --out "$out/proposer" --steps 30000 --hidden 256,256,256

# name | critic flags
variants=(
  "trl-128|--kind transitive --hidden 128,128,128"
  "trl-128-lambda0|--kind transitive --hidden 128,128,128 --distance-lambda 0"
  "trl-128-traj|--kind transitive --hidden 128,128,128 --goals 0,0.5,0.5,0"
  "iql-128|--kind iql --hidden 128,128,128"
  "iql-128-tau0.05|--kind iql --hidden 128,128,128 --tau 0.05"
)
eval_row() { # name bundle n select
  local r
  r=$($dpx eval --bundle "$2" --n "$3" --select "$4" --episodes "$episodes" --json)
  echo "{\"row\": \"$1\", \"n\": $3, \"select\": \"$4\", \"result\": $(echo "$r" | tr -d '\n ')}"
}
for v in "${variants[@]}"; do
  name=${v%%|*}
  flags=${v#*|}
  # shellcheck disable=SC2086
  [ -f "$out/$name/checkpoint.postcard" ] || $dpx train critic --data "$out/data.npz" --out "$out/$name" --steps "$steps" $flags
  $dpx export --proposer "$out/proposer" --critic "$out/$name" --out "$out/$name/bundle" 2>/dev/null
done
first=${variants[0]%%|*}
eval_row bc "$out/$first/bundle" 1 critic
eval_row random-16 "$out/$first/bundle" 16 random
for v in "${variants[@]}"; do
  name=${v%%|*}
  eval_row "rerank-16 $name" "$out/$name/bundle" 16 critic
done
