"""grainca.continuum.solve: the paper's continuum model (docs/continuum.md, sections 9-12).

Exact invariants are tested exactly (to rounding): every row keeps its volume, an
exchange keeps every class's total, phi stays >= 0. The derivations are checked
against something that shares none of their code: the paper's flux written out
here, bidisperse_exact, Fick's law, and a Monte Carlo estimate of the eligibility.
Convergence orders are measured here and asserted in bands stated beside them.
"""

import numpy as np
import pytest

from grainca import continuum as C
from grainca.continuum.classes import _log_classes, _place
from grainca.continuum.comminution import _Comminution
from grainca.continuum.segregation import _Segregation


def bidisperse(nz=100, **extra):
    sc = {"lattice": {"nz": nz, "nx": 1000, "seed": 1}, "time": {"dt": 0.001, "end": 2.0},
          "initial": {"kind": "bidisperse", "small": 0.5, "large": 1.0, "fraction_small": 0.5},
          "segregation": {"k_s": 1.0}}
    sc.update(extra)
    return sc


def powerlaw(nz=20, nx=1000, **extra):
    sc = {"lattice": {"nz": nz, "nx": nx, "seed": 1}, "time": {"dt": 0.001, "end": 2.0},
          "initial": {"kind": "powerlaw", "alpha": -2.0}}
    sc.update(extra)
    return sc


def cell_average(fun, nz, sub=64):
    q = (np.arange(nz * sub) + 0.5) / (nz * sub)
    return fun(q).reshape(nz, sub).mean(axis=1)


# -- invariants ----------------------------------------------------------------

def test_every_row_keeps_its_volume_and_phi_stays_nonnegative_with_all_three_mechanisms():
    sc = powerlaw(nz=20, segregation={"k_s": 2.0}, mixing={"D": 0.01},
                  comminution={"k_b": 1.0, "beta": 0.2}, shear={"profile": "inclined"})
    r = C.solve(sc, [0.0, 0.3, 1.0], form="ca", classes_per_decade=5)
    # rounding: each step adds a few ulps to a row sum of 1; over ~10^3 steps that stays below 1e-12
    assert np.max(np.abs(r.phi.sum(axis=2) - 1.0)) < 1e-12
    assert r.phi.min() >= 0.0
    assert r.info["segregation_substeps"] > 10   # the explicit part really ran in many steps


def test_exchanges_keep_each_size_class_and_the_column_mean():
    # segregation and mixing only swap volume between rows: each class's column total is invariant
    sc = powerlaw(nz=30, nx=500, segregation={"k_s": 1.0}, mixing={"D": 0.005})
    for form in C.FORMS:
        r = C.solve(sc, [0.0, 0.5, 2.0], form=form)
        tot = r.phi.sum(axis=1)
        assert np.max(np.abs(tot - tot[0])) < 1e-12
        assert np.max(np.abs(r.mean_size.mean(axis=1) - r.mean_size[0].mean())) < 1e-13
        assert r.mean_size[-1, 0] < r.mean_size[-1, -1] - 0.1    # and it did segregate: fines below


def test_phi_stays_nonnegative_at_the_largest_cfl():
    sc = powerlaw(nz=100, segregation={"k_s": 5.0})
    r = C.solve(sc, [0.5], cfl=1.0)
    assert r.phi.min() >= 0.0 and np.max(np.abs(r.phi.sum(axis=2) - 1)) < 1e-12


# -- the two closures ------------------------------------------------------------

def smooth_face_flux(form, sizes, phi, k_s=1.0, g=1.0, dz=0.01):
    """Net upward volume flux of each class through a face between two identical rows."""
    two = np.vstack([phi, phi])
    seg = _Segregation(np.asarray(sizes, float), np.full(2, g), np.full(1, g), k_s, dz, form,
                       own_means=False, literal_dt=None, dz_ratio=1.0)
    d, _ = seg.rhs(two)
    return d[1] * dz      # what the upper row gains per unit time, in units of H


