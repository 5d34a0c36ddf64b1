"""Where the ``grainca`` executable is, for the parts of the package that run it
(``grainca.run``, ``grainca.sweep``), for the tests, and for the ``grainca`` that pip
puts on PATH: one lookup, so they all run the same one.

pip installs the executable inside the package, ``grainca/bin/grainca``: there a
repaired wheel's RPATH reaches the libraries bundled beside the package
(``grainca.libs/``, tools/wheel.sh), which a copy in the environment's ``bin/`` could
not. The environment's ``bin/grainca`` is a launcher (python/scripts/grainca) that
loads this file alone and calls :func:`launch`.

Stdlib only, and nothing of the package imported: the launcher loads this module by
its path so that a command does not wait for numpy and scipy first.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path


def packaged() -> Path:
    """The executable installed inside this package (it may be absent: a build with
    ``GRAINCA_APP=OFF``)."""
    return Path(__file__).resolve().parent / "bin" / "grainca"


def _runnable(p: Path) -> bool:
    return p.is_file() and os.access(p, os.X_OK)


def find_executable() -> str:
    """The grainca executable: ``$GRAINCA_EXE``, else the one inside this package,
    else the first ``grainca`` on ``PATH`` (a CMake install, say).

    Raises ``FileNotFoundError`` if there is none.
    """
    env = os.environ.get("GRAINCA_EXE")
    if env:
        return env
    p = packaged()
    if _runnable(p):
        return str(p)
    w = shutil.which("grainca")
    if w:
        return w
    raise FileNotFoundError(f"the grainca executable is not installed (pip install puts it at {p}; "
                            "or set GRAINCA_EXE)")


def launch(argv: list[str]) -> None:
    """Replaces this process with the packaged executable (same PID, so signals and
    exit codes are the executable's own). Only the packaged one: a ``grainca`` found on
    PATH may be this launcher again."""
    p = packaged()
    if not _runnable(p):
        print(f"grainca: error: the grainca executable is missing from this installation ({p}); "
              "reinstall grainca", file=sys.stderr)
        sys.exit(1)
    os.execv(p, [str(p), *argv])
