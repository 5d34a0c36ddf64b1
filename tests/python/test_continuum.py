"""Continuum references (python/grainca/continuum/exact.py and schemes.py, docs/continuum.md).

Every exact solution is checked against something that shares none of its
derivation: Rankine-Hugoniot written out here, characteristics integrated
here, mass by quadrature, the method of images for the Fourier series, the
closed-form first integral for the steady state, and the finite-volume
schemes. Tolerances are derived in the comment next to each.
"""

import math

import numpy as np
import pytest
from scipy.integrate import quad, simpson, solve_ivp
from scipy.optimize import brentq
from scipy.special import erf

import grainca.continuum as cont
from grainca.continuum.exact import _inclined, _inverted

S_SMALL, S_LARGE, K_S = 0.5, 1.0, 1.0


def flux(phi):
    """F/(k_s |shear_rate|) written from the definition, not from the module's algebra."""
    sbar = phi * S_SMALL + (1 - phi) * S_LARGE
    return phi * (S_SMALL / sbar - 1)


def dflux(phi, h=1e-6):
    return (flux(phi + h) - flux(phi - h)) / (2 * h)


def shear_rate(z, shear):
    return 1.0 if shear == "simple" else math.sqrt(max(1.0 - z, 0.0))


def jump_position(func, lo, hi, level):
    """Bisect for where a monotone profile crosses level (a jump, to 1e-14)."""
    flo = func(lo) > level
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if (func(mid) > level) == flo:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


# --------------------------------------------------------------------------- #
# The flux
# --------------------------------------------------------------------------- #

def test_flux_is_negative_and_convex_for_small_below_large():
    phi = np.linspace(0.0, 1.0, 1001)
    f = cont.segregation_flux(phi, S_SMALL, S_LARGE)
    assert np.allclose(f, flux(phi), rtol=0, atol=1e-15)
    assert f[0] == 0 and abs(f[-1]) < 1e-15 and np.all(f[1:-1] < 0)
    # second differences of a convex function are >= 0; their size is f'' h^2 >= 0.5*h^2
    assert np.all(np.diff(f, 2) > 0)


# --------------------------------------------------------------------------- #
# Exact entropy solution
# --------------------------------------------------------------------------- #

@pytest.mark.parametrize("phi0", [0.2, 0.5, 0.8])
def test_simple_shear_shocks_obey_rankine_hugoniot(phi0):
    # Shock speeds from the jump condition, lower: 1 below | phi0 above; upper: phi0 | 0.
    speed_lower = K_S * (flux(phi0) - flux(1.0)) / (phi0 - 1.0)
    speed_upper = K_S * (flux(0.0) - flux(phi0)) / (0.0 - phi0)
    t_meet = 1.0 / (speed_lower - speed_upper)
    assert speed_lower > 0 > speed_upper
    sh = cont.bidisperse_shocks(0.0, phi0, S_SMALL, S_LARGE, K_S, "simple")
    assert sh.t_meet == pytest.approx(t_meet, rel=1e-14)
    for t in (0.3, 0.7 * t_meet):
        prof = lambda z: float(cont.bidisperse_exact(z, t, phi0, S_SMALL, S_LARGE, K_S)[()])
        # bisection on the returned profile, so the jumps are located independently
        z_lo = jump_position(prof, 0.0, 0.5 * (speed_lower * t + 1 + speed_upper * t), 0.5 * (1 + phi0))
        z_hi = jump_position(prof, z_lo + 1e-9, 1.0, 0.5 * phi0)
        assert z_lo == pytest.approx(speed_lower * t, abs=1e-13)
        assert z_hi == pytest.approx(1.0 + speed_upper * t, abs=1e-13)
        # Lax: characteristics run into both shocks
        assert dflux(1.0) > speed_lower / K_S > dflux(phi0)
        assert dflux(phi0) > speed_upper / K_S > dflux(0.0)
    # after the meeting: smalls below z = phi0, stationary (F(1) = F(0) = 0)
    z = np.array([phi0 - 1e-9, phi0 + 1e-9])
    for t in (t_meet * (1 + 1e-12), 10 * t_meet):
        assert cont.bidisperse_exact(z, t, phi0).tolist() == [1.0, 0.0]


