"""Files written by grainca 0.3.0 (tests/fixtures/v0.3.0): this version reads them and
resumes them to 0.3.0's own bits, from the executable and from Python. They pin the
event layout's draws (segregation.draws = "auto", a bound per pair of rows) as 0.3.0
made them, so that a later change of those draws must keep old files resuming as before."""

import shutil
from pathlib import Path

import pytest

import grainca
from _grainca_cli import datasets, run

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "v0.3.0"

h5py = pytest.importorskip("h5py")


def test_the_fixture_drew_segregation_by_events():
    """The stored scene is a new scene's of 0.3.0: the event layout and its defaults, so the
    resume below exercises the events' draws (not the dense layout's)."""
    out = grainca.open(FIXTURES / "events_full.h5")
    text = out.scene_text
    assert 'draws = "auto"' in text and 'substep_k = "band"' in text and "draw_bits = 16" in text
    assert out.counters["segregation_swaps"][-1] > 0 and out.steps == 800


def _differs_from_0_3_0(half):
    """The datasets of 0.3.0's run to t = 0.4 that the resumed `half` lacks or holds other bytes of."""
    got, want = datasets(half), datasets(FIXTURES / "events_full.h5")
    return [k for k in want if got.get(k) != want[k]]


@pytest.mark.parametrize("threads", [1, 2])
def test_a_file_of_0_3_0_resumes_to_its_own_bits(tmp_path, threads):
    """0.3.0's half-way file, resumed by this version to 0.3.0's end, has every dataset of
    0.3.0's own run to that end, byte for byte (on 1 and 2 threads)."""
    half = tmp_path / "half.h5"
    shutil.copyfile(FIXTURES / "events_half.h5", half)
    r = run("resume", half, "--end", "0.4", "-q", "--threads", str(threads))
    assert r.returncode == 0, r.stderr
    differ = _differs_from_0_3_0(half)
    assert not differ, f"the resumed file differs from 0.3.0's in {differ}"


def test_python_resumes_a_file_of_0_3_0_to_its_own_bits(tmp_path):
    """grainca.resume (the module's front end, not the executable) gives the same datasets."""
    half = tmp_path / "half.h5"
    shutil.copyfile(FIXTURES / "events_half.h5", half)
    grainca.resume(half, end=0.4, threads=1, progress=False)
    differ = _differs_from_0_3_0(half)
    assert not differ, f"the resumed file differs from 0.3.0's in {differ}"
