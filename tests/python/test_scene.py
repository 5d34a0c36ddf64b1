"""Scene validation from Python: every bad input is a ValueError naming the parameter."""

import math

import numpy as np
import pytest

import grainca
from conftest import REPO, scene

BAD = [
    ({"lattice": {"nz": 0, "nx": 16}}, "lattice.nz"),
    ({"lattice": {"nz": -3, "nx": 16}}, "lattice.nz"),
    ({"lattice": {"nz": 8, "nx": 16.0}}, "lattice.nx must be an integer"),
    ({"lattice": {"nz": 8, "nx": 16, "seed": -1}}, "lattice.seed"),
    ({"time": {"dt": 0.0, "end": 1.0}}, "time.dt must be > 0"),
    ({"time": {"dt": -0.1, "end": 1.0}}, "time.dt"),
    ({"time": {"dt": math.nan, "end": 1.0}}, "time.dt must be finite"),
    ({"time": {"dt": 0.1, "end": math.inf}}, "time.end must be finite"),
    ({"time": {"dt": 0.1}}, "time.end is required"),
    ({"time": {"dt": "fast", "end": 1.0}}, "time.dt must be a number"),
    ({"time": {"dt": True, "end": 1.0}}, "time.dt must be a number"),
    ({"comminution": {"k_b": -1.0}}, "comminution.k_b"),
    ({"comminution": {"beta": -0.1}}, "comminution.beta"),
    ({"comminution": {"beta": math.nan}}, "comminution.beta must be finite"),
    ({"comminution": {"neighbourhood": 0}}, "comminution.neighbourhood"),
    ({"comminution": {"neighbourhood": 8}}, "needs lattice.nx >= 17"),
    ({"segregation": {"k_s": -1.0}}, "segregation.k_s"),
    ({"segregation": {"mean": "global"}}, "segregation.mean must be one of"),
    ({"mixing": {"D": -0.01}}, "mixing.D"),
    ({"mixing": {"D": math.nan}}, "mixing.D must be finite"),
    ({"mixing": {"diffusivity": 0.01}}, "unknown key mixing.diffusivity"),
    ({"mixng": {"D": 0.01}}, "unknown table [mixng]"),
    ({"lattice": None}, "missing table [lattice]"),
    ({"initial": None}, "missing table [initial]"),
    ({"initial": {"kind": "fractal"}}, "initial.kind must be one of"),
    ({"initial": {"kind": "powerlaw", "alpha": 3.5}}, "initial.alpha must be < 3"),
    ({"initial": {"kind": "bidisperse", "small": 0.0}}, "initial.small must be > 0"),
    ({"initial": {"kind": "bidisperse", "fraction_small": 1.2}}, "initial.fraction_small must be <= 1"),
    ({"shear": {"profile": "steep"}}, "shear.profile must be one of"),
    ({"shear": {"profile": [1.0, 2.0]}}, "shear.profile must hold lattice.nz = 8"),
    ({"shear": {"profile": [1.0] * 7 + [math.nan]}}, "shear.profile must hold finite numbers"),
    ({"rates": {"conversion": "exact"}}, "rates.conversion must be one of"),
    ({"rates": {"draw_bits": 24}}, "rates.draw_bits must be 16 or 32 (got 24)"),
    ({"rates": {"draw_bits": 2**40 + 16}}, "rates.draw_bits must be 16 or 32"),
    ({"rates": {"draw_bits": 16.0}}, "rates.draw_bits must be an integer"),
    ({"cycles": {"count": 3}}, "[cycles] needs a [comminution] table"),
    ({"cycles": {"count": 0}, "comminution": {}}, "cycles.count"),
    ({"cycles": {"count": 3}, "comminution": {}, "mixing": {}}, "[cycles] is for closed systems"),
    ({"output": {"every": 0.0}}, "output.every must be > 0"),
    ({"output": {"snapshots": [-1.0]}}, "output.snapshots"),
    ({"schema": 2}, "schema must be the integer 1"),
    # literal conversion: a probability above 1 names the parameter and the admissible dt
    ({"comminution": {"k_b": 200.0}, "rates": {"conversion": "literal"}},
     "comminution: with rates.conversion = \"literal\", p = k_b*|gdot|*dt = 2 > 1; the largest admissible time.dt is 0.005"),
    ({"mixing": {"D": 10.0}, "rates": {"conversion": "literal"}}, "p = D*dt/dz^2 = 6.4 > 1; the largest admissible time.dt is 0.0015625"),
    # segregation too fast for dt is refused only in the strict mode (otherwise it is sub-stepped)
    ({"segregation": {"k_s": 50.0, "substeps": "off"}, "rates": {"conversion": "literal"}},
     "segregation: with rates.conversion = \"literal\""),
    ({"segregation": {"k_s": 500.0, "substeps": "off"}}, "segregation: c = rate*dt reaches"),
    ({"segregation": {"c_max": 0.0}}, "segregation.c_max must be > 0"),
    ({"segregation": {"c_max": 3.0}}, "segregation.c_max must be <= 2 (got 3)"),
    ({"segregation": {"c_max": 1.5}, "rates": {"conversion": "literal"}},
     "segregation.c_max must be <= 1 with rates.conversion = \"literal\" (got 1.5)"),
    ({"segregation": {"substeps": True}}, "segregation.substeps must be a string"),
]