def _mass(t, phi0, shear, pieces=400, order=20):
    """Composite Gauss-Legendre, one vectorised call, in v = sqrt(1 - z) (dz = 2 v dv).

    Between the shocks the inclined solution is smooth in v / t but varies on a
    scale t^2 in z next to the top; in v it needs no grading. The worst case is
    the steep front below a weak upper shock (phi0 = 0.2, t = 0.05): the
    quadrature error there is 7e-11, 2e-11, 6e-12, 3e-13 with 100, 200, 400,
    1600 pieces, so 400 keeps it an order below the 1e-10 asserted.
    """
    sh = cont.bidisperse_shocks(t, phi0, shear=shear)
    v_breaks = sorted({1.0, 0.0, math.sqrt(max(1 - sh.z_lower, 0.0)), math.sqrt(max(1 - sh.z_upper, 0.0))})
    x, w = np.polynomial.legendre.leggauss(order)
    vs, ws = [], []
    for lo, hi in zip(v_breaks[:-1], v_breaks[1:]):
        b = np.linspace(lo, hi, pieces + 1)
        mid, half = 0.5 * (b[1:] + b[:-1]), 0.5 * (b[1:] - b[:-1])
        vs.append((mid[:, None] + half[:, None] * x).ravel())
        ws.append((half[:, None] * w).ravel())
    v, w = np.concatenate(vs), np.concatenate(ws)
    return float(np.sum(w * 2 * v * cont.bidisperse_exact(1 - v * v, t, phi0, shear=shear)))


@pytest.mark.parametrize("shear", ["simple", "inclined"])
@pytest.mark.parametrize("phi0", [0.2, 0.5, 0.8])
def test_exact_solution_conserves_mass(shear, phi0):
    t_meet = cont.bidisperse_shocks(0.0, phi0, shear=shear).t_meet
    for t in (0.05, 0.5 * t_meet, 0.95 * t_meet, 2 * t_meet):
        # quadrature and the 1e-12 solves inside are far below the 1e-10 asked for
        assert abs(_mass(t, phi0, shear) - phi0) < 1e-10


@pytest.mark.parametrize("phi0", [0.01, 0.99])
def test_inclined_extreme_fractions_still_conserve_mass(phi0):
    # at phi0 = 0.01 the upper shock's state is ~1e-46: the root is found in log p
    sol = _inclined(phi0, 1 - S_SMALL / S_LARGE)
    assert sol.z_meet == pytest.approx(phi0, abs=1e-10)
    assert abs(_mass(0.5 * sol.t_meet / K_S, phi0, "inclined") - phi0) < 1e-10


@pytest.mark.parametrize("phi0", [0.2, 0.5, 0.8])
def test_inclined_interior_follows_characteristics(phi0):
    # dz/dt = k_s g f'(phi), dphi/dt = -k_s g'(z) f(phi): integrated here in (z, phi),
    # the exact solution must carry the same phi at the same place. f' comes from a
    # 1e-6 central difference of the flux written above (error ~1e-12).
    def rhs(t, y):
        z, p = y
        g = math.sqrt(1 - z)
        return [K_S * g * dflux(p), -K_S * (-0.5 / g) * flux(p)]

    t_end = 0.8 * cont.bidisperse_shocks(0.0, phi0, shear="inclined").t_meet
    for z0 in (0.05, 0.3, 0.6, 0.9):
        sol = solve_ivp(rhs, (0.0, t_end), [z0, phi0], rtol=1e-11, atol=1e-12, dense_output=True)
        for t in np.linspace(0.05, t_end, 7):
            z, p = sol.sol(t)
            sh = cont.bidisperse_shocks(t, phi0, shear="inclined")
            if sh.z_lower + 1e-6 < z < sh.z_upper - 1e-6:
                # both sides are solved to ~1e-11; 1e-8 leaves room for the FD f'
                assert float(cont.bidisperse_exact(z, t, phi0, shear="inclined")[()]) == \
                    pytest.approx(p, abs=1e-8)


