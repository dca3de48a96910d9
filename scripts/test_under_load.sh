#!/usr/bin/env bash
# Run the whole suite N times in a row (default 3) while two busy loops load the machine,
# as issue 8 asks: a test that passes only on a quiet machine will one day block a landing.
#
#   scripts/test_under_load.sh            # 3 runs of ./test.sh, two busy loops
#   scripts/test_under_load.sh 1 -m core  # 1 run, extra arguments go to ./test.sh
#
# Prints one line per run (exit code, wall time, pytest's closing line) and a last line
# "load: R of N runs passed"; exits non-zero when any run failed. Logs: /tmp/redres-load/.
set -uo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
runs="${1:-3}"
shift || true
logdir="${REDRES_LOAD_LOGS:-/tmp/redres-load}"
mkdir -p "$logdir"
scripts/ensure_venv.sh
python_bin=".venv/bin/python"
loaders=()
cleanup() {
    for pid in "${loaders[@]}"; do kill "$pid" 2>/dev/null; done
}
trap cleanup EXIT INT TERM
# Two busy loops, each bounded by `timeout` so that nothing outlives a killed script.
for _ in 1 2; do
    timeout 7200 "$python_bin" -c "while True: pass" &
    loaders+=("$!")
done
passed=0
for i in $(seq 1 "$runs"); do
    log="$logdir/run$i.log"
    start=$(date +%s)
    ./test.sh "$@" >"$log" 2>&1
    rc=$?
    secs=$(($(date +%s) - start))
    last=$(grep -E "passed|failed|error" "$log" | tail -n 1)
    echo "load run $i: exit $rc, ${secs} s: $last"
    [ "$rc" -eq 0 ] && passed=$((passed + 1))
done
echo "load: $passed of $runs runs passed"
[ "$passed" -eq "$runs" ]
