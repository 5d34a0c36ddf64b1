"""Write aside, then switch, for the files the Python front ends write (figures, a
fitted scene, a fit's summary, a continuum's output): as the executable's
io/durable.hpp, a file is written under ``NAME.part``, flushed to disk, and only then
renamed to ``NAME``; on any failure (a full disk, an interrupt) the ``.part`` file is
removed. So ``NAME`` is either absent, the file it was, or whole.

A failure is an ``OSError`` that names the file (``cannot write NAME: No space left on
device``), which the front ends print as one line, exit code 1.
"""

from __future__ import annotations

import contextlib
import errno
import os
from typing import Callable, Iterator, List


def _remove(path: str) -> None:
    try:
        os.remove(path)
    except FileNotFoundError:
        pass


def write_error(e: OSError, path: str) -> OSError:
    """``e`` as one line naming ``path``, the errno kept (e.errno == ENOSPC on a full disk)."""
    what = e.strerror or str(e) or type(e).__name__
    return OSError(e.errno or errno.EIO, f"cannot write {path}: {what}")


@contextlib.contextmanager
def aside(path, keep_extension: bool = False) -> Iterator[str]:
    """``with aside(path) as tmp: write(tmp)``: ``tmp`` is renamed to ``path`` when the
    block ends, after an fsync; if the block (or the fsync) fails, ``tmp`` is removed
    and an OSError names ``path``. ``tmp`` is ``path + ".part"``, or with
    ``keep_extension`` ``NAME.part.EXT`` (for writers that choose a format by it)."""
    path = os.fspath(path)
    root, ext = os.path.splitext(path)
    tmp = f"{root}.part{ext}" if keep_extension else path + ".part"
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)   # a late write error (a full disk) is reported here, before the rename
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except OSError as e:
        _remove(tmp)
        raise write_error(e, path) from None
    except BaseException:
        _remove(tmp)
        raise


@contextlib.contextmanager
def asides(paths, keep_extension: bool = True) -> Iterator[List[str]]:
    """All or nothing: ``with asides([a, b]) as (ta, tb): ...`` writes every file aside;
    only when the block has written them all are they renamed into place (a rename does
    not fail for want of space). On any failure every temporary file is removed and the
    files at ``paths`` are left as they were; the OSError names the final path."""
    paths = [os.fspath(p) for p in paths]
    tmps = []
    for p in paths:
        root, ext = os.path.splitext(p)
        tmps.append(f"{root}.part{ext}" if keep_extension else p + ".part")
    try:
        yield tmps
        for t in tmps:
            fd = os.open(t, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        for t, p in zip(tmps, paths):
            os.replace(t, p)
    except OSError as e:
        for t in tmps:
            _remove(t)
        msg = e.strerror or str(e)
        for t, p in zip(tmps, paths):
            msg = msg.replace(t, p)
        raise OSError(e.errno or errno.EIO, msg) from None
    except BaseException:
        for t in tmps:
            _remove(t)
        raise


def write_bytes(path, data: bytes) -> str:
    """Writes ``data`` to ``path``, aside then renamed. Returns ``path``."""
    path = os.fspath(path)
    with aside(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
    return path


def write_text(path, text: str) -> str:
    """Writes ``text`` (UTF-8) to ``path``, aside then renamed. Returns ``path``."""
    return write_bytes(path, text.encode("utf-8"))


def write_with(path, write: Callable[[str], None]) -> str:
    """Calls ``write(tmp)`` to write the file, then renames it to ``path``. Returns ``path``."""
    path = os.fspath(path)
    with aside(path) as tmp:
        write(tmp)
    return path


def save_figure(fig, path, **savefig_kwargs) -> str:
    """``fig.savefig(path)`` aside then renamed (the format from ``path``'s extension;
    without one, matplotlib's default format, whose extension is added, as savefig
    does); the figure is closed whatever happens. Returns the path written."""
    import matplotlib
    import matplotlib.pyplot as plt

    path = os.fspath(path)
    fmt = os.path.splitext(path)[1].lstrip(".").lower()
    if not fmt:
        fmt = matplotlib.rcParams["savefig.format"]
        path = f"{path}.{fmt}"
    try:
        with aside(path) as tmp:
            fig.savefig(tmp, format=fmt, **savefig_kwargs)
    finally:
        plt.close(fig)
    return path