@pytest.mark.parametrize("phi0", [0.2, 0.5, 0.8])
def test_inclined_shocks_obey_rankine_hugoniot_with_local_shear(phi0):
    sh0 = cont.bidisperse_shocks(0.0, phi0, shear="inclined")
    h = 1e-5
    for t in (0.2, 0.5 * sh0.t_meet, 0.9 * sh0.t_meet):
        before, now, after = (cont.bidisperse_shocks(tt, phi0, shear="inclined") for tt in (t - h, t, t + h))
        # states next to each shock read off the solution itself, 1e-9 away
        below_upper = float(cont.bidisperse_exact(now.z_upper - 1e-9, t, phi0, shear="inclined")[()])
        above_lower = float(cont.bidisperse_exact(now.z_lower + 1e-9, t, phi0, shear="inclined")[()])
        rh_upper = K_S * shear_rate(now.z_upper, "inclined") * (flux(0.0) - flux(below_upper)) / (0.0 - below_upper)
        rh_lower = K_S * shear_rate(now.z_lower, "inclined") * (flux(above_lower) - flux(1.0)) / (above_lower - 1.0)
        # central differences in t: error h^2 z'''/6 ~ 1e-10; the 1e-9 offset moves the
        # states by ~1e-9 |phi_z|: 1e-7 covers both
        assert (after.z_upper - before.z_upper) / (2 * h) == pytest.approx(rh_upper, abs=1e-7)
        assert (after.z_lower - before.z_lower) / (2 * h) == pytest.approx(rh_lower, abs=1e-7)
    # the two shocks meet where mass puts the final interface
    assert sh0.z_final == phi0
    assert _inclined(phi0, 1 - S_SMALL / S_LARGE).z_meet == pytest.approx(phi0, abs=1e-10)
    # shear changes the transient, not the final state
    z = np.linspace(0.0, 1.0, 101)
    assert np.array_equal(cont.bidisperse_exact(z, 1.01 * sh0.t_meet, phi0, shear="inclined"),
                          cont.bidisperse_exact(z, 10.0, phi0, shear="simple"))


def _inverted_pieces(t, phi0):
    """Breakpoints of the inverted-layer solution: the fan's edges and the two shocks."""
    a = 1 - S_SMALL / S_LARGE
    z0, kt = 1 - phi0, K_S * t
    sol = _inverted(phi0, a)
    z_lower, z_upper = sol.shocks(max(kt, min(sol.t_bottom, sol.t_top)))
    pts = [z0 - a * kt, z0 + a / (1 - a) * kt, z0]
    pts += [z_lower] if kt > sol.t_bottom else []
    pts += [z_upper] if kt > sol.t_top else []
    return sorted({0.0, 1.0, *[min(max(p, 0.0), 1.0) for p in pts]}), (z_lower, z_upper), sol


@pytest.mark.parametrize("phi0", [0.2, 0.5, 0.8])
def test_inverted_layers_open_into_a_fan_and_settle_below(phi0):
    a = 1 - S_SMALL / S_LARGE
    sol = _inverted(phi0, a)
    x, w = np.polynomial.legendre.leggauss(20)
    for t in (0.3, 1.0, 0.5 * (sol.t_bottom + sol.t_meet), 0.95 * sol.t_meet):
        edges, (z_lower, z_upper), _ = _inverted_pieces(t, phi0)
        # mass: Gauss-Legendre on pieces where the profile is smooth (the fan is a
        # square root of z, analytic inside), 100 x 20 points reach rounding
        b = np.concatenate([np.linspace(lo, hi, 101)[:-1] for lo, hi in zip(edges[:-1], edges[1:])] + [[1.0]])
        mid, half = 0.5 * (b[1:] + b[:-1]), 0.5 * (b[1:] - b[:-1])
        zq = (mid[:, None] + half[:, None] * x).ravel()
        mass = np.sum((half[:, None] * w).ravel() * cont.bidisperse_inverted_exact(zq, t, phi0))
        assert abs(mass - phi0) < 1e-10
        # inside the fan each phi travels at its own characteristic speed f'(phi) = (z - z0)/t
        z0 = 1 - phi0
        zf = np.linspace(max(z0 - a * t, z_lower if K_S * t > sol.t_bottom else 0.0) + 1e-6,
                         min(z0 + a / (1 - a) * t, z_upper if K_S * t > sol.t_top else 1.0) - 1e-6, 7)
        for zz in zf:
            phi = float(cont.bidisperse_inverted_exact(zz, t, phi0)[()])
            assert K_S * dflux(phi) == pytest.approx((zz - z0) / t, abs=1e-8)
    # Rankine-Hugoniot for both shocks, positions by central differences (error ~1e-10)
    t, h = 0.5 * (max(sol.t_bottom, sol.t_top) + sol.t_meet), 1e-5
    (zl0, zu0), (zl1, zu1), (zl, zu) = sol.shocks(t - h), sol.shocks(t + h), sol.shocks(t)
    above = float(cont.bidisperse_inverted_exact(zl + 1e-9, t, phi0)[()])
    below = float(cont.bidisperse_inverted_exact(zu - 1e-9, t, phi0)[()])
    assert (zl1 - zl0) / (2 * h) == pytest.approx(K_S * (flux(above) - flux(1.0)) / (above - 1.0), abs=1e-7)
    assert (zu1 - zu0) / (2 * h) == pytest.approx(K_S * (flux(0.0) - flux(below)) / (0.0 - below), abs=1e-7)
    # the same final state as the homogeneous start: smalls in the bottom phi0
    assert sol.z_meet == pytest.approx(phi0, abs=1e-10)
    z = np.linspace(0, 1, 101)
    assert np.array_equal(cont.bidisperse_inverted_exact(z, 1.01 * sol.t_meet, phi0),
                          cont.bidisperse_exact(z, 10.0, phi0))


