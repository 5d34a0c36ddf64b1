"""The paper reproduction: figure files, their modules, and the --quick run.

The --quick run is the CI check of the whole chain (scenes -> runs -> figures ->
report): it must write one PNG per figure file and a report whose every row has a
measured value. It takes a few minutes on two cores.
"""

import os
import re

import numpy as np
import pytest

import grainca

from conftest import REPO

reproduce = pytest.importorskip("grainca.reproduce")
from grainca.reproduce.figfile import figure_files, load_figure  # noqa: E402

SCENES = os.path.join(REPO, "scenes", "paper")


@pytest.mark.parametrize("quick", [False, True])
def test_every_figure_file_loads_and_validates(quick):
    files = figure_files(SCENES)
    assert len(files) >= 11
    for path in files:
        fig = load_figure(path, quick=quick)
        assert len(fig.seeds) >= 3, f"{fig.figure}: the report needs >= 3 seeds"
        assert fig.members
        for runs in fig.members:
            assert [m.scene["lattice"]["seed"] for m in runs] == fig.seeds


def test_a_bad_override_names_the_file_and_the_key(tmp_path):
    with open(os.path.join(SCENES, "fig08_averaging.toml")) as f:
        text = f.read()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('"lattice.nx" = 10\n', '"lattice.nx" = -10\n', 1))
    with pytest.raises(ValueError, match=r"bad\.toml member 'N_x = 10'.*lattice\.nx"):
        load_figure(str(bad))


def test_a_figure_is_tied_to_its_module_when_its_file_loads(tmp_path):
    # Its plot, rows and explanation are found (and checked) before anything runs, not
    # looked up by name once every run has finished.
    with open(os.path.join(SCENES, "fig08_averaging.toml")) as f:
        text = f.read()
    fig = load_figure(os.path.join(SCENES, "fig08_averaging.toml"))
    assert fig.code.key == "fig08" and fig.code.kind == "column" and fig.code.explanation
    unknown = tmp_path / "fig99.toml"
    unknown.write_text(text.replace('figure = "fig08_averaging"', 'figure = "fig99_new"', 1))
    with pytest.raises(ValueError, match=r"fig99\.toml: figure 'fig99_new' has no module .*paper/fig99\.py"):
        load_figure(str(unknown))
    wrong = tmp_path / "wrong.toml"
    wrong.write_text(text.replace('kind = "column"', 'kind = "boxcount"', 1))
    with pytest.raises(ValueError, match=r"wrong\.toml: kind = 'boxcount', but figure fig08's plot and rows read"):
        load_figure(str(wrong))


def test_quick_reproduction_fills_every_report_row(tmp_path):
    out = tmp_path / "paper"
    assert reproduce.main(["--quick", "--scenes", SCENES, "-o", str(out), "-j", "2"]) == 0
    names = [load_figure(f).figure for f in figure_files(SCENES)]
    for name in names:
        png = out / f"{name}.png"
        assert png.is_file() and png.stat().st_size > 10_000, name
    text = (out / "report.md").read_text()
    rows = [line for line in text.splitlines() if re.match(r"\| fig\d", line)]
    assert len(rows) >= 40
    for name in names:
        assert any(r.startswith(f"| {name} |") for r in rows), f"no report row for {name}"
    verdicts = {}
    for row in rows:
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", row)[1:-1]]
        assert len(cells) == 6, row
        measured = cells[3]
        assert measured and "nan" not in measured.lower(), f"row without a measured value: {row}"
        assert "run failed" not in measured, row
        assert cells[4] in ("agrees", "differs", "—"), row
        verdicts.setdefault(cells[0], []).append(cells[4])
    # A report can be complete and still say nothing but "differs". The seeds are fixed, so
    # these verdicts are those of the engine's bits (quick mode, measured: 62 rows agree,
    # 27 differ): every figure has a row that agrees; the figures measured against exact
    # references (figure 9: the Rankine-Hugoniot shocks, figure 12: Fick's law) agree in
    # every row; and agreement is the rule, not the exception.
    for name in names:
        assert "agrees" in verdicts[name], f"{name}: no row agrees with the paper"
    for name in names:
        if name.startswith(("fig09", "fig12")):
            assert "differs" not in verdicts[name], f"{name}: a row differs from an exact reference"
    flat = [v for vs in verdicts.values() for v in vs]
    assert flat.count("agrees") > 2 * flat.count("differs"), (flat.count("agrees"), flat.count("differs"))
    # Every figure that differs says why, from its own module.
    why = text.split("## Where grainca differs, and why we think it does", 1)[1].split("## Figures", 1)[0]
    for name, vs in verdicts.items():
        if "differs" in vs:
            assert f"- **{name}**: " in why and "(no explanation recorded)" not in why, name


def test_a_worker_that_cannot_import_grainca_ends_the_run_instead_of_hanging(tmp_path, monkeypatch):
    # A source tree without the compiled engine, first on the workers' path: each
    # spawned worker dies on import. The run must stop with an error, not respawn them.
    fake = tmp_path / "fake" / "grainca"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('no compiled engine here')\n")
    monkeypatch.syspath_prepend(str(tmp_path / "fake"))
    code = reproduce.main(["--quick", "--scenes", SCENES, "--only", "fig05", "-o", str(tmp_path / "out"), "-j", "1"])
    assert code == 1


def _closed(**extra):
    sc = {"lattice": {"nz": 1, "nx": 200, "seed": 1}, "time": {"dt": 0.01, "end": 0.2},
          "initial": {"kind": "powerlaw", "alpha": -2.0}, "comminution": {"k_b": 1.0, "beta": 0.2}}
    sc.update(extra)
    return grainca.validate_scene(sc)


def test_a_member_and_its_continuum_mirror_return_one_type_with_the_same_fields():
    from grainca.reproduce.results import ColumnResult, ComminutionResult
    from grainca.reproduce.runners import Task

    record = {"snapshots": [0.0, 0.2], "alpha_every": 0.1}
    ca = Task("comminution", _closed(), record).run()
    mirror = Task("comminution", _closed(), record, continuum=True, quick=True).run()
    assert type(ca) is type(mirror) is ComminutionResult
    # the mean size over time under one name, at the same record times, whichever model made it
    assert np.array_equal(ca.t, mirror.t) and ca.mean_size.shape == mirror.mean_size.shape == ca.t.shape
    assert ca.mean_size[-1] < ca.mean_size[0] and mirror.mean_size[-1] < mirror.mean_size[0]
    assert ca.steps > 0 and mirror.steps == 0     # a continuum solve costs no cell-updates

    column = _closed(lattice={"nz": 8, "nx": 50, "seed": 1}, segregation={"k_s": 1.0})
    del column["comminution"]
    record = {"depths": [0.9, 0.1], "every": 0.05}
    ca = Task("column", column, record).run()
    mirror = Task("column", column, record, continuum=True).run()
    assert type(ca) is type(mirror) is ColumnResult
    assert ca.sbar.shape == mirror.sbar.shape and np.array_equal(ca.rows, mirror.rows)
    assert ca.initial_gradings is not None and mirror.initial_gradings is None   # the CA's alone


def test_a_run_that_raises_is_a_failed_result_with_its_message():
    from grainca.reproduce.results import Failed
    from grainca.reproduce.runners import Task

    reproduce._init_worker([0.0])
    slot, res = reproduce._work((0, Task("column", _closed(), {"depths": ["deep"]})))
    assert slot == 0 and isinstance(res, Failed) and "ValueError" in res.error and "deep" in res.error
    assert res.wall_total >= 0
