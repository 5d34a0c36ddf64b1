"""Every ```python block of README.md and docs/*.md runs as written, so a snippet that
breaks fails here and not in a newcomer's hands.

Each block is saved as a script and run with this Python in a fresh directory that
has what a reader of the page has: the repository's scenes/ (linked), an empty out/
(the README's first command makes it), and, for the blocks that read `OUT.h5`, the
file docs/output.md says it is: `grainca run scenes/quick.toml -o OUT.h5`. A block is
a whole script, run in a new process: no `if __name__ == "__main__":` guard is added
and none is needed unless the block says so itself.

Markers, written in the block as a comment:
- a block that mentions `python -m mpi4py.futures` is run that way, under
  `mpirun -n 3` (one client rank and two workers), as its own comment tells the reader;
- `# not run by the tests: REASON` leaves a block out, with its reason shown by
  pytest (none of the pages needs it today; it is for a block that needs what a test
  machine cannot have, such as a cluster).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from _grainca_cli import HANG, ENV, run

REPO = Path(__file__).resolve().parents[2]
PAGES = [REPO / "README.md"] + sorted((REPO / "docs").glob("*.md"))
FENCE = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)
SKIP = re.compile(r"#\s*not run by the tests:\s*(.+)")


def _blocks():
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for m in FENCE.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            yield pytest.param(m.group(1), id=f"{page.relative_to(REPO)}:{line}")


BLOCKS = list(_blocks())


def test_the_pages_have_python_blocks():
    # So that a change of the fence pattern cannot leave this file testing nothing.
    ids = [b.id for b in BLOCKS]
    assert any(i.startswith("README.md:") for i in ids) and any(i.startswith("docs/output.md:") for i in ids)
    assert len(BLOCKS) >= 8, ids


@pytest.fixture(scope="module")
def out_h5(tmp_path_factory):
    d = tmp_path_factory.mktemp("docs-out")
    r = run("run", REPO / "scenes" / "quick.toml", "-o", d / "OUT.h5", "--threads", 1)
    assert r.returncode == 0, r.stderr
    return d / "OUT.h5"


@pytest.mark.parametrize("code", BLOCKS)
def test_block_runs_as_written(code, tmp_path, out_h5):
    skip = SKIP.search(code)
    if skip:
        pytest.skip(f"marked in the page: {skip.group(1)}")
    (tmp_path / "scenes").symlink_to(REPO / "scenes")
    (tmp_path / "out").mkdir()
    if "OUT.h5" in code:
        shutil.copy(out_h5, tmp_path / "OUT.h5")
    script = tmp_path / "block.py"
    script.write_text(code)
    env = dict(ENV, MPLBACKEND="Agg")
    cmd = [sys.executable, str(script)]
    if "python -m mpi4py.futures" in code:
        pytest.importorskip("mpi4py")
        if not shutil.which("mpirun"):
            pytest.fail("mpirun is missing (tools/setup.sh installs OpenMPI)")
        env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMPI_MCA_btl="self,vader")
        cmd = ["mpirun", "-n", "3", "--oversubscribe", sys.executable, "-m", "mpi4py.futures", str(script)]
    r = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=HANG, env=env,
                       stdin=subprocess.DEVNULL)
    assert r.returncode == 0, f"the block failed:\n{code}\n--- stderr:\n{r.stderr[-4000:]}"
    # A sweep block must leave complete members only: no half-run directories, no errors.
    for d in [tmp_path / "out" / "example"]:
        if d.is_dir():
            left = sorted(p.name for p in d.iterdir() if p.name.endswith((".run", ".tmp", ".error")))
            assert left == [], left


def test_the_schema_block_of_scenes_md_is_a_valid_scene():
    import grainca

    try:
        import tomllib
    except ImportError:  # Python < 3.11
        import tomli as tomllib
    text = (REPO / "docs" / "scenes.md").read_text(encoding="utf-8")
    blocks = re.findall(r"^```toml[ \t]*\n(.*?)^```", text, re.S | re.M)
    assert blocks
    for block in blocks:
        grainca.validate_scene(tomllib.loads(block))   # ValueError, naming the key, if not


def test_the_architecture_map_names_every_source_file():
    # ARCHITECTURE.md's map is the newcomer's index: a source file, tool, benchmark or
    # page it does not name is one they cannot find. Figure modules are named as figNN.py.
    text = (REPO / "ARCHITECTURE.md").read_text(encoding="utf-8")
    roots = ["cpp/include", "cpp/app", "cpp/python", "python/grainca", "tools", "benchmarks", "docs"]
    missing = []
    for root in roots:
        for p in sorted((REPO / root).rglob("*")):
            if p.suffix not in (".hpp", ".cpp", ".py", ".sh", ".md") or p.name in ("__init__.py", "__main__.py"):
                continue
            if "paper" in p.relative_to(REPO).parts[:2] or any(part.startswith((".", "build")) for part in p.parts):
                continue   # docs/paper/: the reproduction's output
            name = "figNN.py" if re.fullmatch(r"fig\d\d\.py", p.name) else p.name
            if name not in text:
                missing.append(str(p.relative_to(REPO)))
    assert not missing, f"ARCHITECTURE.md's map does not name {missing}"
