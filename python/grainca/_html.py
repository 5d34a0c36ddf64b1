"""The HTML summary tables that notebooks show for a Simulation and an opened file."""

from __future__ import annotations

import html
from typing import Sequence, Tuple


def table(title: str, rows: Sequence[Tuple]) -> str:
    """A two-column table; a row (key, value) is escaped, (key, value, True) is
    taken as HTML already."""
    body = "".join(
        f"<tr><th style='text-align:left'>{html.escape(r[0])}</th>"
        f"<td style='text-align:left'>{r[1] if len(r) > 2 and r[2] else html.escape(str(r[1]))}</td></tr>"
        for r in rows)
    return f"<table><caption style='text-align:left'><b>{html.escape(title)}</b></caption>{body}</table>"
