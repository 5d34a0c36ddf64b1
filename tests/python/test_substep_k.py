"""Per-band sub-steps (segregation.substep_k, docs/model.md "Sub-steps"): a scene that never
splits has the bits of the lattice-wide k in both modes, file for file; a stored scene
without the key means the lattice-wide k; a wrong value is one clear line."""

import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

import grainca
from grainca import _core
from _grainca_cli import datasets, one_error_line, run

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "v0.2.0"

h5py = pytest.importorskip("h5py")

# All three rules, c well below c_max = 0.2 (k_s = 0.05): no step splits, in either mode.
UNSPLIT = """
[lattice]
nz = 20
nx = 300
seed = 4
[time]
dt = 0.01
end = 1.0
[initial]
kind = "powerlaw"
alpha = -2
[comminution]
k_b = 1
beta = 0.3
[segregation]
k_s = 0.05
SUBSTEP_K
[mixing]
D = 0.002
[output]
every = 0.1
snapshots = [0.5]
"""


def _datasets_and_attributes(path):
    """Every dataset's bytes and every attribute of a file but those that hold (or check) the
    scene's text, which names its substep_k."""
    out = datasets(path)
    with h5py.File(path, "r") as f:
        for k, v in f.attrs.items():
            if k not in ("scene", "scene_crc32", "strings_crc32"):
                out["@" + k] = repr(v)
    return out


def test_a_scene_that_never_splits_writes_the_same_file_in_both_modes(tmp_path):
    files = {}
    for how in ("band", "lattice"):
        (tmp_path / f"{how}.toml").write_text(UNSPLIT.replace("SUBSTEP_K", f'substep_k = "{how}"'))
        r = run("run", tmp_path / f"{how}.toml", "-o", tmp_path / f"{how}.h5")
        assert r.returncode == 0, r.stderr
        files[how] = _datasets_and_attributes(tmp_path / f"{how}.h5")
    band, lattice = files["band"], files["lattice"]
    assert band.keys() == lattice.keys()
    differ = [k for k in band if band[k] != lattice[k]]
    assert not differ, f"the modes differ in {differ}"
    out = grainca.open(tmp_path / "band.h5")
    assert out.segregation_substeps == out.steps and out.segregation_swaps > 0
    assert out.segregation_pair_substeps_skipped == 0


def _scene(text):
    return tomllib.loads(text)


def test_a_stored_scene_without_the_key_means_the_lattice_wide_k():
    # the other keys a stored scene of grainca <= 0.2.0 lacks given as a new scene has them,
    # so that only substep_k is told apart
    text = UNSPLIT.replace("SUBSTEP_K", 'draws = "auto"') + "[rates]\ndraw_bits = 16\n"
    assert _core.parse_scene(text)["segregation"]["substep_k"] == "band"      # a new scene
    assert _core.parse_stored_scene(text)["segregation"]["substep_k"] == "lattice"   # a file's (grainca <= 0.2.0)
    # ... and it runs lattice-wide: on a scene that splits, the bits of "lattice", not "band"
    fast = text.replace("k_s = 0.05", "k_s = 2.0")
    stored = _core.Simulation(fast, threads=1, stored=True)
    lattice = grainca.Simulation(_scene(fast.replace("k_s = 2.0", 'k_s = 2.0\nsubstep_k = "lattice"')), threads=1)
    band = grainca.Simulation(_scene(fast), threads=1)
    for sim in (lattice, band):
        sim.run(steps=20)
    stored.run_to_step(20)
    assert lattice.segregation_substeps > 20, "no step split, so the modes are not told apart"
    assert np.asarray(stored.lattice).tobytes() == lattice.lattice.tobytes()
    assert np.asarray(stored.lattice).tobytes() != band.lattice.tobytes()
    assert stored.counters["segregation_pair_substeps_skipped"] == 0 < band.segregation_pair_substeps_skipped


def test_a_file_of_0_2_0_that_sub_stepped_resumes_to_its_own_bits(tmp_path):
    """A run 0.2.0 wrote (its base rows sub-stepping lattice-wide), resumed by this version,
    carries on lattice-wide: every dataset of 0.2.0's own longer run, bit for bit (only the
    version attributes name the newer writer)."""
    half = tmp_path / "half.h5"
    shutil.copyfile(FIXTURES / "substeps_half.h5", half)
    r = run("resume", half, "--end", "0.8", "-q", "--threads", "2")
    assert r.returncode == 0, r.stderr
    got, want = _datasets_and_attributes(half), _datasets_and_attributes(FIXTURES / "substeps_full.h5")
    # the one thing added: the counter of per-band skips, 0 in every record of a lattice-wide run
    assert set(got) - set(want) == {"segregation_pair_substeps_skipped", "@segregation_pair_substeps_skipped"}
    with h5py.File(half, "r") as f:
        assert not f["segregation_pair_substeps_skipped"][...].any() and f.attrs["segregation_pair_substeps_skipped"] == 0
    assert set(want) <= set(got)
    got = {k: got[k] for k in want}
    differ = [k for k in got if got[k] != want[k] and k not in ("@source", "@grainca_version")]
    assert not differ, f"the resumed file differs from 0.2.0's in {differ}"
    out = grainca.open(half)
    assert out.segregation_substeps > 2 * out.steps   # it did sub-step, so the modes are told apart
    # the same scene as a new one (per band) gives other bits: the fixture tells the modes apart
    (tmp_path / "s.toml").write_text((FIXTURES / "substeps.toml").read_text().replace("end = 0.4", "end = 0.8"))
    r = run("run", tmp_path / "s.toml", "-o", tmp_path / "band.h5", "-q")
    assert r.returncode == 0, r.stderr
    band = _datasets_and_attributes(tmp_path / "band.h5")
    assert band["lattice"] != want["lattice"]


def test_per_band_k_is_a_power_of_two_per_pair_of_rows():
    sim = grainca.Simulation(_scene(UNSPLIT.replace("SUBSTEP_K", "").replace("k_s = 0.05", "k_s = 2.0")), threads=1)
    assert list(sim.segregation_pair_substeps) == [1] * 19  # before the first step
    sim.run(steps=5)
    k = np.asarray(sim.segregation_pair_substeps)
    assert k.shape == (19,) and k.dtype == np.uint32
    assert np.all(k & (k - 1) == 0), k                      # powers of two
    assert k.max() == sim.last_step_counts["segregation_substeps"]
    assert sim.last_step_counts["segregation_pair_substeps_skipped"] == int(np.sum(k.max() - k.astype(np.int64)))


@pytest.mark.parametrize("value, needle", [
    ('"pairs"', 'segregation.substep_k must be one of "band", "lattice" (got "pairs")'),
    ("1", "segregation.substep_k must be a string"),
])
def test_a_wrong_substep_k_is_one_clear_line(tmp_path, value, needle):
    (tmp_path / "bad.toml").write_text(UNSPLIT.replace("SUBSTEP_K", f"substep_k = {value}"))
    r = run("check", tmp_path / "bad.toml")
    assert r.returncode == 2
    assert needle in one_error_line(r.stderr)
    with pytest.raises(ValueError, match="segregation.substep_k must be"):
        grainca.Simulation(_scene(UNSPLIT.replace("SUBSTEP_K", f"substep_k = {value}")))


def test_a_misspelt_substep_k_is_named(tmp_path):
    (tmp_path / "bad.toml").write_text(UNSPLIT.replace("SUBSTEP_K", 'substeps_k = "band"'))
    r = run("check", tmp_path / "bad.toml")
    assert r.returncode == 2
    assert "did you mean segregation.substep_k" in one_error_line(r.stderr)
