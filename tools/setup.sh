#!/usr/bin/env bash
# Installs what grainca needs on a Debian or Ubuntu machine, then builds the Python
# package (with the executable) and its test dependencies into the Python of this shell.
#
# As root: installs the missing Debian packages (apt-get), then pip-installs grainca.
# As a normal user: installs nothing system-wide. If Debian packages are missing it
# names them and the one apt-get command to run as root, and stops; else it builds into
# the active virtual environment (python3 -m venv DIR && . DIR/bin/activate), or into
# PYTHON=/path/to/python. Safe to run again.
set -euo pipefail
cd "$(dirname "$0")/.."

# The C++ build (compiler, CMake, Ninja, the headers and HDF5), a virtual environment
# with Debian's Python (python3-venv, and python3-dev for the module's headers), the
# MPI build and netCDF's ncdump (both for tests).
DEBIAN_PACKAGES=(
  build-essential cmake ninja-build pkg-config
  libeigen3-dev librandom123-dev libtoml11-dev catch2 libhdf5-dev libcli11-dev
  python3-dev python3-venv
  openmpi-bin libopenmpi-dev
  netcdf-bin
  libudunits2-0
)
# Only root can use these: tests/python/test_wheel.py makes a bare Debian root
# filesystem to install the wheel into (it skips for a normal user).
ROOT_TEST_PACKAGES=(debootstrap)

if command -v dpkg >/dev/null 2>&1; then
  wanted=("${DEBIAN_PACKAGES[@]}")
  [ "$(id -u)" -ne 0 ] || wanted+=("${ROOT_TEST_PACKAGES[@]}")
  missing=()
  for p in "${wanted[@]}"; do
    dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
  done
  if [ ${#missing[@]} -gt 0 ]; then
    if [ "$(id -u)" -eq 0 ]; then
      echo "setup: installing Debian packages: ${missing[*]}"
      apt-get update -qq
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}"
    else
      echo "setup: these Debian packages are missing: ${missing[*]}" >&2
      echo "setup: install them as root (this script installs nothing system-wide for a normal user), then run it again:" >&2
      echo "  sudo apt-get install --no-install-recommends ${missing[*]}" >&2
      exit 1
    fi
  fi
else
  echo "setup: not a Debian system; install the equivalents of: ${DEBIAN_PACKAGES[*]} (docs/hpc.md maps each to what CMake looks for)" >&2
fi

PY=${PYTHON:-python3}
# pip installs into the Python it runs in. Outside a virtual environment that is a
# system directory a normal user cannot write, or one Debian marks as its own
# (EXTERNALLY-MANAGED, PEP 668): say so before pip fails at the end of a long build.
where=$("$PY" - <<'PYEOF'
import os, sys, sysconfig
venv = sys.prefix != sys.base_prefix
site = sysconfig.get_path("platlib")
d = site
while not os.path.exists(d):
    d = os.path.dirname(d)
managed = os.path.exists(os.path.join(sysconfig.get_path("stdlib"), "EXTERNALLY-MANAGED"))
if venv:
    print("ok")
elif managed:
    print(f"refuse {site} ({sys.executable}), which belongs to the system's package manager (EXTERNALLY-MANAGED)")
elif not os.access(d, os.W_OK):
    print(f"refuse {site} ({sys.executable}), which needs root")
else:
    print("ok")
PYEOF
)
if [ "${where%% *}" != ok ]; then
  echo "setup: no virtual environment is active, and pip would install into ${where#* }." >&2
  echo "setup: make one, activate it, and run this again:" >&2
  echo "  python3 -m venv ~/venvs/grainca && . ~/venvs/grainca/bin/activate && bash $0" >&2
  exit 1
fi

echo "setup: building and installing the grainca Python package (and its test and MPI dependencies) into $("$PY" -c 'import sys; print(sys.prefix)')"
"$PY" -m pip install --quiet --upgrade pip
"$PY" -m pip install --quiet ".[test,mpi]"
echo "setup: done ($("$PY" -c 'import grainca; print("grainca", grainca.__version__, "openmp" if grainca.have_openmp else "serial")'))"
