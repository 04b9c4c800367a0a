#!/usr/bin/env bash
# The edge's kernel tests and the committed bundle's decisions on every
# kernel path, for aarch64 under qemu-user: once on a CPU with dotprod and
# i8mm (qemu's `max`), once on a Cortex-A53 (ARMv8.0: NEON, no dotprod), so
# that the SDOT, SMMLA and base NEON paths all run. Prints which paths ran
# and fails unless each CPU ran its own.
#
#   scripts/test_aarch64.sh
#
# Needs Debian's gcc-aarch64-linux-gnu, libc6-dev-arm64-cross and qemu-user,
# and `rustup target add aarch64-unknown-linux-gnu` (`.ci/run` installs them).
# What runs natively only: the allocation counts and the control-loop
# clients (edge/tests/alloc.rs: an emulated decision takes about a hundred
# times as long, so its deadlines cannot hold), the examples (they start
# processes, which qemu-user does not emulate without binfmt), and the
# cross-crate tests (the trainer, tract and the Python clients).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc
for cpu in max cortex-a53; do
    log="$PWD/target/paths-aarch64-$cpu.log"
    rm -f "$log"
    CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu -cpu $cpu" \
        DPX_PATHS_LOG="$log" \
        cargo test --locked --release --target aarch64-unknown-linux-gnu \
        -p dpx-shared -p dpx-cpu -p dpx-edge --lib --test paths
    echo "aarch64 on qemu -cpu $cpu:"
    if [[ $cpu == max ]]; then
        python3 scripts/check_paths.py "$log" --require 'edge f32 matmul=portable,neon' \
            --require 'edge int8 matmul=portable,dotprod,i8mm' \
            --require 'edge int8 bundle decisions=dotprod,i8mm'
    else
        python3 scripts/check_paths.py "$log" --require 'edge f32 matmul=portable,neon' \
            --require 'edge int8 bundle decisions=neon' --require 'edge f32 bundle decisions=neon'
    fi
done