@pytest.mark.parametrize("phi0", [0.2, 0.5, 0.8])
def test_inverted_layer_shocks_follow_rankine_hugoniot_through_the_fan(phi0):
    # The module has the shock paths in closed form; here they are integrated as
    # Rankine-Hugoniot ODEs through the fan phi = (f')^-1((z - z0)/t), f' inverted by
    # bisection on the flux written above, and must meet where the module says.
    z0, sol = 1 - phi0, _inverted(phi0, 1 - S_SMALL / S_LARGE)

    def fan(xi):
        lo, hi = 0.0, 1.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if dflux(mid) < xi else (lo, mid)
        return 0.5 * (lo + hi)

    # each shock from its own formation time, so no right-hand side switches on mid-step
    def rh_lower(t, y):
        p = fan((y[0] - z0) / t)
        return [(flux(p) - flux(1.0)) / (p - 1.0)]

    def rh_upper(t, y):
        p = fan((y[0] - z0) / t)
        return [(flux(0.0) - flux(p)) / (0.0 - p)]

    t_end = 1.5 * sol.t_meet / K_S
    lower = solve_ivp(rh_lower, (sol.t_bottom, t_end), [0.0], rtol=1e-11, atol=1e-12, dense_output=True)
    upper = solve_ivp(rh_upper, (sol.t_top, t_end), [1.0], rtol=1e-11, atol=1e-12, dense_output=True)
    t_meet = brentq(lambda t: upper.sol(t)[0] - lower.sol(t)[0], max(sol.t_bottom, sol.t_top) + 1e-9,
                    t_end, xtol=1e-14)
    # ODE tolerance 1e-11, the 1e-6 FD of f' (1e-12), bisection of the fan (1e-18):
    # positions to ~1e-10, and the meeting time as well (the shocks close at speed >= a)
    assert t_meet == pytest.approx(sol.t_meet / K_S, abs=1e-9)
    assert sol.z_meet == pytest.approx(phi0, abs=1e-12)
    for t in np.linspace(max(sol.t_bottom, sol.t_top), 0.999 * sol.t_meet, 12):
        assert np.allclose(sol.shocks(K_S * t), [lower.sol(t)[0], upper.sol(t)[0]], rtol=0, atol=1e-9)


