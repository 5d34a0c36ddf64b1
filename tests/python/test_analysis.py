"""Tests for grainca.analysis (pure numpy/scipy; no compiled engine needed).

Statistical tolerances are derived, not tuned: each comment says where the
standard error comes from.  All samples use fixed seeds, so a failure is
reproducible; the tolerances are set so that a correct implementation fails
with a probability of order 1e-4 per assertion (4 standard errors) for a
random seed.

Power-law samples: if U is uniform on (0, 1] then s = U**(1/beta) has
F(s) = s**beta on (0, 1], i.e. a grading of fractal dimension alpha = 3 - beta.
"""


import numpy as np
import pytest
from scipy import stats

# The installed package (tools/setup.sh), like every other test module: putting the
# source tree on sys.path would hand it, without its compiled engine, to the worker
# processes other tests spawn.
from grainca import analysis


N_SAMPLES = 10**6


def power_law_sample(rng, alpha, size):
    # 1 - random() lies in (0, 1], so no cell is exactly 0 (which is invalid).
    return (1.0 - rng.random(size)) ** (1.0 / (3.0 - alpha))


def grading_slope_se(beta, sizes, n_cells):
    """Sampling s.e. of the least-squares slope of ln F_hat on ln s.

    Analytic, from the binomial variance of the empirical CDF: for a sample of
    N cells with true CDF F, Cov[F_hat(s_i), F_hat(s_j)] = (F(min) - F_i F_j)/N,
    so by the delta method Cov[ln F_hat_i, ln F_hat_j] = (1/F(max(s_i, s_j)) - 1)/N.
    The fitted slope is the linear functional w . ln F_hat with
    w = (x - mean x) / sum (x - mean x)**2, x = ln s, hence Var = w^T C w.
    The correlation between sizes matters (it roughly doubles the s.e.
    compared with treating the points as independent).

    Checked once while developing against a 200-seed Monte Carlo at N = 10**6
    on the ranges used below: MC sd / this value = 1.03, 1.04, 0.96, 1.01 for
    alpha = -2, 0, 2, 2.5 (the MC sd itself is uncertain by ~5%), and the MC
    mean of alpha_hat - alpha was below 0.3 s.e. (delta-method bias, of order
    1/(N F(smin)), is negligible).
    """
    F = np.minimum(sizes**beta, 1.0)
    x = np.log(sizes)
    w = (x - x.mean()) / np.sum((x - x.mean()) ** 2)
    cov = (1.0 / np.maximum.outer(F, F) - 1.0) / n_cells
    return float(np.sqrt(w @ cov @ w))


# ---------------------------------------------------------------------------
# log_sizes
# ---------------------------------------------------------------------------


def test_log_sizes_endpoints_and_spacing():
    s = analysis.log_sizes(1e-4, 1e-1, 31)
    assert s.shape == (31,)
    assert s[0] == 1e-4 and s[-1] == 1e-1
    np.testing.assert_allclose(np.diff(np.log10(s)), 0.1, rtol=1e-12)


# ---------------------------------------------------------------------------
# grading
# ---------------------------------------------------------------------------


