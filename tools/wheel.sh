#!/usr/bin/env bash
# A portable wheel: bash tools/wheel.sh DIR writes DIR/grainca-VERSION-cpXY-cpXY-manylinux_2_NN_x86_64.whl,
# which pip installs on a machine with no compiler, HDF5 or Eigen (README, "With pip").
#
# pip builds the wheel (the Debian packages of tools/setup.sh must be installed), then
# auditwheel repair copies every shared library that grainca._core and the executable
# (grainca/bin/grainca, where a repaired RPATH reaches them) load, beyond the few every
# manylinux system has (glibc, libstdc++, libgcc_s, libm), into the wheel's
# grainca.libs/. The tag is the oldest glibc whose symbols the binaries use: built on
# Debian 12, manylinux_2_34 (Ubuntu 22.04, RHEL 9 and newer). The wheel is for the
# Python that builds it (PYTHON, default python3).
set -euo pipefail
if [ $# -ne 1 ]; then
  echo "usage: bash tools/wheel.sh DIR" >&2
  exit 2
fi
mkdir -p "$1"
OUT=$(cd "$1" && pwd)
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
# auditwheel runs patchelf from PATH: take the one pip installed beside this Python.
PATH="$("$PY" -c 'import sysconfig; print(sysconfig.get_path("scripts"))'):$PATH"
if ! "$PY" -m auditwheel --version >/dev/null 2>&1 || ! command -v patchelf >/dev/null 2>&1; then
  echo "wheel: auditwheel and patchelf are missing: $PY -m pip install auditwheel patchelf (or bash tools/setup.sh)" >&2
  exit 1
fi
RAW=$(mktemp -d)
trap 'rm -rf "$RAW"' EXIT
echo "wheel: building"
# A build folder of its own: the isolated build would clear a kept one (build/) anyway.
"$PY" -m pip wheel --quiet --no-deps --wheel-dir "$RAW" --config-settings=build-dir="$RAW/build" .
echo "wheel: bundling its libraries (auditwheel repair)"
"$PY" -m auditwheel repair --wheel-dir "$RAW/repaired" "$RAW"/grainca-*.whl
for w in "$RAW"/repaired/*.whl; do
  mv -f "$w" "$OUT/"
  echo "wheel: wrote $OUT/$(basename "$w")"
done