def test_inverted_layers_are_not_a_steady_state_of_the_entropy_solution():
    # the frozen CA state (docs/model.md, "Known failure: frozen layers") is a weak solution -- F(0) = F(1) = 0, no jump
    # speed -- but characteristics leave it (f'(0) < 0 < f'(1)); the Godunov flux
    # at the 0 | 1 face is f(phi_m) != 0, so the schemes open it as the exact solution does
    z = np.linspace(0.0, 1.0, 201)
    start = cont.bidisperse_inverted_exact(z, 0.0, 0.5)
    later = cont.bidisperse_inverted_exact(z, 0.2, 0.5)
    assert cont.l1_error(z, start, later) > 0.01
    # t = 2: the fan has reached both walls and both shocks are running. Same
    # first-order argument and band as for the homogeneous start (measured 1.03).
    sub, errors = 32, []
    for N in (200, 800):
        _, phi = cont.finite_volume("muscl", N, 2.0, 0.5, initial="inverted")
        zf = (np.arange(N * sub) + 0.5) / (N * sub)
        errors.append(cont.l1_error(zf, np.repeat(phi, sub), cont.bidisperse_inverted_exact(zf, 2.0, 0.5)))
    order = math.log(errors[0] / errors[1]) / math.log(4)
    assert 0.8 <= order <= 1.2, order


def test_mean_size_is_the_mixture_rule():
    z = np.linspace(0, 1, 51)
    phi = cont.bidisperse_exact(z, 0.7, 0.5, shear="inclined")
    sbar = cont.bidisperse_mean_size(z, 0.7, 0.5, shear="inclined")
    assert np.allclose(sbar, phi * S_SMALL + (1 - phi) * S_LARGE, rtol=0, atol=1e-15)


# --------------------------------------------------------------------------- #
# Finite volumes against the exact solution
# --------------------------------------------------------------------------- #

def _fv_l1(scheme, N, t, phi0, shear, sub=32):
    """L1 distance of the FV cell averages from the exact solution, sampled at
    `sub` points per cell: the only quadrature error is in the two shock cells,
    about dz/sub each, below 1/sub of the O(dz) error measured."""
    z, phi = cont.finite_volume(scheme, N, t, phi0, shear=shear)
    zf = (np.arange(N * sub) + 0.5) / (N * sub)
    return cont.l1_error(zf, np.repeat(phi, sub), cont.bidisperse_exact(zf, t, phi0, shear=shear))


@pytest.mark.parametrize("shear", ["simple", "inclined"])
def test_muscl_converges_on_exact_solution_at_first_order(shear):
    # A captured shock is spread over a fixed number of cells, so the L1 error is C dz:
    # order 1 even for a second-order scheme. Where the shock sits inside its cell
    # makes the error swing by ~+-15% between neighbouring grids; across a factor 4
    # in N that moves the order by < 0.15, hence the band [0.8, 1.2].
    e200 = _fv_l1("muscl", 200, 1.0, 0.5, shear)
    e800 = _fv_l1("muscl", 800, 1.0, 0.5, shear)
    order = math.log(e200 / e800) / math.log(4)
    assert 0.8 <= order <= 1.2, order
    assert e800 < 1e-3


def test_lax_wendroff_oscillates_godunov_and_muscl_keep_the_maximum_principle():
    for scheme, limiter in (("godunov", "mc"), ("muscl", "minmod"), ("muscl", "mc")):
        for shear in ("simple", "inclined"):
            _, phi = cont.finite_volume(scheme, 200, 1.0, 0.5, shear=shear, limiter=limiter)
            assert phi.min() >= -1e-12 and phi.max() <= 1 + 1e-12, (scheme, limiter, shear)
    _, phi = cont.finite_volume("lax-wendroff", 200, 1.0, 0.5)
    overshoot = max(phi.max() - 1.0, -phi.min())
    # measured at N = 200: min -0.19, max 1.21 next to the shocks; anything past 0.05
    # is an oscillation, not rounding
    assert overshoot > 0.05


def test_stability_limits_are_enforced_unless_asked():
    with pytest.raises(ValueError, match="cfl"):
        cont.finite_volume("muscl", 50, 0.1, 0.5, cfl=0.6)
    with pytest.raises(ValueError, match="cfl"):
        cont.finite_volume("godunov", 50, 0.1, 0.5, cfl=1.2)
    with pytest.raises(ValueError, match="diffusion_number"):
        cont.finite_volume("godunov", 50, 0.1, 0.5, D=0.01, diffusion_number=0.6)
    with pytest.raises(ValueError, match="scheme"):
        cont.finite_volume("upwind2", 50, 0.1, 0.5)
    # past the limit on purpose: it runs and, diffusion at 1.5 x the limit, blows up
    _, phi = cont.finite_volume("godunov", 50, 2.0, 0.5, D=0.05, k_s=0.0, initial="layered",
                                diffusion_number=0.75, allow_unstable=True)
    assert not np.all(np.isfinite(phi)) or np.abs(phi).max() > 10


