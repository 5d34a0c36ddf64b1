"""Where a generated artefact came from: the one helper every generator calls.

Every file the documentation quotes that a program made (docs/README.md lists them:
the paper's report and figures, the accuracy study and ``grainca/data/accuracy.json``,
the continuum comparison, the fitting recovery, the benchmarks) records who made it:

- ``grainca``: the version (``grainca.__version__``), raised whenever the bits of a
  seeded run change (ARCHITECTURE.md), so an artefact of another version is stale;
- ``commit``: the git commit of the engine build that made it, as the build recorded
  it (``grainca._core.build_commit``, cmake/build_commit.cmake): a hash, ``-dirty``
  when the engine had uncommitted changes, ``unknown`` when not built from git;
- ``date``: when (UTC, ISO 8601);
- ``cpu``: the processor and how many CPUs this process could use;
- ``command``: the command that regenerates it, run from the repository's root.

A JSON artefact holds it as its top-level ``"provenance"`` object, a Markdown one as one
line (:func:`markdown_line`) at its top or at the top of each generated section of a
hand-written page (:func:`replace_section`), and a PNG as a text chunk (:func:`stamp_png`)
beside the name of the JSON holding its data. :func:`read` finds every record in a
file and :func:`problems` says what is wrong with one (tests/python/test_provenance.py).
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import re
import shlex
import sys
import struct
import zlib
from typing import Any, Dict, List, Optional, Sequence

from . import _durable

__all__ = ["FIELDS", "record", "executable_build", "command", "cpu", "engine_commit", "problems", "same_engine",
           "earlier_results", "markdown_line", "from_markdown", "section", "replace_section", "stamp_png", "from_png",
           "write_json", "read", "jsonable"]

#: The fields of a record, in the order they are written.
FIELDS = ("grainca", "commit", "date", "cpu", "command")
#: The PNG text chunk's keyword (PNG keywords: 1-79 Latin-1 characters).
PNG_KEY = "grainca provenance"
UNKNOWN = "unknown"
DIRTY = "-dirty"


def engine_commit() -> str:
    """The commit the installed engine was built from (``grainca._core.build_commit``)."""
    from . import _core

    return _core.build_commit


def cpu() -> str:
    """The processor's name and the CPUs this process may use: "AMD EPYC 7B13, 2 CPUs"."""
    name = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    name = " ".join(line.split(":", 1)[1].split())
                    break
    except OSError:
        pass
    name = name or platform.processor() or platform.machine() or UNKNOWN
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        n = os.cpu_count() or 1
    return f"{name}, {n} CPU{'s' if n != 1 else ''}"


def command(program: str, argv: Optional[Sequence[str]] = None) -> str:
    """The command line that regenerates an artefact: ``program`` (as run from the
    repository's root, "python tools/accuracy.py") and its arguments, quoted for a shell."""
    args = list(sys.argv[1:] if argv is None else argv)
    return " ".join([program] + [shlex.quote(str(a)) for a in args])


def executable_build(path: str) -> Dict[str, str]:
    """The version and commit a grainca executable says it is (``path --version``): for
    artefacts another build made (an MPI build, benchmarks/mpi_scaling.py)."""
    import subprocess

    try:
        out = subprocess.run([path, "--version"], capture_output=True, text=True, timeout=120, check=True).stdout
    except (OSError, subprocess.SubprocessError) as e:
        raise OSError(f"{path}: cannot ask its version ({e})") from None
    first = re.match(r"grainca (\S+) ", out)
    commit = re.search(r"^commit: +(\S+)$", out, re.M)
    return {"grainca": first.group(1) if first else UNKNOWN, "commit": commit.group(1) if commit else UNKNOWN}


def record(cmd: str, executable: Optional[str] = None) -> Dict[str, str]:
    """The provenance of an artefact made now by this process with the installed engine,
    or with the grainca ``executable`` given (its own version and commit)."""
    from . import __version__

    if not cmd or not cmd.strip():
        raise ValueError("provenance: the command that regenerates the artefact is needed")
    build = executable_build(executable) if executable else {"grainca": __version__, "commit": engine_commit()}
    date = datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0)
    return {**build, "date": date.strftime("%Y-%m-%dT%H:%M:%SZ"), "cpu": cpu(), "command": " ".join(cmd.split())}


