"""Scene files (schema v1, see docs/scenes.md).

Validation is done once, in C++ (``cpp/include/grainca/scene.hpp``), for the
executable and for Python alike: these functions only hand it the data.
"""

from __future__ import annotations

import os
from typing import Any, Mapping, Union

import numpy as np

from . import _core

SceneLike = Union[str, "os.PathLike[str]", Mapping[str, Any]]


# As the C++ parser's scene_max_depth (scene.hpp), which checks again.
_MAX_DEPTH = 32


def _plain(obj: Any, key: str = "scene", depth: int = 0) -> Any:
    """Turn numpy scalars and arrays into the Python types a TOML table holds."""
    if depth > _MAX_DEPTH:
        raise ValueError(f"{key}: lists and dicts nested more than {_MAX_DEPTH} deep; a scene needs two")
    if isinstance(obj, Mapping):
        for k in obj:
            _text(k, f"{key}.{k!r}" if key != "scene" else repr(k), "a key")
        return {k: _plain(v, f"{key}.{k}" if key != "scene" else str(k), depth + 1) for k, v in obj.items()}
    if isinstance(obj, str):
        return _text(obj, key, "its value")
    if isinstance(obj, np.ndarray):
        if obj.ndim > _MAX_DEPTH:
            raise ValueError(f"{key}: an array of {obj.ndim} dimensions; a scene needs at most one")
        return obj.tolist()
    if isinstance(obj, (list, tuple)):
        return [_plain(v, key, depth + 1) for v in obj]
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    return obj


def _text(obj: Any, key: str, what: str) -> Any:
    """A string the C++ parser can take: UTF-8 text (a lone surrogate, as from
    os.fsdecode of a bad file name, is not)."""
    if isinstance(obj, str):
        try:
            obj.encode("utf-8")
        except UnicodeEncodeError as e:
            raise ValueError(f"{key}: {what} is not UTF-8 text (character {e.start} is "
                             f"{obj[e.start]!r}, a lone surrogate)") from None
    return obj


def load_scene(path: Union[str, "os.PathLike[str]"]) -> dict:
    """Read and validate a TOML scene file.

    Returns the scene as a dict in canonical form: every default filled in.
    Raises ``ValueError`` naming the offending key (and ``FileNotFoundError``
    if there is no such file).
    """
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"scene file {path} does not exist")
    # Anything else (a directory, a FIFO, /dev/zero, a file too large) the C++ reader refuses.
    return _core.parse_scene_file(path)


def validate_scene(scene: SceneLike) -> dict:
    """Validate a scene given as a path or a dict; return its canonical dict."""
    if isinstance(scene, (str, os.PathLike)):
        return load_scene(scene)
    if not isinstance(scene, Mapping):
        raise TypeError(f"a scene is a path or a dict, not {type(scene).__name__}")
    # Checked as its text is (the checks of a new scene: time.end and the snapshots at
    # whole steps, which a stored scene of an older grainca may not meet).
    return _core.parse_scene(_core.scene_text(_plain(scene)))


def rules_on(scene: SceneLike) -> dict:
    """Which rules a scene switches on: ``{table: bool}`` in the order a step applies them.

    The engine's own answer (each rule's ``on()`` in cpp/include/grainca/, the test by
    which a Simulation builds it), so no front end writes the conditions again: a rule
    is off when it cannot change anything, as at a zero rate, or for segregation and
    mixing on a lattice of one row (``nz = 1``). ``scene``: a path or a dict, validated.
    """
    if isinstance(scene, (str, os.PathLike)):
        scene = load_scene(scene)
    if not isinstance(scene, Mapping):
        raise TypeError(f"a scene is a path or a dict, not {type(scene).__name__}")
    return _core.rules_on(_plain(scene))