def test_the_paper_form_is_the_papers_flux_for_any_grading():
    rng = np.random.default_rng(3)
    sizes = np.sort(rng.uniform(0.1, 1.0, 7))
    phi = rng.dirichlet(np.ones(7))
    sbar = phi @ sizes
    paper = phi * (sizes / sbar - 1.0)            # the paper's phi (s/sbar - 1), written out here
    assert np.allclose(smooth_face_flux("paper", sizes, phi), paper, rtol=1e-12, atol=1e-15)
    # the CA's rule is not: for three or more sizes its flux is a different closure
    ca = smooth_face_flux("ca", sizes, phi)
    assert np.max(np.abs(ca - paper)) > 1e-2 * np.max(np.abs(paper))
    assert abs(ca.sum()) < 1e-14                  # but it is an exchange too


def test_the_two_forms_coincide_for_two_sizes():
    for phi_small in (0.1, 0.5, 0.9):
        phi = np.array([phi_small, 1 - phi_small])
        assert np.allclose(smooth_face_flux("ca", [0.5, 1.0], phi), smooth_face_flux("paper", [0.5, 1.0], phi),
                           rtol=1e-13, atol=1e-16)
    a = C.solve(bidisperse(nz=50), [0.5, 2.0], form="ca")
    b = C.solve(bidisperse(nz=50), [0.5, 2.0], form="paper")
    assert np.max(np.abs(a.mean_size - b.mean_size)) < 1e-12


def test_bidisperse_special_case_converges_on_bidisperse_exact_at_first_order():
    # a captured shock is first order in L1; measured 0.0055 (N_z = 100), 0.0014 (400): order 0.99
    errs = {}
    for nz in (100, 400):
        r = C.solve(bidisperse(nz=nz), [0.5, 1.0], form="paper")
        errs[nz] = np.mean([np.mean(np.abs(r.mean_size[k] - cell_average(
            lambda q: C.bidisperse_mean_size(q, t, 0.5), nz))) for k, t in enumerate(r.t)])
    order = np.log(errs[100] / errs[400]) / np.log(4)
    assert errs[400] < 0.002, errs
    assert 0.8 <= order <= 1.2, (order, errs)


def test_inclined_shear_converges_on_bidisperse_exact():
    nz = 200
    r = C.solve(bidisperse(nz=nz, shear={"profile": "inclined"}), [1.0], form="ca")
    ex = cell_average(lambda q: C.bidisperse_mean_size(q, 1.0, 0.5, shear="inclined"), nz)
    assert np.mean(np.abs(r.mean_size[0] - ex)) < 0.005     # measured 0.0026


def test_layered_start_mixes_as_ficks_law():
    nz, D = 50, 0.01
    sc = {"lattice": {"nz": nz, "nx": 100, "seed": 1}, "time": {"dt": 0.01, "end": 2.0},
          "initial": {"kind": "layered", "small": 0.5, "large": 1.0, "fraction_small": 0.5}, "mixing": {"D": D}}
    r = C.solve(sc, [0.0, 1.0, 2.0], dt=0.002)
    assert np.allclose(r.mean_size[0][:25], 0.5) and np.allclose(r.mean_size[0][25:], 1.0)
    for k, t in enumerate(r.t[1:], 1):
        phi = cell_average(lambda q: C.mixing_exact(q, t, 0.5, D), nz)
        assert np.mean(np.abs(r.mean_size[k] - (0.5 * phi + (1 - phi)))) < 2e-3   # measured 4e-4


# -- comminution -----------------------------------------------------------------

