#!/usr/bin/env bash
# CI under load: clone the repository afresh, keep every core busy with a CPU hog, and run `bash .ci/run`
# RUNS times in a row in that clone (the first run creates its virtual environment, the others reuse it).
# Prints one line per run (exit status, wall seconds, pytest's closing line) and a summary; exits 0 only
# if every run passed.  Usage: benchmarks/ci_under_load.sh [RUNS=5] [HOGS=number of cores]
set -uo pipefail
RUNS="${1:-5}"
HOGS="${2:-$(nproc)}"
SRC="$(cd "$(dirname "$0")/.." && pwd)"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/cenav-ci-load.XXXXXX")"
HOG_PIDS=()
CI_PID=""
cleanup() {  # the hogs, and the CI run's whole process group (pytest and what it started)
  [ -n "$CI_PID" ] && kill -TERM -- "-$CI_PID" 2>/dev/null
  for pid in "${HOG_PIDS[@]}"; do kill "$pid" 2>/dev/null; done
  wait 2>/dev/null
}
trap 'exit 130' INT
trap 'exit 143' TERM
trap cleanup EXIT
git clone --quiet "$SRC" "$WORK/cenav"
for _ in $(seq "$HOGS"); do
  python3 -c 'while True: pass' &
  HOG_PIDS+=("$!")
done
echo "clone: $WORK/cenav ($(git -C "$WORK/cenav" rev-parse --short HEAD)); $HOGS CPU hogs on $(nproc) cores"
passed=0
for i in $(seq "$RUNS"); do
  start=$(date +%s)
  # in a session of its own, waited on with `wait` (which a signal interrupts, unlike a foreground child)
  setsid bash -c 'cd "$1" && CI=true exec bash .ci/run' _ "$WORK/cenav" >"$WORK/run$i.log" 2>&1 &
  CI_PID=$!
  wait "$CI_PID"
  rc=$?
  CI_PID=""
  secs=$(( $(date +%s) - start ))
  closing=$(grep -E '(passed|failed|error)' "$WORK/run$i.log" | tail -1)
  echo "run $i: exit $rc in ${secs} s: $closing"
  [ "$rc" -eq 0 ] && passed=$((passed + 1))
done
echo "$passed of $RUNS runs passed under load (logs in $WORK)"
[ "$passed" -eq "$RUNS" ]
