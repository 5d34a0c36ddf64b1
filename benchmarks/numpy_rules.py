"""grainca's three rules in plain vectorised NumPy: what a user would otherwise write.

This is the benchmark's yardstick, not a reference: it follows docs/model.md (the
same rules, the same calibrated or literal conversion, the same synchronous
comminution and brick-wall half-steps) but draws its random numbers from NumPy's
default Generator, so it gives the same statistics as the engine, not the same bits.
(The cell-for-cell reference the engine must match is tests/python/reference.py.)

Two ways of drawing:

- ``events=False`` (dense): one uniform per cell or pair, compared with its
  probability, as ``rng.random(shape) < p``.
- ``events=True`` (event drawing): when per-step probabilities are small a good
  NumPy implementation draws only the events, and does work only where they are.
  The number of events among ``n`` independent trials of probability ``p`` is
  ``Binomial(n, p)`` and, given the number, which trials they are is a uniform
  random subset, so ``rng.binomial`` + ``rng.choice(..., replace=False)`` gives
  exactly the law of the dense draw. The per-row-pair counts of a half-step have the
  same ``p`` (simple shear), so one binomial over all row-pairs together stands for
  them (a sum of independent binomials of equal ``p``). Where ``p`` varies from pair
  to pair, candidates are drawn with a bound ``p_B >= p`` and each is kept with
  probability ``p / p_B`` (thinning), which is again exact; only the candidates'
  sizes are read:
    * comminution: candidates at the break probability, then kept if eligible (judged
      on the start-of-step state for every candidate before any breaks). Alone, the
      rule still judges every cell, as the absorbing state must be detected;
    * segregation: ``c <= dt (k_lo max(s_max/m_lo - 1, 0) + k_hi)`` with ``s_max`` the
      largest size ever present (sizes never grow), so ``p_B = p(max of that)``; the
      row means are still a dense (read-only) pass per half-step.

Only what the benchmark needs: ``segregation.mean = "row"``, comminution
neighbourhood 1, shear ``simple``, ``inclined`` or a list.
"""

from __future__ import annotations

import math
from typing import Mapping, Optional

import numpy as np

TINY = np.finfo(np.float64).tiny


def shear_rate(scene: Mapping) -> np.ndarray:
    nz = scene["lattice"]["nz"]
    prof = scene.get("shear", {}).get("profile", "simple")
    if prof == "simple":
        return np.ones(nz)
    if prof == "inclined":
        return np.sqrt(1.0 - (np.arange(nz) + 0.5) / nz)
    g = np.asarray(prof, dtype=float)
    if g.shape != (nz,):
        raise ValueError(f"shear.profile needs {nz} values (got {g.shape})")
    return g


def powerlaw(nz: int, nx: int, alpha: float, rng: np.random.Generator) -> np.ndarray:
    """Every row holds s = F^(1/(3 - alpha)), F = k/N_x, in its own random order."""
    s = np.broadcast_to((np.arange(1, nx + 1) / nx) ** (1.0 / (3.0 - alpha)), (nz, nx)).copy()
    return rng.permuted(s, axis=1, out=s)


def _choose(rng: np.random.Generator, n: int, p: float) -> np.ndarray:
    """Which of n independent trials of probability p succeed, as sorted-free indices."""
    k = int(rng.binomial(n, p)) if p < 1 else n
    if k == 0:
        return np.empty(0, dtype=np.int64)
    return rng.choice(n, size=k, replace=False, shuffle=False)