def test_eligibility_matches_a_monte_carlo_of_independent_neighbours():
    cl = _log_classes(1.0, 1e-5, 10)
    v = (np.arange(1, 2001) / 2000) ** 0.2
    phi = _place(v, np.full(v.size, 1 / 2000), cl)[None, :]
    rng = np.random.default_rng(7)
    n = 200_000
    kx, ky = rng.choice(phi.size, n, p=phi[0]), rng.choice(phi.size, n, p=phi[0])
    # a class holds its volume uniformly in ln s between its edges
    x = cl.edges[kx] * np.exp(cl.h * rng.random(n))
    y = cl.edges[ky] * np.exp(cl.h * rng.random(n))
    for beta in (0.05, 0.2, 0.8):
        p = _Comminution(cl, np.ones(1), beta).eligible(phi)[0]
        for k in np.flatnonzero(phi[0] > 0.02):
            mc = np.mean(np.abs(cl.sizes[k] - 0.5 * (x + y)) <= beta * cl.sizes[k])
            # 5 binomial standard errors plus 2e-3 for the quadrature (4 points per class;
            # measured against 2e6 draws: <= 1e-3)
            assert abs(mc - p[k]) <= 5 * np.sqrt(mc * (1 - mc) / n) + 2e-3, (beta, k, mc, p[k])


def test_closed_comminution_converges_in_size_classes_at_first_order():
    sc = powerlaw(nz=1, comminution={"k_b": 1.0, "beta": 0.2})
    m = [C.solve(sc, [1.0], form="paper", classes_per_decade=c).mean_size[0, 0] for c in (5, 10, 20)]
    # measured: 0.6878, 0.6634, 0.6523 -> differences 0.0244, 0.0111, order 1.13
    order = np.log2(abs(m[0] - m[1]) / abs(m[1] - m[2]))
    assert 0.7 <= order <= 1.5, (order, m)


def test_split_step_converges_at_first_order():
    sc = powerlaw(nz=10, nx=200, comminution={"k_b": 1.0, "beta": 0.2}, mixing={"D": 0.05},
                  segregation={"k_s": 1.0})
    m = [C.solve(sc, [1.0], classes_per_decade=5, dt=dt).mean_size[0] for dt in (0.1, 0.05, 0.025)]
    d1, d2 = np.abs(m[0] - m[1]).mean(), np.abs(m[1] - m[2]).mean()
    order = np.log2(d1 / d2)
    assert 0.7 <= order <= 1.4, (order, d1, d2)   # Lie splitting: first order (measured in docs)


def test_continuum_keeps_crushing_where_the_ca_stops():
    # the paper's point: without neighbours the eligibility never vanishes, so the mean size
    # keeps falling; the CA reaches an absorbing state (docs/continuum.md, section 11)
    sc = powerlaw(nz=1, comminution={"k_b": 1.0, "beta": 0.05})
    r = C.solve(sc, [5.0, 10.0, 20.0], form="paper", classes_per_decade=5)
    m = r.mean_size[:, 0]
    assert m[0] > m[1] > m[2] and m[2] < 0.9 * m[1]


# -- results and errors ------------------------------------------------------------

def test_result_shapes_cdf_and_grading():
    sc = powerlaw(nz=8, nx=100, segregation={"k_s": 1.0}, comminution={"k_b": 1.0, "beta": 0.2})
    r = C.solve(sc, [0.0, 0.5], classes_per_decade=5)
    assert r.mean_size.shape == (2, 8) and r.z.shape == (8,) and list(r.t) == [0.0, 0.5]
    g = r.grading()
    assert g.shape == (2, 8, 97) and np.allclose(g.sum(axis=2), 1.0)
    F = r.cdf([1e-3, 0.3, 2.0])
    assert np.all(np.diff(F, axis=2) >= 0) and np.allclose(F[..., -1], 1.0)
    # the start is the engine's: the N_x sizes (k/N_x)^(1/5), so F(0.3) = #{k: k/100 <= 0.3^5}/100
    assert abs(F[0, 0, 1] - np.floor(100 * 0.3 ** 5) / 100) < 0.02


@pytest.mark.parametrize("extra, match", [
    ({"cycles": {"count": 3}, "comminution": {"k_b": 1.0, "beta": 0.2}}, r"cycles"),
    ({"segregation": {"k_s": 1.0, "mean": "x-neighbours"}}, r"segregation\.mean"),
    ({"segregation": {"k_s": 1.0, "mean": "z-neighbours"}}, r"segregation\.mean"),
    ({"comminution": {"k_b": 1.0, "beta": 0.2, "neighbourhood": 2}}, r"neighbourhood"),
])
def test_what_the_continuum_cannot_express_is_refused_by_name(extra, match):
    sc = powerlaw(nz=1 if "cycles" in extra else 5, **extra)
    if "cycles" in extra:
        del sc["time"]["end"]
    with pytest.raises(ValueError, match=match):
        C.solve(sc, [1.0])
    assert C.expressible(sc) is not None


