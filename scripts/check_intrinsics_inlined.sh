#!/usr/bin/env bash
# Fails if a SIMD intrinsic was compiled as a function of its own in the
# crates with hand-written kernels. An intrinsic inlines only into code that
# has its target features; one reached through a closure or a helper that
# the compiler keeps apart from the #[target_feature] function (a closure
# does not inherit the features of a generic function it is written in)
# becomes a call per instruction, which ran a kernel tens of times slower
# and still computed the right bits, so no test would notice.
#
#   scripts/check_intrinsics_inlined.sh   # after `cargo test --release --workspace`
set -euo pipefail
cd "$(dirname "$0")/.."
# The libraries exactly as the workspace's release tests built them (no rebuild).
rlibs=$(cargo test --locked --release --workspace --no-run --message-format=json 2>/dev/null |
    python3 -c '
import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m["target"]["name"] in ("dpx_edge", "dpx_mlp", "dpx_cpu"):
        print("\n".join(f for f in m["filenames"] if f.endswith(".rlib")))
' | sort -u)
[ -n "$rlibs" ] || { echo "no dpx-edge, dpx-mlp or dpx-cpu library found" >&2; exit 1; }
status=0
for f in $rlibs; do
    apart=$(nm -C "$f" 2>/dev/null | grep -E ' [tT] core::core_arch::' || true)
    if [ -n "$apart" ]; then
        echo "$(basename "$f"): intrinsics compiled apart from their kernels:" >&2
        echo "$apart" >&2
        status=1
    fi
done
[ $status = 0 ] && echo "every intrinsic inlined into its kernel ($(echo "$rlibs" | wc -l) libraries)"
exit $status
