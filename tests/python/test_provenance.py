"""Provenance: every artefact the documentation quotes is this engine's, and says so.

tools/regenerate.py's ARTEFACTS is the one list of generated files and generated sections
of pages; each must record (grainca.provenance) the version of the installed grainca, a
commit and the command that regenerates it. The version is raised whenever the bits of a
seeded run change (ARCHITECTURE.md), so these tests fail from that commit until every
artefact has been regenerated (`python tools/regenerate.py`) and committed: that is their
purpose, and they are never skipped for it.

Then the helper itself: the fields of a record, its three forms (JSON, a Markdown line, a
PNG text chunk) read back, and the build's commit (cmake/build_commit.cmake) against git
in checkouts made here.
"""

import importlib.util
import json
import os
import shutil
import struct
import subprocess
import sys
import zlib

import pytest

import grainca
from grainca import provenance

from conftest import REPO


def _regenerate():
    spec = importlib.util.spec_from_file_location("regenerate", os.path.join(REPO, "tools", "regenerate.py"))
    module = importlib.util.module_from_spec(spec)
    sys.modules["regenerate"] = module    # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


REGENERATE = _regenerate()


# -- the artefacts ---------------------------------------------------------------------

@pytest.mark.parametrize("gen", REGENERATE.ARTEFACTS, ids=lambda g: g.name)
def test_every_artefact_is_this_versions_with_its_commit_and_command(gen):
    bad = [p for out in gen.outputs for p in REGENERATE.output_problems(out)]
    assert not bad, f"{gen.name}: regenerate with `python tools/regenerate.py --only {gen.name}`:\n" + "\n".join(bad)


def test_the_artefacts_page_lists_every_generator_and_output():
    # docs/README.md describes what ARTEFACTS lists: the same commands and files.
    with open(os.path.join(REPO, "docs", "README.md"), encoding="utf-8") as f:
        page = f.read()
    for gen in REGENERATE.ARTEFACTS:
        assert f"`{gen.shell()}`" in page, gen.shell()
        for out in gen.outputs:
            assert out.path in page, out.path


def test_a_stale_artefact_is_named_with_its_command(tmp_path):
    # The check the test above makes can fail: another version, no commit, no command.
    # (A committed engine's record, whatever build runs the tests: a dirty one, mid-change.)
    rec = dict(provenance.record("python tools/x.py"), commit="0" * 40)
    old = dict(rec, grainca="0.0.1")
    path = provenance.write_json(str(tmp_path / "a.json"), {"x": 1}, old)
    found = REGENERATE.output_problems(REGENERATE.Output(os.path.relpath(path, REGENERATE.ROOT)))
    assert any(f"made by grainca 0.0.1, this is {grainca.__version__}: regenerate it (`python tools/x.py`)" in p
               for p in found), found
    assert provenance.problems(dict(rec, commit="unknown")) == [
        "commit unknown: made by an engine not built from a git checkout"]
    assert provenance.problems(dict(rec, commit="0" * 40 + "-dirty")) == [
        f"made by an engine with uncommitted changes ({'0' * 40}-dirty): no commit holds it"]
    assert provenance.problems({k: v for k, v in rec.items() if k != "command"}) == ["no 'command'"]
    (tmp_path / "none.json").write_text('{"x": 1}')
    assert REGENERATE.output_problems(REGENERATE.Output(os.path.relpath(tmp_path / "none.json", REGENERATE.ROOT))) \
        == [f"{os.path.relpath(tmp_path / 'none.json', REGENERATE.ROOT)}: records no provenance"]


