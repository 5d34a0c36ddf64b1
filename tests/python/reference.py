"""A slow, plain NumPy/Python implementation of one grainca step, fed the same
counter-based draws as the engine (through ``grainca._core.philox``), so that the
C++ kernels can be checked cell for cell on small lattices. Written from
docs/model.md, not from the C++: where the two disagree, one of them is wrong."""

import math

import numpy as np

from grainca import _core

S = _core.streams
DBL_MIN = np.finfo(float).tiny
SPARSE_BELOW = 1.0 / 32.0
SEGREGATION_EVENTS_BELOW = 1.0 / 16.0
# Pair-rows the event layout drew by events and by words (the tests check both happen).
LAYOUT_USED = {"events": 0, "words": 0}
# Decisions of the 16-bit layout its leading half could not settle (the tests check one happens).
TIES = {"segregation": 0, "mixing": 0}
# The k_P of each pair of rows in the last step segregation took (pair_substeps).
PAIR_K = []


def events(p, n, seed, step, stream, half, line):
    """Positions (and draws) of a Bernoulli(p) process on 0..n-1 by geometric gaps."""
    log_q = math.log1p(-p)
    pos, k = -1, 0
    while True:
        w = _core.philox(seed, step, stream, half, line, k)
        k += 1
        gap = math.floor(math.log(u01_53(w[0], w[1])) / log_q)
        if not gap < n - pos - 1:
            return
        pos += 1 + gap
        yield pos, w