class NumpySimulation:
    """One scene (the dict of docs/scenes.md) stepped with NumPy.

    ``lattice`` (optional) is the initial state, copied; otherwise the scene's
    ``powerlaw`` initial grading is drawn. ``events`` picks event drawing (above).
    """

    def __init__(self, scene: Mapping, lattice: Optional[np.ndarray] = None, events: bool = False,
                 seed: Optional[int] = None):
        lat = scene["lattice"]
        self.nz, self.nx = int(lat["nz"]), int(lat["nx"])
        self.rng = np.random.default_rng(lat.get("seed", 0) if seed is None else seed)
        self.events = events
        self.dt = float(scene["time"]["dt"])
        self.dz = 1.0 / self.nz
        self.calibrated = scene.get("rates", {}).get("conversion", "calibrated") == "calibrated"
        g = np.abs(shear_rate(scene))
        if lattice is not None:
            self.s = np.array(lattice, dtype=np.float64, order="C", copy=True)
            if self.s.shape != (self.nz, self.nx):
                raise ValueError(f"lattice is {self.s.shape}, scene asks for {(self.nz, self.nx)}")
        else:
            ini = scene["initial"]
            if ini.get("kind") != "powerlaw":
                raise NotImplementedError("numpy_rules draws only the powerlaw initial grading")
            self.s = powerlaw(self.nz, self.nx, float(ini.get("alpha", -2.0)), self.rng)
        self.s_max = float(self.s.max())  # no size ever grows: a bound for segregation's thinning
        self.steps = 0
        self.crushes = self.segregation_swaps = self.mixing_swaps = 0
        self.cycles_done = 0

        self.comminution = self.segregation = self.mixing = False
        c = scene.get("comminution")
        if c is not None and c.get("k_b", 1.0) > 0:
            if c.get("neighbourhood", 1) != 1:
                raise NotImplementedError("numpy_rules: comminution.neighbourhood must be 1")
            if self.nx < 3:
                raise ValueError("comminution needs nx >= 3")
            self.comminution = True
            self.beta = float(c.get("beta", 0.2))
            b_dt = float(c.get("k_b", 1.0)) * g * self.dt
            self.p_break = -np.expm1(-b_dt) if self.calibrated else b_dt
            if self.p_break.max() > 1:
                raise ValueError("comminution: k_b |gdot| dt > 1 with the literal conversion")
        sg = scene.get("segregation")
        if sg is not None and sg.get("k_s", 1.0) > 0:
            if sg.get("mean", "row") != "row":
                raise NotImplementedError("numpy_rules: segregation.mean must be 'row'")
            self.segregation = True
            self.k_row = float(sg.get("k_s", 1.0)) * g / self.dz  # k_s |gdot_i| / dz
        mx = scene.get("mixing")
        if mx is not None and mx.get("D", 0.0) > 0:
            self.mixing = True
            lam = float(mx["D"]) * self.dt / self.dz**2
            self.p_mix = lam / (1.0 + lam) if self.calibrated else lam
            if self.p_mix > 1:
                raise ValueError("mixing: D dt / dz^2 > 1 with the literal conversion")
        self.cycles = scene.get("cycles", {}).get("count")

    # -- comminution -----------------------------------------------------------
    def eligible(self) -> np.ndarray:
        """|s - sbar| <= beta s with sbar the mean of the two x-neighbours (periodic)."""
        s = self.s
        m = np.empty_like(s)
        np.add(s[:, :-2], s[:, 2:], out=m[:, 1:-1])
        m[:, 0] = s[:, -1] + s[:, 1]
        m[:, -1] = s[:, -2] + s[:, 0]
        m *= 0.5
        m -= s
        np.abs(m, out=m)
        e = m <= self.beta * s
        e &= (self.p_break > 0)[:, None]
        return e

    def comminute(self, e: Optional[np.ndarray]) -> int:
        """Breaks eligible cells (judged before any breaks: synchronous); returns the count.
        With event drawing and no mask `e`, eligibility is judged at the candidates only."""
        s = self.s
        if self.events and e is None:
            nz, nx = s.shape
            pmax = float(self.p_break.max())
            pick = _choose(self.rng, nz * nx, pmax)
            if not np.all(self.p_break == pmax):
                pick = pick[self.rng.random(pick.size) * pmax < self.p_break[pick // nx]]
            i, j = np.divmod(pick, nx)
            x = s[i, j]
            sbar = 0.5 * (s[i, (j - 1) % nx] + s[i, (j + 1) % nx])
            pick = pick[np.abs(x - sbar) <= self.beta * x]
            flat = s.reshape(-1)
            flat[pick] = np.maximum(flat[pick] * (1.0 - self.rng.random(pick.size)), TINY)
            return int(pick.size)
        if self.events:
            idx = np.flatnonzero(e)
            pmax = float(self.p_break.max())
            pick = idx[_choose(self.rng, idx.size, pmax)]
            if not np.all(self.p_break == pmax):  # thinning where rows differ
                pick = pick[self.rng.random(pick.size) * pmax < self.p_break[pick // self.nx]]
            flat = s.reshape(-1)
            # 1 - U with U in [0, 1): a fraction in (0, 1], never 0.
            flat[pick] = np.maximum(flat[pick] * (1.0 - self.rng.random(pick.size)), TINY)
            return int(pick.size)
        brk = e & (self.rng.random(s.shape) < self.p_break[:, None])
        k = int(np.count_nonzero(brk))
        s[brk] = np.maximum(s[brk] * (1.0 - self.rng.random(k)), TINY)
        return k

    # -- segregation and mixing: brick-wall half-steps ----------------------------
    def _pairs(self, h: int):
        n = (self.nz - h) // 2
        return n, self.s[h:h + 2 * n:2], self.s[h + 1:h + 2 * n:2]

    def _swap(self, h: int, lo: np.ndarray, hi: np.ndarray, where) -> int:
        """Swaps the pairs `where` (a boolean mask over pairs, or flat pair indices)."""
        if isinstance(where, np.ndarray) and where.dtype == bool:
            t = lo[where]
            lo[where] = hi[where]
            hi[where] = t
            return int(t.size)
        nx = self.nx
        lo_flat = (h + 2 * (where // nx)) * nx + where % nx
        flat = self.s.reshape(-1)
        t = flat[lo_flat]
        flat[lo_flat] = flat[lo_flat + nx]
        flat[lo_flat + nx] = t
        return int(where.size)

    def segregate_half(self, h: int) -> int:
        if self.events:
            return self._segregate_half_events(h)
        n, lo, hi = self._pairs(h)
        if n == 0:
            return 0
        sbar = self.s.mean(axis=1)  # row means at the start of the half-step
        m_lo, m_hi = sbar[h:h + 2 * n:2, None], sbar[h + 1:h + 2 * n:2, None]
        if self.calibrated:
            m_lo = m_hi = 0.5 * (m_lo + m_hi)
        k_lo, k_hi = self.k_row[h:h + 2 * n:2, None], self.k_row[h + 1:h + 2 * n:2, None]
        c = k_lo * np.maximum(lo / m_lo - 1.0, 0.0) + k_hi * np.maximum(1.0 - hi / m_hi, 0.0)
        c *= self.dt
        c[lo <= hi] = 0.0  # only a larger cell below a smaller one can swap
        cmax = float(c.max())
        limit = 2.0 if self.calibrated else 1.0
        if cmax > limit:
            raise ValueError(f"segregation: c = rate*dt reaches {cmax:g} > {limit:g} at step {self.steps}")
        p = 2.0 * c / (2.0 + c) if self.calibrated else c
        return self._swap(h, lo, hi, self.rng.random(c.shape) < p)

    def _segregate_half_events(self, h: int) -> int:
        n, lo, hi = self._pairs(h)
        if n == 0:
            return 0
        nx = self.nx
        sbar = self.s.mean(axis=1)  # row means at the start of the half-step
        m_lo, m_hi = sbar[h:h + 2 * n:2], sbar[h + 1:h + 2 * n:2]
        if self.calibrated:
            m_lo = m_hi = 0.5 * (m_lo + m_hi)
        k_lo, k_hi = self.k_row[h:h + 2 * n:2], self.k_row[h + 1:h + 2 * n:2]
        c_bound = float(np.max(k_lo * np.maximum(self.s_max / m_lo - 1.0, 0.0) + k_hi)) * self.dt
        limit = 2.0 if self.calibrated else 1.0
        p_bound = min(1.0, 2.0 * c_bound / (2.0 + c_bound) if self.calibrated else c_bound)
        pick = _choose(self.rng, n * nx, p_bound)
        k, j = np.divmod(pick, nx)
        a, b = lo[k, j], hi[k, j]
        c = (k_lo[k] * np.maximum(a / m_lo[k] - 1.0, 0.0) + k_hi[k] * np.maximum(1.0 - b / m_hi[k], 0.0)) * self.dt
        c[a <= b] = 0.0
        # c is only known at the candidates: a c beyond the limit is caught where it is drawn
        if c.size and float(c.max()) > limit:
            raise ValueError(f"segregation: c = rate*dt reaches {float(c.max()):g} > {limit:g} at step {self.steps}")
        p = 2.0 * c / (2.0 + c) if self.calibrated else c
        keep = self.rng.random(pick.size) * p_bound < p  # thinning
        return self._swap(h, lo, hi, pick[keep])

    def mix_half(self, h: int) -> int:
        n, lo, hi = self._pairs(h)
        if n == 0:
            return 0
        if self.events:
            return self._swap(h, lo, hi, _choose(self.rng, n * self.nx, self.p_mix))
        return self._swap(h, lo, hi, self.rng.random((n, self.nx)) < self.p_mix)

    # -- steps and runs ------------------------------------------------------------
    def only_comminution(self) -> bool:
        return self.comminution and not self.segregation and not self.mixing

    def absorbing(self) -> bool:
        return self.only_comminution() and not self.eligible().any()

    def step(self) -> bool:
        """One step; False, changing nothing, at the absorbing state."""
        if self.comminution:
            if self.events and not self.only_comminution():
                self.crushes += self.comminute(None)
            else:
                e = self.eligible()
                if self.only_comminution() and not e.any():
                    return False
                self.crushes += self.comminute(e)
        if self.segregation:
            for h in (0, 1):
                self.segregation_swaps += self.segregate_half(h)
        if self.mixing:
            for h in (0, 1):
                self.mixing_swaps += self.mix_half(h)
        self.steps += 1
        return True

    def run(self, steps: int) -> "NumpySimulation":
        for _ in range(steps):
            if not self.step():
                break
        return self

    def run_to_absorbing(self, max_steps: int = 10**9) -> int:
        start = self.steps
        while self.steps - start < max_steps and self.step():
            pass
        return self.steps - start

    def run_cycles(self, n: int) -> "NumpySimulation":
        """Cycles of crushing: crush to the absorbing state, then shuffle every row."""
        for _ in range(n):
            if self.cycles is not None and self.cycles_done >= self.cycles:
                break
            self.run_to_absorbing()
            self.cycles_done += 1
            if self.cycles is None or self.cycles_done < self.cycles:
                self.rng.permuted(self.s, axis=1, out=self.s)
        return self

    @property
    def time(self) -> float:
        return self.steps * self.dt

    def row_mean(self) -> np.ndarray:
        return self.s.mean(axis=1)


def _selfcheck():  # pragma: no cover - python benchmarks/numpy_rules.py
    sc = {"lattice": {"nz": 6, "nx": 50, "seed": 3}, "time": {"dt": 0.01},
          "initial": {"kind": "powerlaw", "alpha": -2.0},
          "comminution": {"k_b": 1.0, "beta": 0.2}, "segregation": {"k_s": 1.0}, "mixing": {"D": 0.01}}
    for ev in (False, True):
        sim = NumpySimulation(sc, events=ev).run(20)
        print("events" if ev else "dense", sim.crushes, sim.segregation_swaps, sim.mixing_swaps,
              math.fsum(sim.row_mean()))


if __name__ == "__main__":  # pragma: no cover
    _selfcheck()
