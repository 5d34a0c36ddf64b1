#!/usr/bin/env bash
# Installs everything grainca needs on a bare Debian 12 machine: the Debian
# packages of the C++ build (as root, apt-get) and the Python package with its
# test dependencies (pip). Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."

DEBIAN_PACKAGES=(
  build-essential cmake ninja-build pkg-config
  libeigen3-dev librandom123-dev libtoml11-dev catch2 libhdf5-dev libcli11-dev
  openmpi-bin libopenmpi-dev
  netcdf-bin
  libudunits2-0
)

if command -v apt-get >/dev/null 2>&1; then
  SUDO=""
  [ "$(id -u)" -eq 0 ] || SUDO="sudo"
  missing=()
  for p in "${DEBIAN_PACKAGES[@]}"; do
    dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    echo "setup: installing Debian packages: ${missing[*]}"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
  fi
else
  echo "setup: not a Debian system; install these yourself: ${DEBIAN_PACKAGES[*]}" >&2
fi

PY=${PYTHON:-python3}
echo "setup: building and installing the grainca Python package (and its test and MPI dependencies)"
"$PY" -m pip install --quiet --upgrade pip
"$PY" -m pip install --quiet ".[test,mpi]"
echo "setup: done ($("$PY" -c 'import grainca; print("grainca", grainca.__version__, "openmp" if grainca.have_openmp else "serial")'))"
