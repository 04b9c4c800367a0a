#!/usr/bin/env bash
# The firmware (firmware/: a decision on a Cortex-M4F, no OS, no heap)
# built for thumbv7em-none-eabihf and run on QEMU's MPS2 AN386 board; its
# 100 decisions are then checked against the host's native int8 decisions,
# bit for bit (edge/tests/cortex_m.rs). Prints the footprint line.
#
#   scripts/test_cortex_m.sh [--record]
#
# --record writes the footprint to results/targets/cortex-m4-footprint.json.
# Needs `rustup target add thumbv7em-none-eabihf` and Debian's
# qemu-system-arm (`.ci/run` installs them). Emulation proves the bits, not
# the speed: QEMU does not model the core's cycles.
set -euo pipefail
cd "$(dirname "$0")/.."
record=false
case "${1:-}" in
    --record) record=true ;;
    "") ;;
    *) echo "usage: $0 [--record]" >&2; exit 2 ;;
esac
(cd firmware && cargo build --locked --release)
elf=firmware/target/thumbv7em-none-eabihf/release/dpx-firmware
log="$PWD/target/cortex-m.log"
mkdir -p target
timeout 600 qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -nographic \
    -semihosting-config enable=on,target=native -kernel "$elf" > "$log"
# --workspace: the features of the README's test run, whose build this reuses.
DPX_CORTEX_M_LOG="$log" cargo test --locked --release --workspace --test cortex_m -- --ignored
grep '^footprint ' "$log"
if $record; then
    mkdir -p results/targets
    grep '^footprint ' "$log" | sed 's/^footprint //' | python3 -c '
import json, sys
f = json.load(sys.stdin)
out = {
    "command": "scripts/test_cortex_m.sh --record",
    "cpu": "Cortex-M4F, emulated: QEMU mps2-an386",
    "bundle": "models/pointmaze-medium (int8)",
    "candidates": 16,
    "decisions_checked": 100,
    **f,
}
json.dump(out, open("results/targets/cortex-m4-footprint.json", "w"), indent=2)
print("wrote results/targets/cortex-m4-footprint.json")
'
fi
