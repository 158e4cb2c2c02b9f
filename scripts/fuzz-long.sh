#!/usr/bin/env bash
# Longer fuzz runs: each TARGET for SECONDS, all at once, from scratch copies
# of the committed corpus (libFuzzer writes new inputs into its first corpus
# directory; the committed one stays small). Logs, with libFuzzer's final
# stats and /usr/bin/time's peak RSS, in $FUZZ_LOG_DIR (default /tmp).
#
#   scripts/fuzz-long.sh 600 map_compile map_decode
#
# Needs cargo-fuzz on PATH (`cargo install cargo-fuzz --locked`).
set -euo pipefail
seconds=$1; shift
(($#)) || { echo "usage: scripts/fuzz-long.sh SECONDS TARGET..." >&2; exit 2; }
cd "$(dirname "$0")/.."
logs=${FUZZ_LOG_DIR:-/tmp}
cargo fuzz build --sanitizer none
pids=()
for t in "$@"; do
    work=$(mktemp -d "/tmp/fuzz-$t.XXXXXX")
    cp -r "fuzz/corpus/$t/." "$work"
    /usr/bin/time -v cargo fuzz run --sanitizer none "$t" "$work" -- \
        -max_total_time="$seconds" -print_final_stats=1 >"$logs/fuzz-$t.log" 2>&1 &
    pids+=($!)
done
rc=0
for p in "${pids[@]}"; do wait "$p" || rc=1; done
for t in "$@"; do
    echo "== $t"; grep -E '^#[0-9]+ +(INITED|DONE)|^stat::number_of_executed_units|Maximum resident' "$logs/fuzz-$t.log" || true
done
exit $rc
