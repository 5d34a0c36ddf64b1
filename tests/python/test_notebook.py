"""The notebook in examples/ runs from top to bottom (set-up, a run, the figures, a fit)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from _grainca_cli import HANG

REPO = Path(__file__).resolve().parents[2]
NOTEBOOK = REPO / "examples" / "getting_started.ipynb"


def test_the_getting_started_notebook_runs(tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    shutil.copy(NOTEBOOK, tmp_path / NOTEBOOK.name)   # it writes its files beside itself
    nb = nbformat.read(tmp_path / NOTEBOOK.name, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=HANG, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()   # raises CellExecutionError, with the cell and its traceback, if a cell fails
    outputs = [o for cell in nb.cells if cell.cell_type == "code" for o in cell.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    html = [o["data"]["text/html"] for o in outputs if o.output_type == "execute_result" and "text/html" in o["data"]]
    assert any("grainca.Simulation" in h for h in html) and any("grainca output" in h for h in html)
    assert sum("image/png" in o.get("data", {}) for o in outputs) >= 3   # the figures were drawn
    assert (tmp_path / "notebook.h5").is_file() and (tmp_path / "notebook.gif").is_file()
    assert (tmp_path / "measured.h5").is_file()   # the fit read a file of the executable
    assert (tmp_path / "notebook.gif").read_bytes()[:6] == b"GIF89a"
