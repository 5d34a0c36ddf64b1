"""Statistical checks of the calibrated conversions (docs/model.md) with fixed seeds.

How the tolerances are set: each estimate is a mean over independent units
(columns, or tagged cells in distinct columns), so its standard error `se` is
measured from the spread of the units. The tolerance is the one the issue fixes
(2 % or 3 %); each test first asserts se <= tolerance / 4, so the test can tell a
correct engine from a biased one, and a correct engine fails with probability
below 6e-5 (|z| > 4). Tolerances are never widened to pass.
"""

import numpy as np
import pytest

import grainca
from grainca import analysis

# Three minutes on two cores: `pytest -m "not validate"` leaves them out of a quick check.
pytestmark = pytest.mark.validate


def _columns_estimate(values):
    values = np.asarray(values, float)
    return values.mean(), values.std(ddof=1) / np.sqrt(values.size)


# -- mixing ------------------------------------------------------------------

def measured_diffusivity(lam, conversion, n1, n2, nz=240, nx=2000, seed=3):
    """D from the mean-square displacement of tagged cells, in units of the nominal D.

    Every cell of a column carries a distinct size (its starting row + 1), so its
    position is read back exactly. The slope between steps n1 and n2 removes the
    short-time offset of the persistent walk; tagged cells start in the middle
    third and spread by at most sqrt(2 lam n2) cells, several times less than the
    distance to a wall.
    """
    dz, dt = 1.0 / nz, 0.001
    lattice = np.repeat(np.arange(1, nz + 1, dtype=float)[:, None], nx, axis=1)
    sc = {"lattice": {"nz": nz, "nx": nx, "seed": seed}, "time": {"dt": dt, "end": 1.0},
          "initial": {"kind": "array"}, "mixing": {"D": lam * dz * dz / dt}, "rates": {"conversion": conversion}}
    assert np.sqrt(2 * lam * n2 * (1.5 if conversion == "literal" else 1.0)) < nz / 3 / 4
    sim = grainca.Simulation(sc, lattice=lattice)
    z0 = np.arange(nz)[:, None]
    tagged = slice(nz // 3, 2 * nz // 3)
    sim.run(steps=n1)
    d1 = (np.argsort(sim.lattice, axis=0) - z0)[tagged] ** 2
    sim.run(steps=n2 - n1)
    d2 = (np.argsort(sim.lattice, axis=0) - z0)[tagged] ** 2
    per_column = (d2.mean(axis=0) - d1.mean(axis=0)) / (2.0 * (n2 - n1)) / lam
    return _columns_estimate(per_column)


@pytest.mark.parametrize("lam,n1,n2", [(0.1, 200, 1000), (1.0, 20, 100)])
def test_mixing_calibrated_diffusivity_equals_D_within_2_percent(lam, n1, n2):
    ratio, se = measured_diffusivity(lam, "calibrated", n1, n2)
    assert se <= 0.02 / 4
    assert abs(ratio - 1.0) < 0.02


def test_mixing_literal_diffusivity_shows_the_persistent_walk_bias():
    # literal p = lam = 0.2: D_eff / D = 1 / (1 - p) = 1.25 (docs/model.md, "Mixing: the persistent walk")
    ratio, se = measured_diffusivity(0.2, "literal", 100, 600, nx=3000)
    assert se <= 0.02 / 4
    assert abs(ratio / 1.25 - 1.0) < 0.02
    assert ratio > 1.1  # clearly not D


# -- segregation: dilute intruders ---------------------------------------------

def intruder_velocity(c, conversion, size, expected_ratio, M=500, nz=200, seed=5):
    """Velocity of dilute intruders in a bulk of size 1, in units of k_s (s/sbar - 1).

    One intruder in every third column: with the x-neighbour mean its neighbours
    are always bulk cells, so sbar = 1 exactly, and the bulk columns never move, so
    the M intruders are independent. c = rate*dt of the intruder's pair.
    """
    dz, k_s = 1.0 / nz, 1.0
    u_nominal = k_s * (size - 1.0)           # H per unit time
    dt = c / (k_s / dz * abs(size - 1.0))
    nx = 3 * M
    lattice = np.ones((nz, nx))
    cols = np.arange(0, nx, 3)
    lattice[10 if size > 1 else nz - 11, cols] = size
    cells_per_step = u_nominal * dt / dz
    n2 = int(0.75 * (nz - 20) / abs(cells_per_step * expected_ratio))
    n1 = max(n2 // 10, 5)
    sc = {"lattice": {"nz": nz, "nx": nx, "seed": seed}, "time": {"dt": dt, "end": 1.0}, "initial": {"kind": "array"},
          # strict fixed steps: this measures the conversion at the requested c, unsplit
          "segregation": {"k_s": k_s, "mean": "x-neighbours", "substeps": "off"}, "rates": {"conversion": conversion}}
    sim = grainca.Simulation(sc, lattice=lattice)
    sim.run(steps=n1)
    z1 = np.argmax(sim.lattice[:, cols] != 1.0, axis=0)
    sim.run(steps=n2 - n1)
    z2 = np.argmax(sim.lattice[:, cols] != 1.0, axis=0)
    return _columns_estimate((z2 - z1) / (n2 - n1) / cells_per_step)


@pytest.mark.parametrize("size", [2.0, 0.5], ids=["large", "small"])
@pytest.mark.parametrize("c", [0.1, 1.0])
def test_intruder_velocity_calibrated_within_2_percent(c, size):
    ratio, se = intruder_velocity(c, "calibrated", size, 1.0)
    assert se <= 0.02 / 4
    assert abs(ratio - 1.0) < 0.02


@pytest.mark.parametrize("c", [0.1, 1.0])
def test_intruder_velocity_literal_overshoots_by_2_over_2_minus_c(c):
    bias = 2.0 / (2.0 - c)
    ratio, se = intruder_velocity(c, "literal", 2.0, bias)
    assert se <= 0.02 / 4 or se == 0.0  # p = 1 at c = 1 is deterministic
    assert abs(ratio / bias - 1.0) < 0.02


# -- segregation: flux in a homogeneous mixture --------------------------------

def bulk_flux_of_smalls(c0, conversion, nz=100, nx=2000, seed=7, t0=0.1, t1=0.9):
    """Downward volume flux of smalls through the mid-plane (H per unit time).

    Sizes 1 and 2, 50 % small, homogeneous random start. Walls are closed, so the
    change of the small volume below the mid-plane is the flux through it; the
    shocks from the walls travel at 1/3 (continuum) and stay 0.2 H away from the
    mid-plane until t1 = 0.9, so the mid-plane sees the bulk until then.
    c0 = k_s |gdot| dt / dz.
    """
    dz = 1.0 / nz
    sc = {"lattice": {"nz": nz, "nx": nx, "seed": seed}, "time": {"dt": c0 * dz, "end": 1.0},
          "initial": {"kind": "bidisperse", "small": 1.0, "large": 2.0, "fraction_small": 0.5},
          "segregation": {"k_s": 1.0, "substeps": "off"}, "rates": {"conversion": conversion}}  # unsplit, as above
    sim = grainca.Simulation(sc)
    below = lambda: (sim.lattice[: nz // 2] == 1.0).sum(axis=0) * dz  # noqa: E731
    sim.run(until=t0)
    b0, tt0 = below(), sim.time
    sim.run(until=t1)
    b1, tt1 = below(), sim.time
    return (b1 - b0) / (tt1 - tt0)


PHI = 0.5
CONTINUUM_FLUX = -PHI * (1.0 / (PHI * 1.0 + (1 - PHI) * 2.0) - 1.0)  # 1/6, downward


def test_bulk_flux_of_smalls_calibrated_within_3_percent_at_c0_half():
    # Columns are coupled only through the row means, which fluctuate by O(1/sqrt(nx)),
    # so the column spread gives the standard error.
    ratio, se = _columns_estimate(bulk_flux_of_smalls(0.5, "calibrated") / CONTINUUM_FLUX)
    assert se <= 0.03 / 4
    assert abs(ratio - 1.0) < 0.03


def test_bulk_flux_literal_own_row_means_is_biased():
    # The paper's conversion and own-row means overshoot at c0 = 0.5 (measured 9 %);
    # the assertion is only that the bias is there and far outside the calibrated band.
    ratio, se = _columns_estimate(bulk_flux_of_smalls(0.5, "literal") / CONTINUUM_FLUX)
    assert se <= 0.03 / 4
    assert ratio - 1.0 > 0.05


# -- closed comminution ------------------------------------------------------

def test_closed_comminution_reaches_alpha_199_over_three_seeds():
    # The paper (figure 3, scenes/paper/fig03_break.toml): N_z = 1, N_x = 1e6, alpha_i = -2, beta = 0.05, k_b = 1, dt = 0.05.
    # One seed at 1e6 scatters by about 0.017 (measured over seeds 1-3), so the mean of
    # three has se ~ 0.01 and the band 1.99 +- 0.03 is three of those.
    alphas = []
    for seed in (1, 2, 3):
        sc = {"lattice": {"nz": 1, "nx": 10**6, "seed": seed}, "time": {"dt": 0.05, "end": 1000.0},
              "initial": {"kind": "powerlaw", "alpha": -2.0}, "comminution": {"k_b": 1.0, "beta": 0.05}}
        sim = grainca.Simulation(sc)
        sim.run()
        assert sim.absorbing(), "closed comminution must reach its absorbing state"
        assert sim.time < 1000.0
        alphas.append(analysis.fractal_dimension(sim.lattice, 1e-4, 1e-1, 31).alpha)
    assert abs(np.mean(alphas) - 1.99) <= 0.03, alphas


def test_event_and_dense_draw_layouts_have_the_same_law():
    # segregation.draws = "auto" thins candidates drawn at a bound p_B to the exact p(c)
    # (docs/model.md, "Segregation by events"); "dense" draws one word per pair. Both
    # give every pair probability p(c), so the number of swaps and the sorting they do
    # must agree in distribution. 24 seeds per layout on 20 x 400 cells (a polydisperse
    # mixture, k_s dt/dz = 0.02: every pair-row drawn by events) for 40 steps; the
    # statistics: total swaps, and the rise of the top five rows' mean over the bottom
    # five's. Each layout's mean has a standard error from its seeds; the layouts must
    # agree to 4 combined standard errors (a false alarm about 1 in 16000 per statistic),
    # while a thinning wrong by a factor 1.1 would be about 9 combined standard errors off
    # (measured: 668 +- 5 swaps with events, 674 +- 5 dense; seed spread 4 % of the mean).
    def run(draws, seed):
        sim = grainca.Simulation({"lattice": {"nz": 20, "nx": 400, "seed": seed}, "time": {"dt": 0.001, "end": 1.0},
                                  "initial": {"kind": "powerlaw", "alpha": -2.0},
                                  "segregation": {"k_s": 1.0, "draws": draws}}, threads=1)
        sim.run(steps=40)
        m = sim.row_mean()
        return sim.segregation_swaps, m[-5:].mean() - m[:5].mean()

    stats = {d: np.array([run(d, seed) for seed in range(100, 124)]) for d in ("auto", "dense")}
    for k, name in ((0, "swaps"), (1, "rise of the top rows' mean")):
        a, b = stats["auto"][:, k], stats["dense"][:, k]
        se = np.hypot(a.std(ddof=1), b.std(ddof=1)) / np.sqrt(a.size)
        assert abs(a.mean() - b.mean()) <= 4 * se, (name, a.mean(), b.mean(), se)
    assert stats["auto"][:, 0].min() > 0 and stats["auto"][:, 1].mean() > 4 * se
    # and they are different draws: the lattices differ
    assert not np.array_equal(stats["auto"], stats["dense"])
