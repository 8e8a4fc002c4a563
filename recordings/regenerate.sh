#!/usr/bin/env bash
# Regenerates the reference recordings in this folder: each built-in
# sequence with PI anti-windup, fast-travel with state feedback, fast- and
# slow-travel with the Ziegler-Nichols PID, against the built-in virtual
# device (seed 1, 5x real time, full 250 Hz telemetry), zstd level 19.
# About 2.6 MB in total (each run records its homing and the plant truth).
#
#   recordings/regenerate.sh            # from the repository root
#   SLEDGE_BIN=target/debug/sledge-bench recordings/regenerate.sh
#                                       # an existing build (the same runs:
#                                       # lock step does not depend on it)
#
# Verdicts are whatever the current firmware core gives; the replay tests
# check that replaying each file reproduces the verdict recorded in it.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -n "${SLEDGE_BIN:-}" ]; then
  bin=$SLEDGE_BIN
else
  cargo build --release -p sledge-bench --bin sledge-bench
  bin=target/release/sledge-bench
fi
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
runs=(
  "slow-travel pi-anti-windup"
  "fast-travel pi-anti-windup"
  "clamp-speed-check pi-anti-windup"
  "glass-open-during-fast pi-anti-windup"
  "fast-travel state-feedback"
  "slow-travel zn-pid"
  "fast-travel zn-pid"
)
rm -f recordings/*.mcap
for r in "${runs[@]}"; do
  set -- $r
  out="$tmp/$1-$2"
  # Exit code 1 (fail) is a result too; 2 (bench error) is not.
  code=0
  SLEDGE_MCAP_ZSTD_LEVEL=19 SLEDGE_BENCH_SOCKET=/nonexistent \
    "$bin" run "$1" --controller "$2" --speed 5 --seed 1 --out "$out" --no-daemon >/dev/null || code=$?
  if [ "$code" -ge 2 ]; then
    echo "bench error for $1 $2" >&2
    exit 1
  fi
  mv "$out"/*.mcap "recordings/$1-$2.mcap"
  echo "recordings/$1-$2.mcap (exit $code)"
done
du -ch recordings/*.mcap | tail -1
