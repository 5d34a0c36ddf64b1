#!/usr/bin/env bash
# The stress mode of the test suite: the tests that start a process and act while it
# runs (pytest marker "process": signals, kills, holds, concurrent starts), N times on
# the machine as it is and N times with every core kept busy by a CPU hog that this
# script starts and stops. A test that fails here waits on time or races a process.
#
#   bash tools/stress.sh [N] [pytest arguments]     (N: default 5; after tools/test.sh,
#                                                    which builds the MPI executable)
# Prints one line per run and a summary; exits 1 if any run failed.
set -euo pipefail
cd "$(dirname "$0")/.."
N=5
if [ $# -gt 0 ] && [[ $1 =~ ^[0-9]+$ ]]; then N=$1; shift; fi
PY=${PYTHON:-python3}
CORES=$(nproc 2>/dev/null || echo 2)
[ -x build/mpi/grainca ] && export GRAINCA_MPI_EXE="$PWD/build/mpi/grainca"

hogs=()
stop_hogs() {
  for p in "${hogs[@]+"${hogs[@]}"}"; do kill "$p" 2>/dev/null || true; done
  for p in "${hogs[@]+"${hogs[@]}"}"; do wait "$p" 2>/dev/null || true; done
  hogs=()
}
trap stop_hogs EXIT
# A signal stops the script, not only its hogs (the trap alone would carry on to the next run).
trap 'stop_hogs; exit 130' INT
trap 'stop_hogs; exit 143' TERM

failed=0
runs=0
for load in idle busy; do
  if [ "$load" = busy ]; then
    # One spinning process per core, each bounded by timeout in case this script dies.
    for _ in $(seq "$CORES"); do
      timeout 7200 "$PY" -c "while True: pass" &
      hogs+=($!)
    done
  fi
  for i in $(seq "$N"); do
    runs=$((runs + 1))
    log=$(mktemp)
    t0=$(date +%s)
    if "$PY" -m pytest -m process -q -p no:cacheprovider "$@" >"$log" 2>&1; then
      echo "stress: $load run $i: passed ($(tail -n 1 "$log" | tr -d '='), $(( $(date +%s) - t0 )) s)"
    else
      failed=$((failed + 1))
      echo "stress: $load run $i: FAILED"
      grep -E "^(FAILED|ERROR)" "$log" || tail -n 30 "$log"
    fi
    rm -f "$log"
  done
  stop_hogs
done
echo "stress: $failed of $runs runs failed ($N idle, $N with $CORES cores busy)"
[ "$failed" -eq 0 ]