# --------------------------------------------------------------------------- #
# Steady state with diffusion
# --------------------------------------------------------------------------- #

@pytest.mark.parametrize("shear", ["simple", "inclined"])
@pytest.mark.parametrize("D", [0.002, 0.01, 0.05])
def test_steady_state_has_zero_flux_and_the_right_mean(shear, D):
    phi0, a = 0.5, 1 - S_SMALL / S_LARGE
    z = np.linspace(0.0, 1.0, 8001)
    phi = cont.bidisperse_steady(z, phi0, D, shear=shear)
    # Zero flux D phi' = k_s g f(phi) has the first integral
    #   w = log(phi) - (1 - a) log(1 - phi) + (a k_s/D) G(z) = const,  G' = g,
    # (partial fractions of 1/f). Its spread measures the flux residual integrated
    # over the column, without differentiating the returned profile.
    G = z if shear == "simple" else (2 / 3) * (1 - (1 - z) ** 1.5)
    # where both logs are resolved: 1 - phi carries a rounding of 1e-16, which moves
    # log(1 - phi) by 1e-16/(1 - phi); keeping 1 - phi > 1e-6 holds that below 1e-10
    ok = (phi > 1e-300) & (1 - phi > 1e-6)
    w = np.log(phi[ok]) - (1 - a) * np.log1p(-phi[ok]) + a * K_S * G[ok] / D
    assert np.ptp(w) < 1e-8
    # pointwise flux residual where phi is well resolved: 4th-order central
    # difference with h = 1e-3, error h^4 |phi^(5)|/30 <= 1e-12 (a/D)^5 ~ 1e-7 at D = 0.05
    if D == 0.05:
        h = 1e-3
        zc = np.linspace(0.1, 0.9, 9)
        p = lambda x: cont.bidisperse_steady(x, phi0, D, shear=shear)
        dphi = (-p(zc + 2 * h) + 8 * p(zc + h) - 8 * p(zc - h) + p(zc - 2 * h)) / (12 * h)
        g = np.array([shear_rate(x, shear) for x in zc])
        assert np.max(np.abs(D * dphi - K_S * g * flux(p(zc)))) < 1e-7
    # mean by Simpson on 8001 points: error h^4 |phi''''|/180 <= (1.25e-4)^4 (a/D)^4/180 < 1e-10
    assert abs(simpson(phi, x=z) - phi0) < 1e-8
    assert np.all(np.diff(phi) <= 1e-15)   # smalls below


def test_a_callable_shear_rate_is_the_named_profile():
    z = np.linspace(0.0, 1.0, 11)
    inclined = lambda x: np.sqrt(np.clip(1 - x, 0, None))
    assert np.allclose(cont.bidisperse_steady(z, 0.4, 0.02, shear=inclined),
                       cont.bidisperse_steady(z, 0.4, 0.02, shear="inclined"), rtol=0, atol=1e-13)
    assert np.array_equal(cont.finite_volume("muscl", 40, 0.3, 0.4, shear=inclined)[1],
                          cont.finite_volume("muscl", 40, 0.3, 0.4, shear="inclined")[1])


def test_steady_state_is_where_the_finite_volumes_settle():
    D, phi0 = 0.05, 0.5
    # t = 10: the slowest relaxation of the linearised problem is no slower than pure
    # diffusion's, rate D pi^2 = 0.49, so the transient has decayed by e^-4.9 at least
    # (measured: t = 10 and t = 20 differ by 1.4e-10). MUSCL is second order on this
    # smooth profile: measured max errors 2.1e-3 (N = 25) and 6.3e-4 (N = 50), a ratio
    # of 3.4 while the O(dz^3) remainder still shows; asserted: a ratio above 3.
    errors = []
    for N in (25, 50):
        z, phi = cont.finite_volume("muscl", N, 10.0, phi0, D=D)
        errors.append(np.max(np.abs(phi - cont.bidisperse_steady(z, phi0, D))))
        assert abs(phi.mean() - phi0) < 1e-12       # the scheme is conservative
    assert errors[0] / errors[1] > 3.0
    assert errors[1] < 1e-3


