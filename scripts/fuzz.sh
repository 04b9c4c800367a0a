#!/usr/bin/env bash
# Runs every fuzz target (fuzz/fuzz_targets/) for RUNS executions each
# (default 1000000), or for SECONDS each with --seconds, one target per core
# at a time, growing the committed corpora in fuzz/corpus/. Prints each
# target's executions and whether it crashed; a crash leaves its input in
# fuzz/artifacts/TARGET/ and makes the script fail (once fixed, keep it in
# fuzz/regressions/TARGET/, which every run replays).
#
#   scripts/fuzz.sh                 # 1,000,000 executions per target
#   scripts/fuzz.sh --seconds 20    # CI: 20 seconds per target
#
# Needs a nightly toolchain and cargo-fuzz (`rustup toolchain install nightly
# && cargo install cargo-fuzz --locked`).
set -euo pipefail
cd "$(dirname "$0")/../fuzz"

limit="-runs=${1:-1000000}"
if [[ "${1:-}" == "--seconds" ]]; then
    limit="-max_total_time=${2:?--seconds needs a number}"
fi
targets=(manifest weights bundle wire npz)

# The bundle, weights and npz targets write files on every execution: on
# tmpfs that is ten times faster than on a disk.
if [[ -z "${TMPDIR:-}" && -w /dev/shm ]]; then
    export TMPDIR=/dev/shm
fi
cargo +nightly fuzz build -O
mkdir -p logs
run() {
    local t=$1
    # Inputs that once crashed a target (fuzz/regressions/TARGET/) are run
    # first every time; new finds go to the corpus only.
    local dirs=("corpus/$t")
    if [[ -d "regressions/$t" ]]; then dirs+=("regressions/$t"); fi
    # -rss_limit_mb: the loaders' typed refusals must not come from running out of memory.
    cargo +nightly fuzz run -O "$t" "${dirs[@]}" -- "$limit" -rss_limit_mb=1024 \
        -print_final_stats=1 >"logs/$t.log" 2>&1
}
status=0
running=0
for t in "${targets[@]}"; do
    # One target per core: start the next as soon as any one ends.
    if (( running >= $(nproc) )); then
        wait -n || status=1
        running=$((running - 1))
    fi
    run "$t" &
    running=$((running + 1))
done
while (( running > 0 )); do
    wait -n || status=1
    running=$((running - 1))
done

for t in "${targets[@]}"; do
    execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "logs/$t.log" | grep -o '[0-9]*$' || echo "?")
    if grep -q 'SUMMARY: libFuzzer\|panicked' "logs/$t.log"; then
        echo "$t: CRASHED after $execs executions (fuzz/logs/$t.log, fuzz/artifacts/$t/)"
        status=1
    else
        echo "$t: $execs executions, 0 crashes"
    fi
done
exit $status