def problems(rec: Any, version: Optional[str] = None) -> List[str]:
    """What makes ``rec`` no provenance of the current engine: a missing or empty field,
    another version than ``version`` (default ``grainca.__version__``), no commit. Empty
    when it is one."""
    if version is None:
        from . import __version__ as version
    if not isinstance(rec, dict):
        return [f"no provenance record (got {type(rec).__name__})"]
    out = [f"no {k!r}" for k in FIELDS if not isinstance(rec.get(k), str) or not rec[k].strip()]
    if isinstance(rec.get("grainca"), str) and rec["grainca"] != version:
        out.append(f"made by grainca {rec['grainca']}, this is {version}: regenerate it (`{rec.get('command')}`)")
    if rec.get("commit") == UNKNOWN:
        out.append("commit unknown: made by an engine not built from a git checkout")
    elif isinstance(rec.get("commit"), str) and rec["commit"].endswith(DIRTY):
        out.append(f"made by an engine with uncommitted changes ({rec['commit']}): no commit holds it")
    return out


def same_engine(rec: Any) -> bool:
    """Whether ``rec`` was made by the installed engine (same version and commit, a
    committed one: two dirty builds of one commit need not be the same engine): what a
    generator that keeps earlier results (resumable studies) may reuse."""
    return isinstance(rec, dict) and not problems(rec) and rec.get("commit") == engine_commit()


def earlier_results(path: str, what: str, whole: str, discard: bool = False) -> Dict[str, Any]:
    """The JSON results at ``path`` a generator keeps between runs (a resumed study, a
    partial rerun ``what`` merged into them): {} when there are none; the results when the
    installed engine made them (:func:`same_engine`); otherwise, one file holding one
    engine's numbers, {} with ``discard`` (the study starts afresh) or a ValueError naming
    the file, the engine that made it and ``whole``, the command that remakes all of it."""
    if not os.path.exists(path):
        return {}
    with open(path, encoding="utf-8") as f:
        data = json.load(f)
    if same_engine(data.get("provenance")):
        return data
    old = data.get("provenance") or {}
    if discard:
        return {}
    raise ValueError(f"{path} was made by grainca {old.get('grainca', 'of an earlier version')} (commit "
                     f"{old.get('commit', 'not recorded')}), not by the installed engine ({engine_commit()}): "
                     f"{what} would mix two engines' numbers in one file; run `{whole}`")


# -- Markdown ------------------------------------------------------------------------

_MD = re.compile(r"^Generated by grainca (?P<grainca>\S+) \(commit (?P<commit>[^)\s]*)\) at (?P<date>\S+) "
                 r"on (?P<cpu>.*?); regenerate with `(?P<command>[^`]*)`\.?\s*$", re.M)


def markdown_line(rec: Dict[str, str]) -> str:
    """One Markdown line holding ``rec`` (read back by :func:`from_markdown`)."""
    if any(not rec.get(k) for k in FIELDS) or "`" in rec["command"] or "\n" in "".join(rec[k] for k in FIELDS):
        raise ValueError(f"provenance: cannot write {rec!r} as one Markdown line")
    return (f"Generated by grainca {rec['grainca']} (commit {rec['commit']}) at {rec['date']} on {rec['cpu']}; "
            f"regenerate with `{rec['command']}`.")


def from_markdown(text: str) -> List[Dict[str, str]]:
    """Every provenance line of a Markdown text, in order."""
    return [{k: m.group(k) for k in FIELDS} for m in _MD.finditer(text)]


def _markers(key: str):
    return f"<!-- BEGIN GENERATED by {key} -->", "<!-- END GENERATED -->"


def section(text: str, key: str) -> Optional[str]:
    """The generated section ``key`` of a page's text, or None when it has none."""
    begin, end = _markers(key)
    _, sep, rest = text.partition(begin)
    if not sep or end not in rest:
        return None
    return rest.partition(end)[0]


def replace_section(path: str, key: str, body: str, rec: Dict[str, str]) -> str:
    """Rewrites the generated section ``key`` of the hand-written page ``path`` (from
    ``<!-- BEGIN GENERATED by KEY -->`` to the next ``<!-- END GENERATED -->``) with its
    provenance line and ``body``; the rest of the page is kept. A page without the
    section is an error naming it (a section lost to an edit must not go unnoticed)."""
    begin, end = _markers(key)
    with open(path, encoding="utf-8") as f:
        text = f.read()
    head, sep, rest = text.partition(begin)
    if not sep or end not in rest:
        raise ValueError(f"{path}: no generated section {begin} ... {end} to rewrite")
    _, _, tail = rest.partition(end)
    return _durable.write_text(path, f"{head}{begin}\n{markdown_line(rec)}\n\n{body.strip()}\n{end}{tail}")