# --------------------------------------------------------------------------- #
# Mixing only
# --------------------------------------------------------------------------- #

def images(z, t, phi0, D):
    """Method of images: the layered start reflected in both walls (period 2)."""
    s = 2 * math.sqrt(D * t)
    m = np.arange(-60, 61)[:, None]
    return (0.5 * (erf((z + phi0 - 2 * m) / s) - erf((z - phi0 - 2 * m) / s))).sum(axis=0)


@pytest.mark.parametrize("t", [1e-4, 0.05, 1.0, 20.0])
def test_fourier_mixing_matches_images_conserves_mass_and_has_no_wall_flux(t):
    D, phi0 = 0.01, 0.3
    z = np.linspace(0.0, 1.0, 2001)
    phi = cont.mixing_exact(z, t, phi0, D)
    # two exact representations, each summed to ~1e-12
    assert np.max(np.abs(phi - images(z, t, phi0, D))) < 1e-11
    mass = quad(lambda x: float(cont.mixing_exact(np.array([x]), t, phi0, D)[0]), 0, 1,
                points=[phi0], epsabs=1e-13, limit=200)[0]
    assert abs(mass - phi0) < 1e-10
    # no flux: the one-sided slope at a wall is h phi_zz/2 + O(h^3); with h = 1e-6 and
    # |phi_zz| < 1/(D t) it is below 1e-6/(2 D t)
    h = 1e-6
    for wall, inside in ((0.0, h), (1.0, 1.0 - h)):
        slope = (cont.mixing_exact(np.array([inside]), t, phi0, D)[0]
                 - cont.mixing_exact(np.array([wall]), t, phi0, D)[0]) / h
        assert abs(slope) < max(1e-6 / (2 * D * t), 1e-8) + 1e-9


def test_diffusion_only_finite_volumes_converge_on_fourier():
    D, phi0, t = 0.01, 0.5, 1.0
    errors = []
    for N in (50, 100):
        z, phi = cont.finite_volume("godunov", N, t, phi0, D=D, k_s=0.0, initial="layered")
        # cell averages against point values at centres: both are second order
        errors.append(np.max(np.abs(phi - cont.mixing_exact(z, t, phi0, D))))
    # central differences are second order: the error falls by 4 (3.5 to 4.5 allows
    # the O(dz^4) remainder and the time-step error at fixed diffusion number)
    assert 3.5 < errors[0] / errors[1] < 4.5
    assert errors[1] < 5e-5


def test_l1_error_is_the_integral_of_the_difference():
    z = (np.arange(10) + 0.5) / 10
    assert cont.l1_error(z, np.ones(10), np.zeros(10)) == pytest.approx(1.0, abs=1e-15)
    assert cont.l1_error(z, z, z) == 0.0
    with pytest.raises(ValueError):
        cont.l1_error(z, z[:-1], z[:-1])


def test_mixing_row_averages_are_the_mean_over_each_row():
    # What a CA row of height dz holds: the series averaged over the row. Checked against
    # the mean of 400 evenly spaced points inside each row (midpoint rule: the error is
    # below (dz / 400)^2 / 24 * max|phi''|, and max|phi''| < 1 / (D t) = 2000 at t = 0.05,
    # so below 1.3e-6).
    dz = 1 / 20
    z = (np.arange(20) + 0.5) * dz
    sub = (np.arange(400) + 0.5) / 400 - 0.5
    for t in (0.05, 1.0):
        fine = cont.mixing_exact((z[:, None] + sub[None, :] * dz).ravel(), t, 0.3, 0.01).reshape(20, 400)
        assert np.allclose(cont.mixing_exact(z, t, 0.3, 0.01, dz=dz), fine.mean(axis=1), rtol=0, atol=1.3e-6)
    # at t = 0 the layered start: full rows below phi0 = 0.33, the row across it partly
    start = cont.mixing_exact(z, 0.0, 0.33, 0.01, dz=dz)
    assert np.array_equal(start[:6], np.ones(6)) and start[6] == pytest.approx(0.6) and not start[7:].any()
    with pytest.raises(ValueError, match="dz"):
        cont.mixing_exact(z, 1.0, 0.3, 0.01, dz=0.0)
