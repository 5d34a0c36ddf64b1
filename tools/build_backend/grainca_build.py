"""grainca's build backend: scikit-build-core, with one choice made here.

pip builds in the source tree. Where it can write there, the CMake build is kept in
build/{wheel_tag} between installs, so that a reinstall after a change recompiles only
what changed (seconds instead of minutes). Where it cannot (a read-only or another
user's checkout, a cluster's shared copy) scikit-build-core's own default applies: a
temporary folder, removed after the build. A ``build-dir`` given to pip
(``-C build-dir=...``) or in ``SKBUILD_BUILD_DIR`` wins over both.
"""

from __future__ import annotations

import os
from pathlib import Path

from scikit_build_core import build as _scikit_build
from scikit_build_core.build import *  # noqa: F401,F403 (every hook this file does not wrap)

KEPT = "build/{wheel_tag}"


def _can_keep(root: Path) -> bool:
    """build/ can be made or written, and so can every build folder already in it."""
    d = root
    while not d.exists():
        d = d.parent
    if not os.access(d, os.W_OK | os.X_OK):
        return False
    return not root.is_dir() or all(os.access(p, os.W_OK | os.X_OK) for p in root.iterdir() if p.is_dir())


def _settings(config_settings):
    settings = dict(config_settings or {})
    if "build-dir" not in settings and not os.environ.get("SKBUILD_BUILD_DIR") and _can_keep(Path("build")):
        settings["build-dir"] = KEPT
    return settings


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    return _scikit_build.build_wheel(wheel_directory, _settings(config_settings), metadata_directory)


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    return _scikit_build.build_editable(wheel_directory, _settings(config_settings), metadata_directory)