def test_a_figures_data_is_required_only_where_it_is_an_artefact(tmp_path, monkeypatch):
    # A clone holds the tracked artefacts and not a run's other outputs: the paper's
    # fig*.json are ignored by git, so a PNG naming one passes where it is absent (the CI
    # run of 8299b7a failed here), while a PNG whose data is an artefact (accuracy.json for
    # the accuracy charts) fails when that file is missing, and either fails when the data
    # present is from another run.
    rec = dict(provenance.record("python tools/x.py"), commit="0" * 40)
    monkeypatch.setattr(REGENERATE, "ROOT", str(tmp_path))
    monkeypatch.setattr(REGENERATE, "ARTEFACTS", (REGENERATE.Generator(
        "x", ("tools/x.py",), (REGENERATE.Output("tracked.json"), REGENERATE.Output("*.png")), "x"),))
    for name, data in (("run.png", "run.json"), ("chart.png", "tracked.json")):
        (tmp_path / name).write_bytes(_tiny_png())
        provenance.stamp_png(str(tmp_path / name), rec, data=data)
    assert REGENERATE.output_problems(REGENERATE.Output("run.png")) == []
    assert REGENERATE.output_problems(REGENERATE.Output("chart.png")) == ["chart.png: its data tracked.json is missing"]
    provenance.write_json(str(tmp_path / "run.json"), {"x": 1}, dict(rec, command="python tools/y.py"))
    assert REGENERATE.output_problems(REGENERATE.Output("run.png")) == ["run.png: its data run.json is from another run"]
    provenance.write_json(str(tmp_path / "tracked.json"), {"x": 1}, rec)
    assert REGENERATE.output_problems(REGENERATE.Output("chart.png")) == []
    assert REGENERATE.is_artefact(str(tmp_path / "tracked.json")) and not REGENERATE.is_artefact(str(tmp_path / "run.json"))


# -- the helper ------------------------------------------------------------------------

def test_a_record_has_every_field_from_this_build():
    rec = provenance.record("python tools/accuracy.py --all")
    assert list(rec) == list(provenance.FIELDS)
    assert all(isinstance(v, str) and v.strip() for v in rec.values()), rec
    assert rec["grainca"] == grainca.__version__
    assert rec["commit"] == grainca._core.build_commit == provenance.engine_commit()
    assert rec["command"] == "python tools/accuracy.py --all"
    assert rec["date"].endswith("Z") and rec["date"][:4].isdigit()
    assert rec["cpu"].endswith(("CPU", "CPUs"))
    assert provenance.problems(dict(rec, commit="0" * 40)) == []
    with pytest.raises(ValueError, match="command"):
        provenance.record("  ")


def test_the_command_is_quoted_for_a_shell():
    assert provenance.command("python tools/x.py", ["--only", "a b", "c"]) == "python tools/x.py --only 'a b' c"


def test_the_three_forms_read_back(tmp_path):
    rec = provenance.record("python -m grainca.reproduce -o docs/paper")
    # JSON: the first key, replacing an older one
    path = provenance.write_json(str(tmp_path / "r.json"), {"provenance": {"old": 1}, "a": [1, 2]}, rec)
    with open(path) as f:
        data = json.load(f)
    assert list(data) == ["provenance", "a"] and data["provenance"] == rec
    assert provenance.read(path) == [rec]
    # Markdown: one line, anywhere in a page
    line = provenance.markdown_line(rec)
    assert "\n" not in line and provenance.from_markdown(f"# title\n\n{line}\n\ntext\n") == [rec]
    # a generated section of a hand-written page: rewritten, the rest kept
    page = tmp_path / "page.md"
    page.write_text("# page\n\nbefore\n<!-- BEGIN GENERATED by t.py -->\nold\n<!-- END GENERATED -->\nafter\n")
    provenance.replace_section(str(page), "t.py", "| a |\n|---|\n| 1 |", rec)
    text = page.read_text()
    assert text.startswith("# page\n\nbefore\n") and text.endswith("<!-- END GENERATED -->\nafter\n")
    assert "old" not in text and "| 1 |" in text
    assert provenance.read(str(page), "t.py") == [rec]
    with pytest.raises(ValueError, match=r"page\.md: no generated section <!-- BEGIN GENERATED by u\.py -->"):
        provenance.replace_section(str(page), "u.py", "x", rec)
    # PNG: a text chunk before IEND, replaced when stamped again, the image untouched
    png = tmp_path / "f.png"
    png.write_bytes(_tiny_png())
    provenance.stamp_png(str(png), dict(rec, cpu="Ünïcode CPU"), data="f.json")
    provenance.stamp_png(str(png), rec, data="f.json")
    assert provenance.read(str(png)) == [dict(rec, data="f.json")]
    raw = png.read_bytes()
    assert raw.count(b"grainca provenance") == 1 and raw.endswith(_chunk(b"IEND", b""))
    from PIL import Image   # matplotlib's own dependency: the stamped file is still a PNG

    with Image.open(png) as im:
        assert im.size == (1, 1) and json.loads(im.text["grainca provenance"])["command"] == rec["command"]
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match=r"bad\.png: not a PNG file"):
        provenance.read(str(tmp_path / "bad.png"))


