"""Where the ``grainca`` executable is, for the parts of the package that run it
(``grainca.sweep``) and for the tests: one lookup, so they all run the same one."""

from __future__ import annotations

import os
import shutil
import sys
import sysconfig
from pathlib import Path


def find_executable() -> str:
    """The grainca executable: ``$GRAINCA_EXE``, else the one pip installed beside
    this Python (the environment's ``bin/``), else the first on ``PATH``.

    Raises ``FileNotFoundError`` if there is none.
    """
    env = os.environ.get("GRAINCA_EXE")
    if env:
        return env
    for d in (Path(sys.executable).parent, Path(sysconfig.get_path("scripts"))):
        p = d / "grainca"
        if p.is_file() and os.access(p, os.X_OK):
            return str(p)
    p = shutil.which("grainca")
    if p:
        return p
    raise FileNotFoundError("the grainca executable is not installed (pip install . puts it beside python; "
                            "or set GRAINCA_EXE)")
