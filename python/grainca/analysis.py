"""Post-processing of grainca lattices: gradings, fractal and log-normal fits.

The lattice is a float64 array ``s`` of shape ``(N_z, N_x)``: row ``i`` is the
height ``z`` (``i = 0`` at the bottom) and column ``j`` the periodic internal
coordinate ``x``.  Every cell holds a single grainsize ``s > 0`` and represents
the same volume of material, so the volume-based grading of a row is simply the
empirical CDF of its cells, ``F_i(s) = #{j : s[i, j] <= s} / N_x``.  This is
the grading used throughout Marks & Einav; the number-based curve, the fractal
dimension and the log-normal comparison below are all derived from it.

Only numpy and scipy are used, and all fitting is delegated to scipy.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass

import numpy as np
from scipy import special, stats

__all__ = [
    "FractalFit",
    "LognormalFit",
    "log_sizes",
    "grading",
    "row_mean",
    "number_curve",
    "fractal_dimension",
    "lognormal_fit",
    "steady_state_time",
]


# ---------------------------------------------------------------------------
# Result containers
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class FractalFit:
    """Least-squares power-law fit of a volume grading, ``F(s) ~ s**(3 - alpha)``.

    Attributes
    ----------
    alpha : float
        Fractal dimension, ``3 - slope``.
    alpha_stderr : float
        Standard error of ``alpha`` as reported by :func:`scipy.stats.linregress`
        (equal to the slope's).  It treats the points of the curve as
        independent, which they are not (a cumulative curve is strongly
        correlated from point to point), so it measures the straightness of the
        curve rather than the sampling error of ``alpha``.
    slope : float
        Slope of ``ln F`` against ``ln s``.
    intercept : float
        Intercept of the same fit, i.e. ``ln F`` extrapolated to ``s = 1`` in
        the size units of the lattice.
    rvalue : float
        Pearson correlation coefficient of the fit.
    n_points : int
        Number of sizes actually used (sizes with ``F == 0`` are dropped).
    """

    alpha: float
    alpha_stderr: float
    slope: float
    intercept: float
    rvalue: float
    n_points: int


@dataclass(frozen=True)
class LognormalFit:
    """Maximum-likelihood log-normal fit of a grading and its KS test.

    The fitted curve is the paper's cumulative log-normal
    ``F_LN(s) = 0.5 * erfc(-(ln s - mu) / (sigma * sqrt(2)))``.

    Attributes
    ----------
    mu : float
        Mean of ``ln s``.
    sigma : float
        Standard deviation of ``ln s`` (maximum likelihood, ``ddof=0``).
    ks_statistic : float
        Kolmogorov-Smirnov distance between the sample and ``F_LN``.
    p_value : float
        KS p-value.  Optimistic (too large), because ``mu`` and ``sigma`` were
        fitted to the same sample (the Lilliefors problem); this is how the
        paper quotes it.
    n : int
        Number of cells in the sample.
    """

    mu: float
    sigma: float
    ks_statistic: float
    p_value: float
    n: int

    def cdf(self, s):
        """Evaluate the fitted ``F_LN`` at sizes ``s`` (array-like, ``s > 0``).

        Parameters
        ----------
        s : array_like
            Grainsizes at which to evaluate the cumulative log-normal.

        Returns
        -------
        numpy.ndarray or float
            ``0.5 * erfc(-(ln s - mu) / (sigma * sqrt(2)))``.
        """
        s = _as_sizes(s, "s", allow_scalar=True)
        return 0.5 * special.erfc(-(np.log(s) - self.mu) / (self.sigma * np.sqrt(2.0)))


# ---------------------------------------------------------------------------
# Validation helpers
# ---------------------------------------------------------------------------


def _finite_positive(arr, name, what, positive_hint=""):
    """``arr`` after checking every entry is finite and > 0 (the messages name ``what``)."""
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must contain only finite {what}")
    if not np.all(arr > 0):
        raise ValueError(f"{name} must contain only positive {what}{positive_hint}")
    return arr


def _as_cells(cells, name="cells", ndims=(1, 2)):
    """Return ``cells`` as a float64 array after checking it is a usable lattice."""
    arr = np.asarray(cells, dtype=np.float64)
    if arr.ndim not in ndims:
        dims = " or ".join(f"{d}-D" for d in ndims)
        raise ValueError(f"{name} must be a {dims} array, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} must not be empty (shape {arr.shape})")
    return _finite_positive(arr, name, "grainsizes", " (s > 0)")


def _as_sizes(sizes, name="sizes", allow_scalar=False):
    """Return the sizes at which a curve is evaluated, checked to be finite and > 0."""
    arr = np.asarray(sizes, dtype=np.float64)
    if arr.ndim != 1 and not (allow_scalar and arr.ndim == 0):
        raise ValueError(f"{name} must be a 1-D array, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} must not be empty")
    return _finite_positive(arr, name, "values")


def _as_positive_float(value, name):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be finite and positive, got {value!r}")
    return v


def _window_columns(window, n_cols):
    """Column indices of a periodic window ``(a, L)`` on a row of ``n_cols`` cells."""
    try:
        a, length = window
    except (TypeError, ValueError):
        raise ValueError(f"window must be a pair (a, L), got {window!r}") from None
    try:
        a = operator.index(a)
        length = operator.index(length)
    except TypeError:
        raise ValueError(f"window entries (a, L) must be integers, got {window!r}") from None
    if not 0 <= a < n_cols:
        raise ValueError(f"window centre a={a} must lie in [0, {n_cols}) (the last axis of cells)")
    if not 1 <= length <= n_cols:
        raise ValueError(f"window length L={length} must lie in [1, {n_cols}] (the last axis of cells)")
    # Start at a - L//2 so that an odd window is centred exactly on a and an
    # even one has its extra cell below a; the modulo makes it periodic in x.
    return (a - length // 2 + np.arange(length)) % n_cols


# ---------------------------------------------------------------------------
# Gradings
# ---------------------------------------------------------------------------


def log_sizes(smin=1e-4, smax=1e-1, n=31):
    """Log-spaced grainsizes.

    Parameters
    ----------
    smin : float, optional
        Smallest size, finite and ``> 0``.
    smax : float, optional
        Largest size, finite and ``> smin``.
    n : int, optional
        Number of sizes, ``>= 2``; both ends are included.

    Returns
    -------
    numpy.ndarray
        ``n`` sizes from ``smin`` to ``smax``, evenly spaced in ``log s``.
    """
    smin = _as_positive_float(smin, "smin")
    smax = _as_positive_float(smax, "smax")
    if smin >= smax:
        raise ValueError(f"smin must be smaller than smax, got smin={smin!r}, smax={smax!r}")
    try:
        n_int = operator.index(n)
    except TypeError:
        raise ValueError(f"n must be an integer, got {n!r}") from None
    if n_int < 2:
        raise ValueError(f"n must be at least 2, got {n_int}")
    sizes = np.logspace(np.log10(smin), np.log10(smax), n_int)
    # logspace goes through 10**log10(x), which need not round-trip; pin the
    # ends so that F(smax) really counts cells equal to smax.
    sizes[0], sizes[-1] = smin, smax
    return sizes


def grading(cells, sizes):
    """Volume-based grading ``F(s)``: fraction of cells with size ``<= s``.

    Parameters
    ----------
    cells : array_like
        Grainsizes, 1-D (one row) or 2-D ``(N_z, N_x)`` (each row separately).
        All must be finite and positive.
    sizes : array_like
        1-D array of sizes ``> 0`` at which ``F`` is evaluated (any order).

    Returns
    -------
    numpy.ndarray
        Shape ``(len(sizes),)`` for 1-D ``cells``, ``(N_z, len(sizes))`` for 2-D.

    Notes
    -----
    Costs ``O(N log N)`` per row (one sort, then a binary search per size), so
    it is usable on rows of ``10**6`` cells.
    """
    cells = _as_cells(cells)
    sizes = _as_sizes(sizes)
    if cells.ndim == 1:
        ordered = np.sort(cells)
        return np.searchsorted(ordered, sizes, side="right") / ordered.size
    ordered = np.sort(cells, axis=1)
    n_x = ordered.shape[1]
    out = np.empty((ordered.shape[0], sizes.size))
    # searchsorted has no axis argument; one call per row keeps it O(N log N)
    # without materialising an (N_z, N_x, len(sizes)) comparison.
    for i, row in enumerate(ordered):
        out[i] = np.searchsorted(row, sizes, side="right")
    out /= n_x
    return out


def row_mean(lattice):
    """Mean grainsize of each row.

    Parameters
    ----------
    lattice : array_like
        2-D array ``(N_z, N_x)`` of finite, positive grainsizes.

    Returns
    -------
    numpy.ndarray
        Shape ``(N_z,)``; entry ``i`` is the mean of ``lattice[i, :]``.
    """
    lattice = _as_cells(lattice, "lattice", ndims=(2,))
    return lattice.mean(axis=1)


def _number_curve_1d(cells, sizes):
    ordered = np.sort(cells)
    # Weights are scaled by the smallest cell so they lie in (0, 1]: 1/s**3
    # itself overflows for s below ~1e-103, and the scale cancels in the
    # normalisation anyway.
    weights = (ordered[0] / ordered) ** 3
    # Accumulate from the largest grain down, i.e. from the smallest weights
    # up, so the small contributions are not lost against the big ones.
    tail = np.zeros(ordered.size + 1)
    tail[:-1] = np.cumsum(weights[::-1])[::-1]
    n_le = np.searchsorted(ordered, sizes, side="right")
    return tail[n_le] / tail[0]


def number_curve(cells, sizes):
    """Number-based curve: normalised number of particles larger than ``s``.

    A cell of size ``c`` holds a number of particles proportional to
    ``1 / c**3`` (fixed volume per cell), so
    ``N(>s) = sum over cells with c > s of 1 / c**3``.  It is returned divided
    by the same sum over all cells, so it lies in ``[0, 1]``.

    Parameters
    ----------
    cells : array_like
        Grainsizes, 1-D (one row) or 2-D ``(N_z, N_x)`` (each row separately).
    sizes : array_like
        1-D array of sizes ``> 0`` at which the curve is evaluated.

    Returns
    -------
    numpy.ndarray
        Shape ``(len(sizes),)`` for 1-D ``cells``, ``(N_z, len(sizes))`` for 2-D.

    Notes
    -----
    For a power-law grading ``F(s) = s**(3 - alpha)`` with ``alpha > 0`` the
    log-log slope is ``-alpha`` for sizes well below the largest grain (the
    exact expectation is proportional to ``s**-alpha - smax_grain**-alpha``).
    The normalising total is dominated by the very smallest cells and so is
    noisy, but it is a common factor and does not affect the slope.
    """
    cells = _as_cells(cells)
    sizes = _as_sizes(sizes)
    if cells.ndim == 1:
        return _number_curve_1d(cells, sizes)
    return np.stack([_number_curve_1d(row, sizes) for row in cells])


# ---------------------------------------------------------------------------
# Fits
# ---------------------------------------------------------------------------


def fractal_dimension(cells, smin=1e-4, smax=1e-1, n=31, window=None):
    """Fractal dimension from a power-law fit of the grading.

    ``F`` is evaluated at ``n`` log-spaced sizes in ``[smin, smax]`` and
    ``ln F`` is fitted against ``ln s`` by :func:`scipy.stats.linregress`;
    ``alpha = 3 - slope`` since ``F ~ s**(3 - alpha)``.

    Parameters
    ----------
    cells : array_like
        Grainsizes, 1-D or 2-D ``(N_z, N_x)``; for 2-D all (windowed) cells are
        pooled into one grading.
    smin, smax : float, optional
        Fit range, ``0 < smin < smax``.  Choose ``smax`` below the largest
        grain: sizes with ``F == 1`` are kept and flatten the fit.
    n : int, optional
        Number of log-spaced sizes in the fit range.
    window : tuple of int, optional
        ``(a, L)``: use only the ``L`` consecutive columns (last axis) starting
        at ``a - L // 2``, wrapping periodically, i.e. ``a - L/2 ... a + L/2``.
        ``0 <= a < N_x`` and ``1 <= L <= N_x``.  ``None`` uses all columns.

    Returns
    -------
    FractalFit

    Raises
    ------
    ValueError
        On invalid input, or if fewer than 3 sizes have ``F > 0`` (``ln F``
        is undefined where ``F == 0``, so those sizes are dropped).
    """
    cells = _as_cells(cells)
    sizes = log_sizes(smin, smax, n)
    if window is not None:
        cells = cells[..., _window_columns(window, cells.shape[-1])]
    F = grading(cells.ravel(), sizes)
    keep = F > 0
    n_points = int(np.count_nonzero(keep))
    if n_points < 3:
        raise ValueError(
            f"fractal_dimension needs at least 3 sizes with F > 0 in [smin, smax] = "
            f"[{sizes[0]:g}, {sizes[-1]:g}], but only {n_points} of {sizes.size} have any "
            f"cell that small (smallest cell is {cells.min():g}); move [smin, smax] into "
            f"the range of the cell sizes"
        )
    fit = stats.linregress(np.log(sizes[keep]), np.log(F[keep]))
    return FractalFit(
        alpha=float(3.0 - fit.slope),
        alpha_stderr=float(fit.stderr),
        slope=float(fit.slope),
        intercept=float(fit.intercept),
        rvalue=float(fit.rvalue),
        n_points=n_points,
    )


def lognormal_fit(cells):
    """Fit the paper's cumulative log-normal and test it with Kolmogorov-Smirnov.

    Parameters
    ----------
    cells : array_like
        Grainsizes, 1-D or 2-D (all cells pooled); at least two distinct sizes.

    Returns
    -------
    LognormalFit
        ``mu`` and ``sigma`` are the maximum-likelihood estimates (mean and
        ``ddof=0`` standard deviation of ``ln s``, via
        :func:`scipy.stats.norm.fit`), with the KS statistic and p-value of
        ``ln s`` against ``norm(mu, sigma)`` from :func:`scipy.stats.kstest`.

    Notes
    -----
    The p-value is optimistic: the null distribution of the KS statistic
    assumes the reference distribution was fixed in advance, whereas here
    ``mu`` and ``sigma`` were fitted to the same data, which makes the
    statistic smaller than it would otherwise be (Lilliefors, 1967).  It is
    quoted this way in the paper.
    """
    cells = _as_cells(cells).ravel()
    log_s = np.log(cells)
    if np.ptp(log_s) == 0:
        raise ValueError("cells must contain at least two distinct grainsizes to fit a log-normal")
    mu, sigma = stats.norm.fit(log_s)
    ks = stats.kstest(log_s, stats.norm(loc=mu, scale=sigma).cdf)
    return LognormalFit(
        mu=float(mu),
        sigma=float(sigma),
        ks_statistic=float(ks.statistic),
        p_value=float(ks.pvalue),
        n=int(cells.size),
    )


# ---------------------------------------------------------------------------
# Time series
# ---------------------------------------------------------------------------


def steady_state_time(t, series, rtol=0.01):
    """First time after which a record stays close to its final value.

    Parameters
    ----------
    t : array_like
        1-D, finite, strictly increasing sample times (at least 2).
    series : array_like
        Values at those times: 1-D ``(len(t),)``, or 2-D ``(len(t), K)`` with
        time on axis 0, in which case every component must have settled.
    rtol : float, optional
        Relative tolerance.  The band around the final value ``f`` is
        ``max(rtol * |f_k|, rtol * max_k |f_k|)`` for component ``k``, i.e.
        the absolute floor ``rtol * max|f|`` keeps components whose final
        value is near zero from demanding an exact match.  (As written the
        floor dominates, so every component is judged on the scale of the
        largest final value; in 1-D this is simply ``rtol * |f|``.)

    Returns
    -------
    float
        The earliest ``t[k]`` such that all samples ``k, k+1, ...`` lie within
        the band, or ``nan`` if that only holds for the last sample (the record
        has not settled before it ends).
    """
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"t must be a 1-D array, got shape {t.shape}")
    if t.size < 2:
        raise ValueError(f"t must have at least 2 samples, got {t.size}")
    if not np.all(np.isfinite(t)):
        raise ValueError("t must contain only finite values")
    if not np.all(np.diff(t) > 0):
        raise ValueError("t must be strictly increasing")
    series = np.asarray(series, dtype=np.float64)
    if series.ndim not in (1, 2):
        raise ValueError(f"series must be a 1-D or 2-D array, got shape {series.shape}")
    if series.shape[0] != t.size:
        raise ValueError(
            f"series must have len(t)={t.size} samples along axis 0, got shape {series.shape}"
        )
    if series.ndim == 2 and series.shape[1] == 0:
        raise ValueError("series must have at least one component")
    if not np.all(np.isfinite(series)):
        raise ValueError("series must contain only finite values")
    rtol = _as_positive_float(rtol, "rtol")

    values = series.reshape(t.size, -1)
    final = values[-1]
    band = rtol * np.maximum(np.abs(final), np.max(np.abs(final)))
    outside = np.any(np.abs(values - final) > band, axis=1)
    if not outside.any():
        return float(t[0])
    first_settled = int(np.flatnonzero(outside)[-1]) + 1
    # The final sample is trivially within its own band; settling only there
    # says nothing about the steady state.
    if first_settled >= t.size - 1:
        return float("nan")
    return float(t[first_settled])