# -- PNG -----------------------------------------------------------------------------

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _chunks(data: bytes, path: str):
    if not data.startswith(_PNG_SIGNATURE):
        raise ValueError(f"{path}: not a PNG file")
    pos = len(_PNG_SIGNATURE)
    while pos + 8 <= len(data):
        length, kind = struct.unpack(">I4s", data[pos:pos + 8])
        end = pos + 12 + length
        if end > len(data):
            raise ValueError(f"{path}: truncated PNG chunk {kind!r}")
        yield pos, end, kind, data[pos + 8:pos + 8 + length]
        pos = end


def _text_chunk(key: str, text: str) -> bytes:
    body = key.encode("latin-1") + b"\0" + text.encode("latin-1")
    return struct.pack(">I", len(body)) + b"tEXt" + body + struct.pack(">I", zlib.crc32(b"tEXt" + body))


def stamp_png(path: str, rec: Dict[str, str], data: Optional[str] = None) -> str:
    """Writes ``rec`` (and ``data``: the path, from the repository's root, of the JSON that
    holds the figure's numbers) into the PNG ``path`` as a tEXt chunk before its end,
    replacing an earlier one; aside, then renamed. Any figure writer's PNG can be stamped,
    so the figures' own code needs no provenance argument."""
    with open(path, "rb") as f:
        old = f.read()
    payload = dict(rec)
    if data:
        payload["data"] = data
    # JSON's \\u escapes keep the chunk Latin-1, whatever the CPU's name holds.
    chunk = _text_chunk(PNG_KEY, json.dumps(payload, ensure_ascii=True))
    out, placed = [old[:len(_PNG_SIGNATURE)]], False
    for start, end, kind, body in _chunks(old, path):
        if kind == b"tEXt" and body.split(b"\0", 1)[0] == PNG_KEY.encode("latin-1"):
            continue
        if kind == b"IEND":
            out.append(chunk)
            placed = True
        out.append(old[start:end])
    if not placed:
        raise ValueError(f"{path}: PNG without an IEND chunk")
    return _durable.write_bytes(path, b"".join(out))


def from_png(path: str) -> Optional[Dict[str, str]]:
    """The record :func:`stamp_png` wrote into ``path``, or None."""
    with open(path, "rb") as f:
        data = f.read()
    for _, _, kind, body in _chunks(data, path):
        if kind == b"tEXt":
            key, _, text = body.partition(b"\0")
            if key == PNG_KEY.encode("latin-1"):
                return json.loads(text.decode("latin-1"))
    return None


# -- JSON ----------------------------------------------------------------------------

def jsonable(obj: Any) -> Any:
    """``obj`` with dataclasses, NumPy arrays and scalars, tuples and paths made JSON types."""
    import dataclasses

    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        # vars: the fields and what was set on the instance since (a result's seed)
        return {"type": type(obj).__name__, **{k: jsonable(v) for k, v in vars(obj).items()}}
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if hasattr(obj, "tolist"):          # NumPy arrays and scalars
        return jsonable(obj.tolist())
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj


def write_json(path: str, data: Dict[str, Any], rec: Dict[str, str], indent: Optional[int] = 1) -> str:
    """Writes ``data`` to ``path`` with ``rec`` as its first, top-level "provenance" object
    (replacing one ``data`` had); aside, then renamed."""
    body = {"provenance": rec, **{k: v for k, v in data.items() if k != "provenance"}}
    return _durable.write_text(path, json.dumps(jsonable(body), indent=indent) + "\n")


# -- any artefact ----------------------------------------------------------------------

def read(path: str, key: Optional[str] = None) -> List[Dict[str, str]]:
    """Every provenance record of the artefact ``path`` (.json, .md or .png): a JSON's
    top-level "provenance", every provenance line of a Markdown file (of its generated
    section ``key`` only, if given: a ValueError naming the file when it has none), a
    PNG's chunk. Empty when it has none."""
    ext = os.path.splitext(path)[1].lower()
    if key is not None:
        if ext != ".md":
            raise ValueError(f"{path}: only a Markdown page has generated sections")
        with open(path, encoding="utf-8") as f:
            text = section(f.read(), key)
        if text is None:
            raise ValueError(f"{path}: no generated section {_markers(key)[0]}")
        return from_markdown(text)
    if ext == ".json":
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
        rec = data.get("provenance") if isinstance(data, dict) else None
        return [rec] if rec is not None else []
    if ext == ".md":
        with open(path, encoding="utf-8") as f:
            return from_markdown(f.read())
    if ext == ".png":
        rec = from_png(path)
        return [rec] if rec is not None else []
    raise ValueError(f"{path}: no provenance reader for {ext or 'files without an extension'}")
