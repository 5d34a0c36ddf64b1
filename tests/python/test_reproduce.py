"""The paper reproduction: figure files, continuum references, and the --quick run.

The --quick run is the CI check of the whole chain (scenes -> runs -> figures ->
report): it must write one PNG per figure file and a report whose every row has a
measured value. It takes a few minutes on two cores.
"""

import os
import re

import numpy as np
import pytest

from conftest import REPO
from scipy import integrate

reproduce = pytest.importorskip("grainca.reproduce")
from grainca.reproduce import continuum_ref as cref  # noqa: E402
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


def test_rankine_hugoniot_shocks_conserve_mass_and_meet_at_phi0():
    for phi0 in (0.2, 0.5, 0.8):
        tm = cref.bidisperse_meeting_time(phi0, 0.5, 1.0, 1.0)
        z = (np.arange(20000) + 0.5) / 20000
        for t in (0.1 * tm, 0.5 * tm, 0.9 * tm, 2 * tm):
            mass = cref.bidisperse_profile(z, t, phi0, 0.5, 1.0, 1.0).mean()
            assert mass == pytest.approx(phi0, abs=1e-4)
        zl, zu = cref.bidisperse_shocks(tm, phi0, 0.5, 1.0, 1.0)
        assert zl == pytest.approx(phi0) and zu == pytest.approx(phi0)


def test_steady_diffusive_profile_has_the_mass_and_zero_flux():
    z = np.linspace(0, 1, 2001)
    for D in (0.01, 0.05):
        phi = cref.bidisperse_steady_with_diffusion(z, 0.5, 0.5, 1.0, 1.0, D)
        assert integrate.trapezoid(phi, z) == pytest.approx(0.5, abs=1e-3)
        flux = cref.small_flux(phi, 0.5, 1.0, 1.0) - D * np.gradient(phi, z)
        assert np.max(np.abs(flux)) < 2e-3


def test_fick_series_starts_layered_and_ends_mixed():
    z = (np.arange(100) + 0.5) / 100
    phi0 = cref.fick_layered(z, 0.0, 0.01, dz=0.01)
    assert np.allclose(phi0[z < 0.45], 1, atol=0.02) and np.allclose(phi0[z > 0.55], 0, atol=0.02)
    assert np.allclose(cref.fick_layered(z, 1e3, 0.01), 0.5, atol=1e-6)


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
    for row in rows:
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", row)[1:-1]]
        assert len(cells) == 6, row
        measured = cells[3]
        assert measured and "nan" not in measured.lower(), f"row without a measured value: {row}"
        assert "run failed" not in measured, row
        assert cells[4] in ("agrees", "differs", "—"), row


def test_a_worker_that_cannot_import_grainca_ends_the_run_instead_of_hanging(tmp_path, monkeypatch):
    # A source tree without the compiled engine, first on the workers' path: each
    # spawned worker dies on import. The run must stop with an error, not respawn them.
    fake = tmp_path / "fake" / "grainca"
    fake.mkdir(parents=True)
    (fake / "__init__.py").write_text("raise ImportError('no compiled engine here')\n")
    monkeypatch.syspath_prepend(str(tmp_path / "fake"))
    code = reproduce.main(["--quick", "--scenes", SCENES, "--only", "fig05", "-o", str(tmp_path / "out"), "-j", "1"])
    assert code == 1