def test_results_of_another_engine_are_not_reused():
    rec = provenance.record("python tools/x.py")
    assert provenance.same_engine(rec) == (rec["commit"] != "unknown" and not rec["commit"].endswith("-dirty"))
    assert not provenance.same_engine(dict(rec, commit="0" * 40))
    assert not provenance.same_engine(dict(rec, grainca="0.0.1"))
    assert not provenance.same_engine(None)


def _chunk(kind, body):
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def _tiny_png():
    """A 1 x 1 grey PNG."""
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", struct.pack(">IIBBBBB", 1, 1, 8, 0, 0, 0, 0))
            + _chunk(b"IDAT", zlib.compress(b"\x00\x80")) + _chunk(b"IEND", b""))


# -- the build's commit ------------------------------------------------------------------

GIT = shutil.which("git")
CMAKE = shutil.which("cmake")
needs_tools = pytest.mark.skipif(not (GIT and CMAKE), reason="needs git and cmake on PATH")


def _commit_of(source, tmp_path):
    header = tmp_path / "generated.hpp"
    r = subprocess.run([CMAKE, f"-DSOURCE_DIR={source}", f"-DOUTPUT={header}", "-P",
                        os.path.join(REPO, "cmake", "build_commit.cmake")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    text = header.read_text()
    return text.split('#define GRAINCA_BUILD_COMMIT "', 1)[1].split('"', 1)[0]


def _git(repo, *args):
    env = dict(os.environ, GIT_AUTHOR_NAME="t", GIT_AUTHOR_EMAIL="t@t", GIT_COMMITTER_NAME="t",
               GIT_COMMITTER_EMAIL="t@t", GIT_CONFIG_NOSYSTEM="1", HOME=str(repo.parent))
    return subprocess.run([GIT, "-C", str(repo), *args], capture_output=True, text=True, check=True, timeout=60,
                          env=env).stdout.strip()


@needs_tools
def test_the_build_reads_its_commit_from_a_git_checkout(tmp_path):
    repo = tmp_path / "src"
    (repo / "cpp").mkdir(parents=True)
    (repo / "docs").mkdir()
    (repo / "cpp" / "engine.hpp").write_text("// one\n")
    (repo / "docs" / "page.md").write_text("one\n")
    _git(repo, "init", "-q")
    _git(repo, "add", ".")
    _git(repo, "commit", "-qm", "first")
    head = _git(repo, "rev-parse", "HEAD")
    assert _commit_of(repo, tmp_path) == head
    # a changed page is not the engine; a changed engine file is
    (repo / "docs" / "page.md").write_text("two\n")
    assert _commit_of(repo, tmp_path) == head
    (repo / "cpp" / "engine.hpp").write_text("// two\n")
    assert _commit_of(repo, tmp_path) == head + "-dirty"
    _git(repo, "commit", "-qam", "second")
    assert _commit_of(repo, tmp_path) == _git(repo, "rev-parse", "HEAD") != head
    # not a checkout, or a folder inside someone else's checkout (an unpacked sdist): unknown
    plain = tmp_path / "plain"
    plain.mkdir()
    assert _commit_of(plain, tmp_path) == "unknown"
    assert _commit_of(repo / "cpp", tmp_path) == "unknown"


@needs_tools
def test_the_installed_build_names_a_commit_of_this_repository():
    commit = grainca._core.build_commit
    inside = subprocess.run([GIT, "-C", REPO, "rev-parse", "--show-toplevel"], capture_output=True, text=True)
    if inside.returncode != 0 or commit == "unknown":
        pytest.skip("the tests run from a checkout git does not know, or an engine built outside git")
    assert subprocess.run([GIT, "-C", REPO, "cat-file", "-e", commit.removesuffix("-dirty") + "^{commit}"],
                          capture_output=True).returncode == 0, commit
