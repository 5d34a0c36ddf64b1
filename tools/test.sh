#!/usr/bin/env bash
# The test suite: C++ unit tests (Catch2, through ctest) and the Python tests (pytest).
# Run tools/setup.sh first.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
JOBS=$(nproc 2>/dev/null || echo 2)

# The build folder: build/ in the checkout (GRAINCA_BUILD_DIR to choose another), or,
# where the checkout cannot be written (a read-only or another user's copy), this
# user's own outside it. The tests find it in GRAINCA_BUILD_DIR.
BUILD=${GRAINCA_BUILD_DIR:-build}
PYTEST_CACHE=()
if ! { mkdir -p "$BUILD" 2>/dev/null && [ -w "$BUILD" ]; }; then
  BUILD="${XDG_CACHE_HOME:-$HOME/.cache}/grainca/build-$(pwd -P | sha256sum | cut -c1-12)"
  mkdir -p "$BUILD"
  echo "tools/test.sh: $PWD cannot be written; building in $BUILD"
  # pytest's and hypothesis's own caches go there too (each warns, and warnings are errors).
  export HYPOTHESIS_STORAGE_DIRECTORY="$BUILD/hypothesis"
  PYTEST_CACHE=(-o "cache_dir=$BUILD/pytest_cache")
fi
BUILD=$(cd "$BUILD" && pwd)
export GRAINCA_BUILD_DIR="$BUILD"

echo "== C++ unit tests"
cmake -S . -B "$BUILD/tests" -G Ninja -DCMAKE_BUILD_TYPE=Release -DGRAINCA_TESTS=ON >/dev/null
cmake --build "$BUILD/tests" -j "$JOBS"
# catch_discover_tests lists each binary's tests at build time; a binary that aborts
# before main (two rules registered with one stream, say) lists none, and ctest would
# then pass without running it. So each binary must list its tests and not crash.
for bin in "$BUILD/tests/grainca_tests" "$BUILD/tests/grainca_io_tests"; do
  rc=0
  names=$("$bin" --list-test-names-only 2>&1) || rc=$?
  if [ "$rc" -ge 128 ] || [ -z "$names" ]; then
    echo "tools/test.sh: $bin does not list its tests (exit $rc): $names" >&2
    exit 1
  fi
done
ctest --test-dir "$BUILD/tests" --output-on-failure -j "$JOBS"

# The MPI build of the executable (docs/hpc.md), for tests/python/test_mpi.py.
if command -v mpirun >/dev/null 2>&1; then
  echo "== MPI build of the executable"
  cmake -S . -B "$BUILD/mpi" -G Ninja -DCMAKE_BUILD_TYPE=Release -DGRAINCA_MPI=ON -DGRAINCA_TESTS=OFF >/dev/null
  cmake --build "$BUILD/mpi" -j "$JOBS"
  export GRAINCA_MPI_EXE="$BUILD/mpi/grainca"
fi

echo "== Python tests"
"$PY" -m pytest "${PYTEST_CACHE[@]}" "$@"