def test_the_rules_the_continuum_solves_are_the_ones_the_engine_switches_on():
    # On one row the engine builds no segregation and no mixing (their on() needs nz > 1): nor does
    # the continuum, refined to 8 rows or not, and the neighbour mean of a rule that is off is no
    # reason to refuse the scene.
    one_row = powerlaw(nz=1, nx=100, segregation={"k_s": 1.0, "mean": "x-neighbours"}, mixing={"D": 0.01})
    assert C.expressible(one_row) is None
    r = C.solve(one_row, [0.0, 1.0], nz=8)
    assert np.array_equal(r.phi[1], r.phi[0]) and r.info["segregation_substeps"] == 0
    # the same rates on two rows are on, and the neighbour mean is refused again
    assert "segregation.mean" in C.expressible({**one_row, "lattice": {"nz": 2, "nx": 100, "seed": 1}})


def test_array_start_sorted_order_and_bad_arguments_are_refused():
    sc = powerlaw(nz=5, comminution={"k_b": 1.0, "beta": 0.2})
    sc["initial"]["order"] = "sorted"
    with pytest.raises(ValueError, match="sorted"):
        C.solve(sc, [1.0])
    arr = {"lattice": {"nz": 2, "nx": 3, "seed": 1}, "time": {"dt": 0.1, "end": 1.0}, "initial": {"kind": "array"}}
    with pytest.raises(ValueError, match="array"):
        C.solve(arr, [1.0])
    ok = powerlaw(nz=5, segregation={"k_s": 1.0})
    for kw, match in (({"form": "exact"}, "form"), ({"cfl": 1.5}, "cfl"), ({"dt": -1.0}, "dt"),
                      ({"classes_per_decade": 0}, "classes_per_decade")):
        with pytest.raises(ValueError, match=match):
            C.solve(ok, [1.0], **kw)
    for times in ([], [1.0, 0.5], [-1.0], [np.nan]):
        with pytest.raises(ValueError, match="times"):
            C.solve(ok, times)
    user = powerlaw(nz=4, segregation={"k_s": 1.0}, shear={"profile": [1.0, 0.5, 0.2, 0.1]})
    C.solve(user, [0.1])                            # a user profile on the scene's rows is fine
    with pytest.raises(ValueError, match="nz"):
        C.solve(user, [0.1], nz=8)


# -- output -------------------------------------------------------------------------

def test_write_gives_the_engine_layout_that_grainca_open_and_xarray_read(tmp_path):
    import grainca
    sc = powerlaw(nz=6, nx=300, segregation={"k_s": 1.0}, comminution={"k_b": 1.0, "beta": 0.2})
    r = C.solve(sc, [0.0, 0.25, 0.5], classes_per_decade=5)
    path = r.write(tmp_path / "c.h5")
    out = grainca.open(path)
    assert np.array_equal(out.time, r.t) and np.array_equal(out.mean_size, r.mean_size)
    assert np.array_equal(out.z, r.z) and out.grading.shape == (3, 6, 97)
    # the engine's bins, and cdf() is the continuum's F at their upper edges
    assert np.array_equal(out.size, C.engine_size_edges(1.0))
    assert np.allclose(out.cdf(), r.cdf(out.size), atol=1e-12)
    assert out.lattice.shape == (6, 300) and np.all(np.isnan(out.lattice))
    assert out.scene == r.scene and list(out.step) == [0, 250, 500]
    ds = out.to_xarray()
    assert ds.attrs["model"] == "continuum" and set(ds.mean_size.dims) == {"time", "z"}
    assert float(ds.mean_size.sel(time=0.5).isel(z=0)) == r.mean_size[-1, 0]
    assert not (tmp_path / "c.h5.part").exists()