def word(seed, step, stream, half, i, j):
    """The 32-bit word of cell j: word (j % 64) // 16 of the draw with counter 16 (j // 64) + j % 16."""
    return _core.philox(seed, step, stream, half, i, 16 * (j // 64) + j % 16)[(j % 64) // 16]


def half(seed, step, stream, half_step, i, j):
    """16-bit layout: cell j's leading half h as the word h << 16. In a chunk of 128, cell
    16 k + l takes the high half of word k of the draw with counter 16 (j // 128) + l, cell
    64 + 16 k + l its low half."""
    m = j % 128
    w = _core.philox(seed, step, stream, half_step, i, 16 * (j // 128) + m % 16)[(m % 64) // 16]
    return w & 0xFFFF0000 if m < 64 else (w << 16) & 0xFFFFFFFF


def tie_low(seed, step, stream, half_step, i, j):
    """The low 16 bits of cell j's word: low half of word j % 4 of the draw j // 4 of the ties stream."""
    return _core.philox(seed, step, stream, half_step, i, j // 4)[j % 4] & 0xFFFF


def decision(swaps_at, scene, rule, key, step, stream, half_step, i, j):
    """A pair's decision swaps_at(w) on its 32-bit word w. rates.draw_bits = 32: w is the
    cell's word. 16: w = (h << 16) | low, h the cell's leading half and low from the rule's
    ties stream, drawn only when the decision depends on it (a tie)."""
    if scene["rates"]["draw_bits"] == 32:
        return swaps_at(word(key, step, stream, half_step, i, j))
    top = half(key, step, stream, half_step, i, j)
    if swaps_at(top) == swaps_at(top | 0xFFFF):
        return swaps_at(top)
    TIES[rule] += 1
    return swaps_at(top | tie_low(key, step, S[rule + "_ties"], half_step, i, j))


def u01(w):
    return (w + 0.5) * 2.0**-32


def u01_53(hi, lo):
    return ((((hi << 32) | lo) >> 12) + 0.5) * 2.0**-52


def row_sum(row):
    # The engine's fixed summation order: eight interleaved partial sums, fixed tree.
    acc = [0.0] * 8
    for j, x in enumerate(row):
        acc[j % 8] += float(x)
    return ((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7]))


def shear_rate(scene):
    nz = scene["lattice"]["nz"]
    prof = scene["shear"]["profile"]
    if prof == "simple":
        return [1.0] * nz
    if prof == "inclined":
        return [math.sqrt(1.0 - (i + 0.5) / nz) for i in range(nz)]
    return [float(x) for x in prof]


def _on(scene, rule, coefficient):
    return rule in scene and scene[rule][coefficient] > 0 and scene["lattice"]["nz"] > 1


def comminution(s, scene, step):
    seed = scene["lattice"]["seed"]
    p = scene["comminution"]
    dt = scene["time"]["dt"]
    n = p["neighbourhood"]
    nz, nx = s.shape
    g = shear_rate(scene)
    calibrated = scene["rates"]["conversion"] == "calibrated"
    old = s.copy()
    eligible = np.zeros(s.shape, bool)
    for i in range(nz):
        for j in range(nx):
            tot = 0.0
            for k in range(n, 0, -1):
                tot += old[i, (j - k) % nx]
            for k in range(1, n + 1):
                tot += old[i, (j + k) % nx]
            sbar = tot / (2 * n)
            eligible[i, j] = abs(old[i, j] - sbar) <= p["beta"] * old[i, j]
    breaks = 0
    closed = not (_on(scene, "segregation", "k_s") or _on(scene, "mixing", "D"))
    for i in range(nz):
        b_dt = p["k_b"] * abs(g[i]) * dt
        prob = -math.expm1(-b_dt) if calibrated else b_dt
        if prob <= 0:
            continue
        if closed:
            # events over the row's eligible cells, in increasing j
            cells = [j for j in range(nx) if eligible[i, j]]
            for k, w in events(prob, len(cells), seed, step, S["comminution_events"], 0, i):
                j = cells[k]
                s[i, j] = max(u01_53(w[2], w[3]) * s[i, j], DBL_MIN)
                breaks += 1
            continue
        if prob < SPARSE_BELOW:
            # candidate breaks by geometric gaps over the row; a candidate on an eligible cell breaks
            for j, w in events(prob, nx, seed, step, S["comminution_events"], 0, i):
                if eligible[i, j]:
                    s[i, j] = max(u01_53(w[2], w[3]) * s[i, j], DBL_MIN)
                    breaks += 1
            continue
        for j in range(nx):
            if eligible[i, j] and u01(word(seed, step, S["comminution_break"], 0, i, j)) < prob:
                f = _core.philox(seed, step, S["comminution_fragment"], 0, i, j)
                s[i, j] = max(u01_53(f[0], f[1]) * s[i, j], DBL_MIN)
                breaks += 1
    return eligible, breaks


def _mean(s, i, j, mode, row_means):
    nz, nx = s.shape
    if mode == "row":
        return row_means[i]
    if mode == "x-neighbours":
        return 0.5 * (s[i, (j - 1) % nx] + s[i, (j + 1) % nx])
    if i == 0:
        return s[1, j]
    if i == nz - 1:
        return s[nz - 2, j]
    return 0.5 * (s[i - 1, j] + s[i + 1, j])


def _pair_c(s, lo, j, mode, row_means, k_s, g, dz, dt, calibrated):
    """c = r dt of the pair (lo, lo + 1) in column j (0 unless s_lo > s_hi)."""
    s_lo, s_hi = s[lo, j], s[lo + 1, j]
    if not s_lo > s_hi:
        return 0.0
    m_lo = _mean(s, lo, j, mode, row_means)
    m_hi = _mean(s, lo + 1, j, mode, row_means)
    if calibrated:
        inv_lo = inv_hi = 1.0 / (0.5 * (m_lo + m_hi))
    else:
        inv_lo, inv_hi = 1.0 / m_lo, 1.0 / m_hi
    # s/m as s * (1/m), and the rate coefficients times dt, as the engine does
    return (k_s * abs(g[lo]) / dz * dt) * max(s_lo * inv_lo - 1.0, 0.0) + \
        (k_s * abs(g[lo + 1]) / dz * dt) * max(1.0 - s_hi * inv_hi, 0.0)


def pair_substeps(s, scene):
    """The sub-steps of each pair of rows (lower row lo = 0 .. nz - 2) for this step, from
    the pair c (time.dt) on the state at the start of the rule, 1 up to segregation.c_max,
    else ceil(c / c_max): per band (segregation.substep_k = "band") each pair-row's from its
    own largest c, raised to a power of two; lattice-wide ("lattice", or a scene without the
    key) all the one k of the largest c over every pair-row."""
    p = scene["segregation"]
    nz, nx = s.shape
    if p["substeps"] == "off":
        return [1] * (nz - 1)
    dz = 1.0 / nz
    g = shear_rate(scene)
    calibrated = scene["rates"]["conversion"] == "calibrated"
    row_means = [row_sum(s[i]) / nx for i in range(nz)]
    c = [max((_pair_c(s, lo, j, p["mean"], row_means, p["k_s"], g, dz, scene["time"]["dt"], calibrated)
              for j in range(nx)), default=0.0) for lo in range(nz - 1)]

    def k_of(x):
        return 1 if x <= p["c_max"] else math.ceil(x / p["c_max"])

    if p.get("substep_k", "lattice") == "band":
        return [1 << (k_of(x) - 1).bit_length() for x in c]
    return [k_of(max(c, default=0.0))] * (nz - 1)


def substeps(s, scene):
    """The step's sub-steps K: the largest of pair_substeps (every pair-row's, lattice-wide)."""
    return max(pair_substeps(s, scene), default=1)


def _active(ks, K, q, lo):
    """Whether pair-row lo takes part in sub-step q of K, and as which of its own: its
    sub-step q / (K / k_P) of k_P when q is a multiple of K / k_P."""
    every = K // ks[lo]
    return q % every == 0, q // every


def _segregation_setup(s, scene):
    """What both layouts of segregation read from the scene: seed, k_s, sizes, dz, shear,
    conversion, the largest c the conversion represents."""
    nz, nx = s.shape
    calibrated = scene["rates"]["conversion"] == "calibrated"
    return (scene["lattice"]["seed"], scene["segregation"]["k_s"], nz, nx, 1.0 / nz, shear_rate(scene), calibrated,
            2.0 if calibrated else 1.0)


def _substep_draws(seed, k, q):
    """Key and stream of sub-step q of k: the run seed's segregation stream unsplit, else
    sub-step q's own key (words 0-1 of the run seed's segregation_substep draw at step q)."""
    if k == 1:
        return seed, S["segregation"]
    w = _core.philox(seed, q, S["segregation_substep"], 0, 0, 0)
    return w[0] | (w[1] << 32), S["segregation_substep"]


def _swaps_at(c, calibrated):
    """The decision on a word w of a pair with c (clipped): u < 2c/(2+c) taken without the division, or u < c."""
    if calibrated:
        return lambda w: u01(w) * (2.0 + c) < 2.0 * c
    return lambda w: u01(w) < c


def segregation(s, scene, step):
    """One step of segregation: K sub-steps, in each both half-steps, each over the
    pair-rows taking part in that sub-step (all of them lattice-wide), pair-row lo with
    dt / k_P and the draws of its own sub-step. Returns (swaps, K); PAIR_K holds the k_P."""
    seed, k_s, nz, nx, dz, g, calibrated, limit = _segregation_setup(s, scene)
    mode = scene["segregation"]["mean"]
    ks = pair_substeps(s, scene)
    K = max(ks, default=1)
    PAIR_K[:] = ks
    dt_step = scene["time"]["dt"]
    p = scene["segregation"]
    if p.get("draws", "dense") == "auto" and p["substeps"] == "auto" and mode == "row":
        return _segregation_events(s, scene, step, ks, K), K
    swaps = 0
    for q in range(K):
        for h in (0, 1):
            row_means = [row_sum(s[i]) / nx for i in range(nz)]
            decide = []
            for lo in range(h, nz - 1, 2):
                active, q_own = _active(ks, K, q, lo)
                if not active:
                    continue
                key, stream = _substep_draws(seed, ks[lo], q_own)
                dt = dt_step if ks[lo] == 1 else dt_step / ks[lo]
                for j in range(nx):
                    c = _pair_c(s, lo, j, mode, row_means, k_s, g, dz, dt, calibrated)
                    if c == 0.0:
                        continue
                    c = min(c, limit)  # saturates at p = 1
                    if decision(_swaps_at(c, calibrated), scene, "segregation", key, step, stream, h, lo, j):
                        decide.append((lo, j))
            for lo, j in decide:
                s[lo, j], s[lo + 1, j] = s[lo + 1, j], s[lo, j]
                swaps += 1
    return swaps, K


def _segregation_events(s, scene, step, ks, K):
    """The event layout (segregation.draws = "auto", row means, sub-steps on): row sums,
    largest and smallest sizes taken once at the start of the rule and kept through the
    step as swaps happen; per pair of rows a bound c_B from them; candidates at
    p(c_B) by geometric gaps, each kept with probability p(c)/p(c_B), when
    p(c_B) < 1/16, else one word per pair as in the dense layout."""
    seed, k_s, nz, nx, dz, g, calibrated, lim = _segregation_setup(s, scene)
    alpha = 2.0 if calibrated else 1.0
    beta = alpha - 1.0
    total = [row_sum(s[i]) for i in range(nz)]
    top = [float(s[i].max()) for i in range(nz)]
    bottom = [float(s[i].min()) for i in range(nz)]
    swaps = 0

    def p_of(c):
        c = min(c, lim)
        return alpha * c / (alpha + beta * c)

    for q in range(K):
        for h in (0, 1):
            for lo in range(h, nz - 1, 2):
                active, q_own = _active(ks, K, q, lo)
                if not active:
                    continue
                key, stream = _substep_draws(seed, ks[lo], q_own)
                dt = scene["time"]["dt"] if ks[lo] == 1 else scene["time"]["dt"] / ks[lo]
                hi = lo + 1
                if calibrated:
                    inv_lo = inv_hi = 1.0 / (0.5 * (total[lo] / nx + total[hi] / nx))
                else:
                    inv_lo, inv_hi = 1.0 / (total[lo] / nx), 1.0 / (total[hi] / nx)
                k_lo, k_hi = k_s * abs(g[lo]) / dz * dt, k_s * abs(g[hi]) / dz * dt

                def c_of(x, y):
                    return k_lo * max(x * inv_lo - 1.0, 0.0) + k_hi * max(1.0 - y * inv_hi, 0.0)

                cb = c_of(top[lo], bottom[hi])
                if not cb > 0:
                    continue
                pb = p_of(cb)
                chosen = []
                LAYOUT_USED["events" if pb < SEGREGATION_EVENTS_BELOW else "words"] += 1
                if pb < SEGREGATION_EVENTS_BELOW:
                    for j, w in events(pb, nx, key, step, S["segregation_events"], h, lo):
                        x, y = s[lo, j], s[hi, j]
                        if x > y and u01_53(w[2], w[3]) * pb < p_of(c_of(x, y)):
                            chosen.append(j)
                else:
                    for j in range(nx):
                        x, y = s[lo, j], s[hi, j]
                        if not x > y:
                            continue
                        c = min(c_of(x, y), lim)
                        if decision(_swaps_at(c, calibrated), scene, "segregation", key, step, stream, h, lo, j):
                            chosen.append(j)
                for j in chosen:  # in increasing j: each swap updates both rows' kept statistics
                    x, y = float(s[lo, j]), float(s[hi, j])
                    d = y - x
                    total[lo] = total[lo] + d
                    total[hi] = total[hi] - d
                    bottom[lo] = min(bottom[lo], y)
                    top[hi] = max(top[hi], x)
                    s[lo, j], s[hi, j] = y, x
                    swaps += 1
    return swaps


def mixing(s, scene, step):
    seed = scene["lattice"]["seed"]
    dt = scene["time"]["dt"]
    nz, nx = s.shape
    dz = 1.0 / nz
    lam = scene["mixing"]["D"] * dt / (dz * dz)
    prob = lam / (1.0 + lam) if scene["rates"]["conversion"] == "calibrated" else lam
    swaps = 0
    for h in (0, 1):
        if prob < SPARSE_BELOW:
            for lo in range(h, nz - 1, 2):
                for j, _ in events(prob, nx, seed, step, S["mixing_events"], h, lo):
                    s[lo, j], s[lo + 1, j] = s[lo + 1, j], s[lo, j]
                    swaps += 1
            continue
        for lo in range(h, nz - 1, 2):
            for j in range(nx):
                if decision(lambda w: u01(w) < prob, scene, "mixing", seed, step, S["mixing"], h, lo, j):
                    s[lo, j], s[lo + 1, j] = s[lo + 1, j], s[lo, j]
                    swaps += 1
    return swaps


def step(s, scene, n):
    """One step of the scene (a canonical dict) on lattice s, in place; returns the
    step's segregation sub-steps (1 without segregation)."""
    k = 1
    if "comminution" in scene and scene["comminution"]["k_b"] > 0:
        comminution(s, scene, n)
    if "segregation" in scene and scene["segregation"]["k_s"] > 0 and s.shape[0] > 1:
        _, k = segregation(s, scene, n)
    if "mixing" in scene and scene["mixing"]["D"] > 0 and s.shape[0] > 1:
        mixing(s, scene, n)
    return k
