#!/usr/bin/env bash
# Which critic settings make reranking work within the quickstart's budget?
# One quickstart run's dataset and frozen proposer, several critics trained
# for the same number of steps (3 x 256, goals half geometric and half
# uniform on the trajectory, as the quickstart's f32 budget was before its
# log-distance recipe, unless a variant names its own; the Q-learning one
# backs up through that same proposer), each exported
# with that proposer and scored as critic reranking among 16 on the same
# episodes (`dpx eval`, in-process native f32). Prints one JSON line per
# critic; runs two trainings at a time, one per core.
#
#   scripts/compare-critics.sh QUICKSTART_DIR [OUT]
#
# QUICKSTART_DIR is a finished `dpx quickstart --out DIR` (its data.npz and
# runs/proposer are read, never written); OUT defaults to DIR/critics.
# STEPS (32000) and EPISODES (20 per task) override the budget.
set -euo pipefail
qs=${1:?usage: compare-critics.sh QUICKSTART_DIR [OUT]}
out=${2:-$qs/critics}
steps=${STEPS:-32000}
episodes=${EPISODES:-20}
dpx=target/release/dpx
cargo build --release --quiet
mkdir -p "$out"

# name | flags of `dpx train critic` beyond the common ones
variants=(
  "glorot|"
  "first-layer-8|--first-layer-scale 8"
  "first-layer-16|--first-layer-scale 16"
  "expectile-0.9|--expectile 0.9"
  "first-layer-8-expectile-0.9|--first-layer-scale 8 --expectile 0.9"
  "first-layer-8-lambda-0|--first-layer-scale 8 --distance-lambda 0"
  "first-layer-8-one-member-2x-steps|--first-layer-scale 8 --ensemble 1 --steps $((2 * steps))"
  "lambda-0.35|--distance-lambda 0.35"
  "first-layer-16-lambda-0.35|--first-layer-scale 16 --distance-lambda 0.35"
  "iql|--kind iql --goals 0.2,0.5,0,0.3"
  "q-learning|--kind q-learning --proposer $qs/runs/proposer --goals 0.2,0.5,0,0.3"
)
train() { # name flags
  [ -f "$out/$1/checkpoint.postcard" ] && return
  local flags=$2
  [[ $flags == *--steps* ]] || flags="--steps $steps $flags"
  [[ $flags == *--goals* ]] || flags="--goals 0,0.5,0.5,0 $flags"
  # shellcheck disable=SC2086
  $dpx train critic --data "$qs/data.npz" --out "$out/$1" \
    --hidden 256,256,256 --seed 0 $flags 2>"$out/$1.log"
}
running=0
for v in "${variants[@]}"; do
  train "${v%%|*}" "${v#*|}" &
  running=$((running + 1))
  if [ "$running" -ge 2 ]; then
    wait -n
    running=$((running - 1))
  fi
done
wait
for v in "${variants[@]}"; do
  name=${v%%|*}
  $dpx export --proposer "$qs/runs/proposer" --critic "$out/$name" --out "$out/$name/bundle" >/dev/null 2>&1
  r=$($dpx eval --bundle "$out/$name/bundle" --n 16 --select critic --episodes "$episodes" --json)
  echo "{\"critic\": \"$name\", \"flags\": \"${v#*|}\", \"result\": $(echo "$r" | tr -d '\n ')}"
done