def test_python_m_grainca_model_continuum_writes_the_file(tmp_path, capsys):
    import grainca
    from grainca.__main__ import main
    scene = tmp_path / "s.toml"
    scene.write_text('[lattice]\nnz = 8\nnx = 100\nseed = 1\n[time]\ndt = 0.01\nend = 0.5\n'
                     '[initial]\nkind = "powerlaw"\nalpha = -2.0\n[segregation]\nk_s = 1.0\n'
                     '[output]\nevery = 0.1\n')
    assert main([str(scene), "--model", "continuum", "-o", str(tmp_path / "out")]) == 0
    out = grainca.open(tmp_path / "out" / "s.h5")
    assert np.allclose(out.time, [0, 0.1, 0.2, 0.3, 0.4, 0.5]) and out.mean_size.shape == (6, 8)
    bad = tmp_path / "b.toml"
    bad.write_text(scene.read_text().replace("k_s = 1.0", 'k_s = 1.0\nmean = "x-neighbours"'))
    assert main([str(bad), "--model", "continuum", "-o", str(tmp_path / "out2")]) == 2
    assert "segregation.mean" in capsys.readouterr().err
    assert not (tmp_path / "out2" / "b.h5").exists()


@pytest.mark.parametrize("every, end", [("0.024", "0.12"), ("0.025", "0.15"), ("0.03", "0.12"), (None, "0.37")])
def test_python_m_grainca_model_continuum_records_at_the_engines_steps(tmp_path, every, end):
    """--model continuum records where the engine does: a spacing between two steps is taken
    up to the next step (every / dt = 2.4 and 2.5 record every 3 steps; rounding
    gave 2 for both, 2.5 rounding half to even), a whole one as it is, and without
    [output] every, every end / 100 steps."""
    import grainca
    from grainca.__main__ import main
    from _grainca_cli import run
    scene = tmp_path / "s.toml"
    scene.write_text(f'[lattice]\nnz = 8\nnx = 100\nseed = 1\n[time]\ndt = 0.01\nend = {end}\n'
                     '[initial]\nkind = "powerlaw"\nalpha = -2.0\n[segregation]\nk_s = 1.0\n'
                     + (f'[output]\nevery = {every}\n' if every else ''))
    assert main([str(scene), "--model", "continuum", "-o", str(tmp_path / "out")]) == 0
    r = run("run", scene, "-o", tmp_path / "ca.h5", "-q")
    assert r.returncode == 0, r.stderr
    ca, co = grainca.open(tmp_path / "ca.h5"), grainca.open(tmp_path / "out" / "s.h5")
    assert list(co.step) == list(ca.step) and len(ca.step) > 2


def test_literal_conversion_runs_the_brick_walls_effective_rates_and_refuses_p_above_one():
    # literal: the effective pair rate 2R/(2 - R dt) > R, so segregation runs ahead of the
    # calibrated rule (docs/model.md); rows still keep their volume; the paper form ignores it
    sc = powerlaw(nz=20, segregation={"k_s": 1.0}, mixing={"D": 0.005}, comminution={"k_b": 1.0, "beta": 0.2})
    sc["time"]["dt"] = 0.02
    cal = C.solve(sc, [0.3], classes_per_decade=5)
    sc["rates"] = {"conversion": "literal"}
    lit = C.solve(sc, [0.3], classes_per_decade=5)
    assert lit.mean_size[0, 0] < cal.mean_size[0, 0] - 0.02          # measured 0.482 against 0.540
    assert np.max(np.abs(lit.phi.sum(axis=2) - 1)) < 1e-12
    paper_cal = C.solve({**sc, "rates": {"conversion": "calibrated"}}, [0.3], form="paper", classes_per_decade=5)
    paper_lit = C.solve(sc, [0.3], form="paper", classes_per_decade=5)
    assert np.array_equal(paper_cal.mean_size, paper_lit.mean_size)
    sc["time"]["dt"] = 0.2
    with pytest.raises(ValueError, match="time.dt"):
        C.solve(sc, [0.3])