def test_grading_exact_small_case():
    # Hand count of cells <= s among {3, 1, 2, 2}: ties at s count as <= s.
    cells = np.array([3.0, 1.0, 2.0, 2.0])
    sizes = np.array([0.5, 1.0, 1.5, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(
        analysis.grading(cells, sizes), [0.0, 0.25, 0.25, 0.75, 1.0, 1.0]
    )
    # sizes need not be sorted.
    np.testing.assert_array_equal(analysis.grading(cells, [2.0, 0.5]), [0.75, 0.0])


def test_grading_per_row_shape_and_values():
    lattice = np.array([[1.0, 2.0, 3.0, 4.0], [4.0, 4.0, 4.0, 4.0], [0.5, 9.0, 0.5, 9.0]])
    F = analysis.grading(lattice, [2.5, 4.0])
    assert F.shape == (3, 2)
    np.testing.assert_array_equal(F, [[0.5, 1.0], [0.0, 1.0], [0.5, 0.5]])


def test_grading_monotone_and_matches_brute_force():
    rng = np.random.default_rng(11)
    lattice = rng.lognormal(mean=-5.0, sigma=1.0, size=(7, 300))
    sizes = analysis.log_sizes(1e-4, 1e-1, 31)
    F = analysis.grading(lattice, sizes)
    assert F.shape == (7, 31)
    assert np.all(np.diff(F, axis=1) >= 0)
    assert np.all((F >= 0) & (F <= 1))
    brute = (lattice[:, :, None] <= sizes[None, None, :]).mean(axis=1)
    np.testing.assert_array_equal(F, brute)
    np.testing.assert_array_equal(analysis.grading(lattice[3], sizes), brute[3])


def test_row_mean():
    lattice = np.array([[1.0, 3.0], [2.0, 2.0], [0.5, 0.25]])
    np.testing.assert_allclose(analysis.row_mean(lattice), [2.0, 2.0, 0.375])


# ---------------------------------------------------------------------------
# number_curve
# ---------------------------------------------------------------------------


def test_number_curve_exact_small_case():
    # Weights 1/1**3 = 1 and 1/2**3 = 1/8, total 9/8.
    cells = np.array([2.0, 1.0])
    curve = analysis.number_curve(cells, [0.5, 1.0, 1.5, 2.0])
    np.testing.assert_allclose(curve, [1.0, 1.0 / 9.0, 1.0 / 9.0, 0.0], rtol=1e-15)
    lattice = np.array([[2.0, 1.0], [1.0, 1.0]])
    curve2 = analysis.number_curve(lattice, [0.5, 1.0, 1.5, 2.0])
    assert curve2.shape == (2, 4)
    np.testing.assert_allclose(curve2, [[1.0, 1 / 9, 1 / 9, 0.0], [1.0, 0.0, 0.0, 0.0]])


def test_number_curve_tiny_sizes_do_not_overflow():
    # 1/s**3 overflows float64 for these sizes; the ratio is still (1/10)**3.
    cells = np.array([1e-120, 1e-119])
    curve = analysis.number_curve(cells, [5e-120])
    np.testing.assert_allclose(curve, [1e-3 / (1.0 + 1e-3)], rtol=1e-12)


@pytest.mark.parametrize(
    "alpha, smin, smax, seed",
    [(2.5, 1e-4, 1e-1, 101), (2.0, 1e-3, 1e-1, 102)],
)
def test_number_curve_slope_is_minus_alpha(alpha, smin, smax, seed):
    sizes = analysis.log_sizes(smin, smax, 31)
    rng = np.random.default_rng(seed)
    cells = power_law_sample(rng, alpha, N_SAMPLES)
    curve = analysis.number_curve(cells, sizes)
    slope = stats.linregress(np.log(sizes), np.log(curve)).slope

    # Tolerance = |deterministic bias| + 4 sampling s.e., both analytic.
    # With density beta c**(beta-1) on (0, 1], beta = 3 - alpha:
    #   m1(s) = E[c**-3; c > s] = beta (s**-alpha - 1) / alpha
    #   m2(s) = E[c**-6; c > s] = beta (s**-(3+alpha) - 1) / (3 + alpha).
    # Bias: the expected curve is proportional to s**-alpha - 1, not s**-alpha
    # (the grains stop at s = 1), so its fitted slope differs slightly from
    # -alpha.  Sampling: S(s) = sum_{c > s} c**-3 has
    # Cov[S_i, S_j] = N (m2(max(s_i, s_j)) - m1_i m1_j), so by the delta method
    # Cov[ln S_i, ln S_j] = (m2(max)/(m1_i m1_j) - 1)/N, and Var(slope) = w^T C w
    # as for the grading.  The normalising total is a common factor (a constant
    # shift of ln S) and drops out of the slope.  Checked once against a
    # 300-seed Monte Carlo: MC sd / analytic = 0.98 (alpha=2) and 1.02 (2.5).
    beta = 3.0 - alpha
    m1 = beta * (sizes**-alpha - 1.0) / alpha
    s_max = np.maximum.outer(sizes, sizes)
    m2 = beta * (s_max ** -(3.0 + alpha) - 1.0) / (3.0 + alpha)
    cov = (m2 / np.outer(m1, m1) - 1.0) / N_SAMPLES
    x = np.log(sizes)
    w = (x - x.mean()) / np.sum((x - x.mean()) ** 2)
    se = float(np.sqrt(w @ cov @ w))
    bias = stats.linregress(x, np.log(m1)).slope + alpha
    tol = abs(bias) + 4.0 * se
    assert tol < 0.02, f"test not meaningful: tolerance {tol:.4f}"
    assert abs(slope + alpha) < tol, (slope, alpha, tol)
    assert np.all(np.diff(curve) <= 0) and curve.max() <= 1.0 and curve.min() >= 0.0


# ---------------------------------------------------------------------------
# fractal_dimension
# ---------------------------------------------------------------------------


# Fit ranges: F(s) = s**(3 - alpha) is only populated where N F(s) >> 1, so a
# single range cannot serve alpha = -2 (F = s**5) and alpha = 2.5 (F = s**0.5).
# alpha = 2.5 uses the paper's default [1e-4, 1e-1]; for the others smin is
# where F = 1e-3 (alpha = 2) or near the s.e.-minimising F ~ 0.13-0.17
# (alpha = 0, -2), and smax = 1 is the top of the distribution (F(1) = 1
# exactly, so no saturation bias).  Meaningfulness bound: 4 s.e. < 0.02,
# except alpha = -2, where even maximum likelihood on 10**6 cells has
# 4 s.e. = 4 beta / sqrt(N) = 0.020 and the least-squares CDF fit is ~1.3x
# less efficient (4 s.e. = 0.026), so the bound there is 0.03.
@pytest.mark.parametrize(
    "alpha, smin, smax, bound, seed",
    [
        (-2.0, 0.7, 1.0, 0.03, 1),
        (0.0, 0.5, 1.0, 0.02, 2),
        (2.0, 1e-3, 1.0, 0.02, 3),
        (2.5, 1e-4, 1e-1, 0.02, 4),
    ],
)
def test_fractal_dimension_recovers_sampled_power_law(alpha, smin, smax, bound, seed):
    rng = np.random.default_rng(seed)
    cells = power_law_sample(rng, alpha, N_SAMPLES)
    fit = analysis.fractal_dimension(cells, smin=smin, smax=smax, n=31)
    se = grading_slope_se(3.0 - alpha, analysis.log_sizes(smin, smax, 31), N_SAMPLES)
    assert 4.0 * se < bound, f"test not meaningful: 4 s.e. = {4 * se:.4f}"
    assert abs(fit.alpha - alpha) < 4.0 * se, (fit.alpha, alpha, se)
    assert fit.n_points == 31
    assert fit.slope == pytest.approx(3.0 - fit.alpha, abs=1e-12)
    assert fit.rvalue > 0.999
    assert np.isfinite(fit.alpha_stderr) and fit.alpha_stderr >= 0


def test_fractal_dimension_pools_2d_and_result_is_frozen():
    rng = np.random.default_rng(5)
    lattice = power_law_sample(rng, 2.5, (50, 400))
    fit2d = analysis.fractal_dimension(lattice)
    fit1d = analysis.fractal_dimension(lattice.ravel())
    assert fit2d == fit1d
    with pytest.raises(AttributeError):
        fit2d.alpha = 0.0


def test_fractal_dimension_window_separates_two_halves():
    # Columns [N_x/4, 3N_x/4) hold alpha_in, the rest (which wraps around
    # j = 0) holds alpha_out, so window (0, N_x/2) also exercises periodicity.
    n_z, n_x = 100, 4000
    alpha_in, alpha_out = 2.5, 2.0
    smin, smax = 1e-2, 1.0
    rng = np.random.default_rng(21)
    lattice = power_law_sample(rng, alpha_out, (n_z, n_x))
    inner = slice(n_x // 4, 3 * n_x // 4)
    lattice[:, inner] = power_law_sample(rng, alpha_in, (n_z, n_x // 2))

    sizes = analysis.log_sizes(smin, smax, 31)
    n_half = n_z * n_x // 2
    # Same analytic s.e. as above with N = cells in the window (2e5).
    tol_in = 4.0 * grading_slope_se(3.0 - alpha_in, sizes, n_half)
    tol_out = 4.0 * grading_slope_se(3.0 - alpha_out, sizes, n_half)
    assert max(tol_in, tol_out) < 0.02, (tol_in, tol_out)

    fit_in = analysis.fractal_dimension(lattice, smin, smax, window=(n_x // 2, n_x // 2))
    fit_out = analysis.fractal_dimension(lattice, smin, smax, window=(0, n_x // 2))
    assert abs(fit_in.alpha - alpha_in) < tol_in, fit_in
    assert abs(fit_out.alpha - alpha_out) < tol_out, fit_out

    # The pooled lattice is a 50/50 mixture, F = (s**0.5 + s)/2, whose fitted
    # alpha lies strictly between the two.
    fit_all = analysis.fractal_dimension(lattice, smin, smax)
    assert alpha_out + tol_out < fit_all.alpha < alpha_in - tol_in
    # A full-width window is the whole lattice.
    assert analysis.fractal_dimension(lattice, smin, smax, window=(7, n_x)) == fit_all


def test_fractal_dimension_window_indices_odd_and_even():
    # The windowed fit must equal the fit of the explicitly selected columns
    # (the grading does not depend on cell order).  Row of 10:
    # window (1, 3) -> columns {0, 1, 2} (centred on a);
    # window (0, 4) -> columns {-2, -1, 0, 1} = {8, 9, 0, 1} (wraps, extra cell below a);
    # window (9, 3) -> columns {8, 9, 0}.
    rng = np.random.default_rng(9)
    # All cells below 10**-2.5, so at least 16 of the 31 sizes have F > 0.
    row = 1e-3 * 10.0 ** rng.uniform(0.0, 0.5, 10)
    lattice = np.vstack([row, row[::-1]])

    def fit(cells, window=None):
        return analysis.fractal_dimension(cells, smin=1e-3, smax=1e-2, n=31, window=window)

    assert fit(row, (1, 3)) == fit(row[[0, 1, 2]])
    assert fit(row, (0, 4)) == fit(row[[8, 9, 0, 1]])
    assert fit(row, (9, 3)) == fit(row[[8, 9, 0]])
    assert fit(row, (0, 4)) != fit(row[[9, 0, 1, 2]])
    # 2-D: the window is along the last axis, applied to every row.
    assert fit(lattice, (0, 4)) == fit(lattice[:, [8, 9, 0, 1]])


def test_fractal_dimension_drops_empty_sizes_and_needs_three_points():
    sizes = analysis.log_sizes(1e-4, 1e-1, 31)
    rng = np.random.default_rng(8)
    cells = rng.uniform(1e-2, 2e-1, 1000)
    fit = analysis.fractal_dimension(cells)
    assert fit.n_points == int(np.sum(sizes >= cells.min()))
    assert 3 <= fit.n_points < 31
    with pytest.raises(ValueError, match="at least 3"):
        analysis.fractal_dimension(np.full(100, 0.09))


# ---------------------------------------------------------------------------
# lognormal_fit
# ---------------------------------------------------------------------------


def test_lognormal_fit_recovers_parameters_and_passes_ks():
    mu, sigma, n = np.log(2e-3), 0.6, 5 * 10**5
    rng = np.random.default_rng(31)
    cells = rng.lognormal(mean=mu, sigma=sigma, size=n)
    fit = analysis.lognormal_fit(cells)
    assert fit.n == n
    # Maximum-likelihood s.e.: mean of ln s has sd sigma/sqrt(N); the ddof=0
    # sd of a normal sample has asymptotic sd sigma/sqrt(2N).
    assert abs(fit.mu - mu) < 4.0 * sigma / np.sqrt(n)
    assert abs(fit.sigma - sigma) < 4.0 * sigma / np.sqrt(2.0 * n)
    # Under the null with fitted parameters the KS statistic is stochastically
    # smaller than with known ones (Lilliefors), so the reported p-value is
    # stochastically larger than uniform: P(p < 1e-3) <= 1e-3.
    assert fit.p_value > 1e-3, fit
    # The KS distance of a correct fit is O(1/sqrt(N)) (here ~1e-3).
    assert fit.ks_statistic < 5.0 / np.sqrt(n)
    # cdf is the paper's F_LN = 0.5 erfc(-(ln s - mu)/(sigma sqrt 2)).
    s = np.array([1e-4, 2e-3, 1e-2])
    np.testing.assert_allclose(
        fit.cdf(s), stats.norm.cdf(np.log(s), fit.mu, fit.sigma), rtol=1e-12
    )


def test_lognormal_fit_ks_statistic_definition_and_pooling():
    rng = np.random.default_rng(32)
    lattice = rng.lognormal(-6.0, 1.2, size=(4, 25))
    fit = analysis.lognormal_fit(lattice)
    x = np.sort(np.log(lattice.ravel()))
    assert fit.mu == pytest.approx(x.mean(), rel=1e-12)
    assert fit.sigma == pytest.approx(x.std(ddof=0), rel=1e-12)
    cdf = stats.norm.cdf(x, fit.mu, fit.sigma)
    i = np.arange(1, x.size + 1)
    d = max(np.max(i / x.size - cdf), np.max(cdf - (i - 1) / x.size))
    assert fit.ks_statistic == pytest.approx(d, rel=1e-12)
    assert fit.n == 100


def test_lognormal_fit_rejects_power_law():
    # For alpha = 2.5, ln s = 2 ln U = -2 E with E ~ Exp(1): mean -2, sd 2.
    # Its CDF exp(x/2) differs from norm(-2, 2) by D_inf = Phi(-1) = 0.159 at
    # x = 0, so sqrt(N) D ~ 50 for N = 1e5 and the Kolmogorov tail
    # 2 exp(-2 * 50**2) is far below 1e-6 (it stays so down to N ~ 500).
    rng = np.random.default_rng(33)
    cells = power_law_sample(rng, 2.5, 10**5)
    fit = analysis.lognormal_fit(cells)
    assert fit.p_value < 1e-6
    assert abs(fit.ks_statistic - 0.1587) < 5.0 / np.sqrt(cells.size)


# ---------------------------------------------------------------------------
# steady_state_time
# ---------------------------------------------------------------------------


def test_steady_state_time_exponential_relaxation():
    tau, rtol, dt = 2.0, 0.01, 0.01
    t = np.arange(0.0, 20 * tau + dt / 2, dt)
    series = 1.0 - np.exp(-t / tau)
    t_ss = analysis.steady_state_time(t, series, rtol=rtol)
    # |series - final| = exp(-t/tau) - exp(-T/tau) <= rtol * final gives
    # t* = -tau ln(rtol * final + exp(-T/tau)) = tau ln(1/rtol) + O(tau e^-20 / rtol);
    # the answer is the first sample at or after t*, so within one spacing.
    assert abs(t_ss - tau * np.log(1.0 / rtol)) <= dt
    assert t_ss >= tau * np.log(1.0 / rtol) - 1e-6

    # 2-D: every component must settle, so the slower one decides.
    series2 = np.column_stack([1.0 - np.exp(-t / 1.0), 1.0 - np.exp(-t / tau)])
    assert analysis.steady_state_time(t, series2, rtol=rtol) == t_ss


def test_steady_state_time_edge_cases():
    t = np.arange(7.0)
    # Leaves the band at t = 3 and returns: the last excursion decides.
    assert analysis.steady_state_time(t, [0, 1, 1, 5, 1, 1, 1]) == 4.0
    # Always settled: the first sample.
    assert analysis.steady_state_time(t, np.full(7, 3.0)) == 0.0
    # A ramp is within 1% of its final value only at the final sample.
    assert np.isnan(analysis.steady_state_time(t, t + 1.0))
    # Only the last sample is in the band -> nan; the one before -> its time.
    assert np.isnan(analysis.steady_state_time(t, [0, 0, 0, 0, 0, 0, 1]))
    assert analysis.steady_state_time(t, [0, 0, 0, 0, 0, 1, 1]) == 5.0


# ---------------------------------------------------------------------------
# Input validation
# ---------------------------------------------------------------------------


SIZES = np.array([0.1, 0.2])


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: analysis.grading([1.0, -1.0], SIZES), "cells"),
        (lambda: analysis.grading([1.0, 0.0], SIZES), "cells"),
        (lambda: analysis.grading([1.0, np.nan], SIZES), "cells"),
        (lambda: analysis.grading([1.0, np.inf], SIZES), "cells"),
        (lambda: analysis.grading([], SIZES), "cells"),
        (lambda: analysis.grading(np.ones((2, 0)), SIZES), "cells"),
        (lambda: analysis.grading(np.ones((2, 2, 2)), SIZES), "cells"),
        (lambda: analysis.grading([1.0], [0.0, 1.0]), "sizes"),
        (lambda: analysis.grading([1.0], [np.nan]), "sizes"),
        (lambda: analysis.grading([1.0], []), "sizes"),
        (lambda: analysis.number_curve([1.0, -2.0], SIZES), "cells"),
        (lambda: analysis.number_curve([1.0], [-1.0]), "sizes"),
        (lambda: analysis.row_mean([1.0, 2.0]), "lattice"),
        (lambda: analysis.row_mean([[1.0, -2.0]]), "lattice"),
        (lambda: analysis.log_sizes(1e-1, 1e-4), "smin"),
        (lambda: analysis.log_sizes(1e-2, 1e-2), "smin"),
        (lambda: analysis.log_sizes(0.0, 1e-1), "smin"),
        (lambda: analysis.log_sizes(1e-4, np.inf), "smax"),
        (lambda: analysis.log_sizes(1e-4, 1e-1, 1), r"\bn\b"),
        (lambda: analysis.log_sizes(1e-4, 1e-1, 2.5), r"\bn\b"),
        (lambda: analysis.fractal_dimension(np.ones(10), smin=1.0, smax=0.5), "smin"),
        (lambda: analysis.fractal_dimension(np.ones(10), window=(5, 0)), "window"),
        (lambda: analysis.fractal_dimension(np.ones(10), window=(5, 11)), "window"),
        (lambda: analysis.fractal_dimension(np.ones(10), window=(-1, 4)), "window"),
        (lambda: analysis.fractal_dimension(np.ones(10), window=(10, 4)), "window"),
        (lambda: analysis.fractal_dimension(np.ones(10), window=(1.5, 4)), "window"),
        (lambda: analysis.fractal_dimension(np.ones(10), window=(1, 2, 3)), "window"),
        (lambda: analysis.fractal_dimension(np.ones(10), window=3), "window"),
        (lambda: analysis.fractal_dimension([np.nan, 1.0]), "cells"),
        (lambda: analysis.lognormal_fit(np.full(10, 0.01)), "cells"),
        (lambda: analysis.lognormal_fit([]), "cells"),
        (lambda: analysis.lognormal_fit([0.1, -0.1]), "cells"),
        (lambda: analysis.steady_state_time([0.0, 1.0, 1.0], [1.0, 2.0, 3.0]), r"\bt\b"),
        (lambda: analysis.steady_state_time([0.0], [1.0]), r"\bt\b"),
        (lambda: analysis.steady_state_time([0.0, np.nan], [1.0, 2.0]), r"\bt\b"),
        (lambda: analysis.steady_state_time([0.0, 1.0], [1.0, 2.0, 3.0]), "series"),
        (lambda: analysis.steady_state_time([0.0, 1.0], [1.0, np.inf]), "series"),
        (lambda: analysis.steady_state_time([0.0, 1.0], np.ones((2, 2, 2))), "series"),
        (lambda: analysis.steady_state_time([0.0, 1.0], [1.0, 2.0], rtol=0.0), "rtol"),
        (lambda: analysis.steady_state_time([0.0, 1.0], [1.0, 2.0], rtol=-1.0), "rtol"),
    ],
)
def test_bad_inputs_raise_value_error_naming_argument(call, name):
    with pytest.raises(ValueError, match=name):
        call()
