#!/usr/bin/env bash
# The test suite: C++ unit tests (Catch2, through ctest) and the Python tests (pytest).
# Run tools/setup.sh first.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
JOBS=$(nproc 2>/dev/null || echo 2)

echo "== C++ unit tests"
cmake -S . -B build/tests -G Ninja -DCMAKE_BUILD_TYPE=Release -DGRAINCA_TESTS=ON >/dev/null
cmake --build build/tests -j "$JOBS"
ctest --test-dir build/tests --output-on-failure -j "$JOBS"

echo "== Python tests"
"$PY" -m pytest "$@"