@pytest.mark.parametrize("change,needle", BAD, ids=[n for _, n in BAD])
def test_bad_scene_raises_value_error_naming_the_parameter(change, needle):
    with pytest.raises(ValueError) as err:
        grainca.Simulation(scene(**change))
    assert needle in str(err.value)
    assert "\n" not in str(err.value)


def test_the_literal_admissible_dt_is_admissible():
    ok = scene(comminution={"k_b": 200.0}, rates={"conversion": "literal"}, time={"dt": 0.005, "end": 0.05})
    grainca.Simulation(ok).run()


def test_bad_lattices_and_arguments():
    with pytest.raises(ValueError, match="lattice.nz x lattice.nx"):
        grainca.Simulation(scene(initial=None), lattice=np.ones((3, 3)))
    bad = np.ones((8, 16))
    bad[1, 2] = -1.0
    with pytest.raises(ValueError, match="cell 1, 2"):
        grainca.Simulation(scene(initial=None), lattice=bad)
    bad[1, 2] = np.nan
    with pytest.raises(ValueError, match="finite grainsizes"):
        grainca.Simulation(scene(initial=None), lattice=bad)
    with pytest.raises(ValueError, match="needs a lattice"):
        grainca.Simulation(scene(initial={"kind": "array"}))
    with pytest.raises(ValueError, match="threads"):
        grainca.Simulation(scene(), threads=0)
    sim = grainca.Simulation(scene())
    with pytest.raises(ValueError, match="steps"):
        sim.run(steps=-1)
    with pytest.raises(ValueError, match="at most one"):
        sim.run(steps=1, until=1.0)
    with pytest.raises(ValueError, match="no .cycles. table"):
        sim.run(cycles=1)
    with pytest.raises(TypeError):
        grainca.Simulation(42)
    with pytest.raises(ValueError, match="which a scene cannot hold"):
        grainca.Simulation(scene(mixing={"D": object()}))


def test_load_scene_gives_the_canonical_dict(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[lattice]\nnz = 8\nnx = 16\n[time]\ndt = 0.01\nend = 0.1\n[initial]\n[mixing]\n')
    sc = grainca.load_scene(path)
    assert sc == grainca.validate_scene(scene(mixing={}))
    assert sc["mixing"]["D"] == 0.01 and sc["rates"]["conversion"] == "calibrated"
    assert grainca.Simulation(path).scene == sc
    # the canonical text is a scene that parses to itself
    again = tmp_path / "again.toml"
    again.write_text(grainca.Simulation(sc).scene_text)
    assert grainca.load_scene(again) == sc


def test_draw_bits_default_16_for_a_new_scene_and_32_for_a_stored_one():
    """A new scene takes the 16-bit layout; a stored scene (a file's, a run directory's)
    without rates.draw_bits was written by grainca <= 0.2.0 and means 32, its own bits."""
    from grainca import _core

    sc = grainca.validate_scene(scene(mixing={}))
    assert sc["rates"]["draw_bits"] == 16
    text = '[lattice]\nnz = 8\nnx = 16\n[time]\ndt = 0.01\nend = 0.1\n[initial]\n[mixing]\n'
    assert _core.parse_stored_scene(text)["rates"]["draw_bits"] == 32
    assert _core.parse_stored_scene(text + '[rates]\nconversion = "literal"\n')["rates"]["draw_bits"] == 32
    for bits in (16, 32):
        assert _core.parse_stored_scene(text + f"[rates]\ndraw_bits = {bits}\n")["rates"]["draw_bits"] == bits


def test_load_scene_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        grainca.load_scene(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[lattice\nnz = 3")
    with pytest.raises(ValueError, match="not valid TOML"):
        grainca.load_scene(bad)
    empty = tmp_path / "empty.toml"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="missing table"):
        grainca.load_scene(empty)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(bytes(range(256)))
    with pytest.raises(ValueError):
        grainca.load_scene(binary)


def test_every_shipped_scene_is_valid():
    import glob

    # scenes/paper/ holds figure files (a base scene plus members), not scenes; each
    # member's scene is validated by tests/python/test_reproduce.py. scenes/sweeps/
    # holds sweep files, run whole by tests/python/test_sweep.py.
    files = [f for f in glob.glob(f"{REPO}/scenes/**/*.toml", recursive=True)
             if not f.startswith((f"{REPO}/scenes/paper/", f"{REPO}/scenes/sweeps/"))]
    assert files
    for f in files:
        grainca.load_scene(f)


def test_numpy_values_in_a_dict_scene():
    sc = scene(lattice={"nz": np.int64(8), "nx": 16, "seed": np.uint8(3)}, mixing={"D": np.float32(0.01)},
               shear={"profile": np.ones(8)})
    assert grainca.Simulation(sc).scene["lattice"]["seed"] == 3
