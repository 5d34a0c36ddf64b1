// Segregation's kernels (the maths is at the top of segregation.hpp): the conversion and
// the pair rate, each written once and called by every layout; the decisions of a chunk
// of pairs on its 32-bit words or 16-bit halves; and the three half-step layouts (row
// means, events, neighbour means) over what they share, the rates of one state
// (SegregationHalfSteps). The sub-steps that call them are planned in
// segregation_substeps.hpp.
// Every expression here is the engine's arithmetic bit for bit (the reference
// implementation, tests/python/reference.py, does the same operations in the same
// order): change one only together with the reference, and a change of bits breaks the
// v0.1.0 fixtures' resumption (tests/fixtures) and the same-bits check (tools/hash_outputs.py).
#pragma once

#include "band.hpp"
#include "lattice.hpp"
#include "parallel.hpp"
#include "params.hpp"
#include "random.hpp"
#include "segregation_events.hpp"
#include "show.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

namespace grainca {

// The mean size sbar a cell compares itself with (scene segregation.mean).
enum class SegregationMean { row, x_neighbours, z_neighbours };

// The largest c each conversion can represent as a probability.
inline double segregation_c_limit(Conversion conv) { return conv == Conversion::calibrated ? 2.0 : 1.0; }

// The conversion of c = r dt to a swap probability, p = alpha c / (alpha + beta c) with c at
// most lim: calibrated p = 2c / (2 + c) (alpha = 2, beta = 1, lim = 2), literal p = c
// (alpha = 1, beta = 0, lim = 1), one expression for both, bit for bit. A dilute intruder on
// the brick-wall pairing moves 2p / (2 - p) dz per step, which the calibrated form makes c.
// A decision on a uniform u is u (alpha + beta c) < alpha c: no division (the reference
// implementation does the same). The templates take doubles and vectors of them alike.
// The kernels take it, and SegregationPairRow, by reference: they are target_clones, so
// never inlined, and a struct of more than 16 bytes by value is copied at every call
// (0.8% more instructions per cell-update, callgrind, than the scalars it replaced).
struct SegregationConversion {
    explicit SegregationConversion(Conversion conv_)
        : conv(conv_), alpha(conv_ == Conversion::calibrated ? 2.0 : 1.0), beta(alpha - 1.0), lim(segregation_c_limit(conv_)) {}
    Conversion conv;
    double alpha, beta, lim;

    // c at most lim: p = 1 there (a c beyond it is refused in the strict mode). In place, and
    // the decision into an argument, for doubles and vectors alike (GCC/Clang vector
    // extensions; by reference, since a vector passed or returned by value changes the ABI
    // between a kernel's clones).
    template <class T>
    void clamp(T& c) const { c = c < lim ? c : lim; }
    // p = num / den of a clamped c: the one expression of the conversion.
    template <class T>
    void terms(const T& c, T& num, T& den) const {
        num = alpha * c;
        den = alpha + beta * c;
    }
    // The decision on a uniform u of a clamped c, u < p without a division: u den < num.
    template <class T, class S>
    void decide(const T& u, const T& c, S& swap) const {
        T num, den;
        terms(c, num, den);
        swap = u * den < num;
    }
    double clamped(double c) const {
        clamp(c);
        return c;
    }
    // p of a clamped c.
    double probability(double c) const {
        double num, den;
        terms(c, num, den);
        return num / den;
    }

    // 1 / the means the two cells of a pair compare themselves with (own means m_lo, m_hi):
    // calibrated, both the shared mean (m_lo + m_hi) / 2, which removes the O(c) bias of own
    // means in a mixture; literal, the paper's own means.
    void inverse_means(double m_lo, double m_hi, double& inv_lo, double& inv_hi) const {
        if (conv == Conversion::calibrated) {
            inv_lo = inv_hi = 1.0 / (0.5 * (m_lo + m_hi));
        } else {
            inv_lo = 1.0 / m_lo;
            inv_hi = 1.0 / m_hi;
        }
    }
};

// p(c) of a conversion, for c up to its limit.
inline double segregation_probability(double c, Conversion conv) { return SegregationConversion(conv).probability(c); }

// c beyond what the conversion can represent: name the parameter and its bound.
inline ProbabilityError segregation_too_fast(Conversion conv, double c, double dt, const std::string& where) {
    const double limit = segregation_c_limit(conv);
    const std::string what = conv == Conversion::literal ? "with rates.conversion = \"literal\", p = rate*dt reaches "
                                                         : "c = rate*dt reaches ";
    return ProbabilityError("segregation: " + what + show_number(c) + " > " + show_number(limit) + " " + where +
                            "; the largest admissible time.dt is " + show_number(dt * limit / c));
}

// What the pair rate of two rows (lower lo, upper hi) reads in one half-step: each row's
// k = k_s |gdot| dt / dz (dt a sub-step's) and the inverse means of the conversion.
struct SegregationPairRow {
    double k_lo, k_hi, inv_lo, inv_hi;
    // The pair rate c = k_lo max(x / m_lo - 1, 0) + k_hi max(1 - y / m_hi, 0) of a lower
    // size x and an upper size y, without the x > y a swap also needs (a bound passes the
    // rows' extremes here). Selects rather than std::max, so that the loops vectorise.
    double c(double x, double y) const {
        const double rise = x * inv_lo - 1.0, sink = 1.0 - y * inv_hi;
        return k_lo * (rise > 0.0 ? rise : 0.0) + k_hi * (sink > 0.0 ? sink : 0.0);
    }
};

// One pair's decision on its 32-bit word w (0 or -1).
inline std::int64_t segregation_decision(std::uint32_t w, double c, const SegregationConversion& conv) {
    bool swap;
    conv.decide(u01_signed(w), conv.clamped(c), swap);
    return -static_cast<std::int64_t>(swap);
}

// segregation_decision of n pairs on their words (the 32-bit layout).
GRAINCA_KERNEL inline void segregation_decide_words(const std::uint32_t* __restrict w, const double* __restrict c,
                                                    std::int64_t* __restrict mask, Index n, const SegregationConversion& conv) {
    for (Index j = 0; j < n; ++j) {
        bool swap;
        conv.decide(u01_signed(w[j]), conv.clamped(c[j]), swap);
        mask[j] = -static_cast<std::int64_t>(swap);
    }
}

// The first stage of the 16-bit layout on leading halves h (as h << 16): a pair swaps where
// even the largest word of its half (h | 0xffff) swaps. The decision is monotone in the
// word (u01 and the rounding of a product are), so where the smallest (h) does not swap
// either, no low half can make it; returns whether some pair is a tie (h swaps, h | 0xffff
// does not), which only its low half settles.
// In vectors of four (GCC/Clang vector extensions, loaded by memcpy in place): GCC's own
// vectorisation of the loop took 25 instructions per four pairs, these 18. The largest
// word's u is the smallest's plus 65535 / 2^32, exactly (both have at most 33 significant
// bits), which saves its conversion.
GRAINCA_KERNEL inline bool segregation_decide_leading(const std::uint32_t* __restrict h, const double* __restrict c,
                                                      std::int64_t* __restrict mask, Index n, const SegregationConversion& conv) {
    typedef std::int32_t I4 __attribute__((vector_size(16)));
    typedef double D4 __attribute__((vector_size(32)));
    typedef std::int64_t L4 __attribute__((vector_size(32)));
    L4 any_tie = {0, 0, 0, 0};
    Index j = 0;
    for (; j + 4 <= n; j += 4) {
        I4 hv;
        D4 cv;
        std::memcpy(&hv, h + j, sizeof hv);
        std::memcpy(&cv, c + j, sizeof cv);
        hv ^= static_cast<std::int32_t>(0x80000000u);  // as u01_signed
        const D4 u_min = (__builtin_convertvector(hv, D4) + 2147483648.5) * 0x1p-32;
        const D4 u_max = u_min + 65535.0 * 0x1p-32;
        conv.clamp(cv);
        L4 all, any;
        conv.decide(u_max, cv, all);
        conv.decide(u_min, cv, any);
        std::memcpy(mask + j, &all, sizeof all);
        any_tie |= any ^ all;
    }
    std::int64_t ties = any_tie[0] | any_tie[1] | any_tie[2] | any_tie[3];
    for (; j < n; ++j) {
        const double cj = conv.clamped(c[j]);
        bool swap_max, swap_min;
        conv.decide(u01_signed(h[j] | 0xffffu), cj, swap_max);
        conv.decide(u01_signed(h[j]), cj, swap_min);
        const std::int64_t all = -static_cast<std::int64_t>(swap_max), any = -static_cast<std::int64_t>(swap_min);
        mask[j] = all;
        ties |= any & ~all;
    }
    return ties != 0;
}

// The 16-bit layout's decisions: segregation_decision of the word h | low(j), where low(j),
// the pair's low 16 bits, is asked for only on a tie (probability at most 2^-16 a pair).
template <class Low>
inline void segregation_decide_halves(const std::uint32_t* h, const double* c, std::int64_t* mask, Index n,
                                      const SegregationConversion& conv, Low&& low) {
    if (!segregation_decide_leading(h, c, mask, n, conv)) return;
    for (Index j = 0; j < n; ++j)  // rare: one chunk in 500 to 1000 meets a tie
        if (segregation_decision(h[j], c[j], conv) != segregation_decision(h[j] | 0xffffu, c[j], conv))
            mask[j] = segregation_decision(h[j] | low(j), c[j], conv);
}

namespace detail {
// Vector types of four doubles (GCC/Clang vector extensions, which every clone
// lowers to its own width): the compiler does not vectorise these reductions itself.
// (Loaded by memcpy in place: a function returning one would change the ABI per clone.)
typedef double SegV4 __attribute__((vector_size(32)));

// c of each pair of a chunk (0 where s_lo <= s_hi); returns the largest.
// The maximum in vectors of four (order does not matter to a maximum), so that both
// loops vectorise.
GRAINCA_KERNEL inline double segregation_pair_rates(const double* __restrict a, const double* __restrict b,
                                                    double* __restrict c, Index n, const SegregationPairRow& row) {
    for (Index j = 0; j < n; ++j) {
        const double r = row.c(a[j], b[j]);
        c[j] = a[j] > b[j] ? r : 0.0;
    }
    SegV4 m0 = {0, 0, 0, 0}, m1 = m0;
    Index j = 0;
    for (; j + 8 <= n; j += 8) {
        SegV4 x, y;
        std::memcpy(&x, c + j, sizeof x);
        std::memcpy(&y, c + j + 4, sizeof y);
        m0 = x > m0 ? x : m0;
        m1 = y > m1 ? y : m1;
    }
    double top = 0;
    for (int k = 0; k < 4; ++k) {
        top = m0[k] > top ? m0[k] : top;
        top = m1[k] > top ? m1[k] : top;
    }
    for (; j < n; ++j) top = c[j] > top ? c[j] : top;
    return top;
}

// A row's largest and smallest size.
GRAINCA_KERNEL inline void segregation_row_range(const double* __restrict r, Index nx, double& top, double& bottom) {
    SegV4 hi0 = {r[0], r[0], r[0], r[0]}, hi1 = hi0, lo0 = hi0, lo1 = hi0;
    Index j = 0;
    for (; j + 8 <= nx; j += 8) {
        SegV4 x, y;
        std::memcpy(&x, r + j, sizeof x);
        std::memcpy(&y, r + j + 4, sizeof y);
        hi0 = x > hi0 ? x : hi0;
        hi1 = y > hi1 ? y : hi1;
        lo0 = x < lo0 ? x : lo0;
        lo1 = y < lo1 ? y : lo1;
    }
    top = bottom = r[0];
    for (int k = 0; k < 4; ++k) {
        top = hi0[k] > top ? hi0[k] : top;
        top = hi1[k] > top ? hi1[k] : top;
        bottom = lo0[k] < bottom ? lo0[k] : bottom;
        bottom = lo1[k] < bottom ? lo1[k] : bottom;
    }
    for (; j < nx; ++j) {
        top = r[j] > top ? r[j] : top;
        bottom = r[j] < bottom ? r[j] : bottom;
    }
}
}  // namespace detail

// Whose draws a sub-step takes: the run seed's segregation stream, or a sub-step key's.
struct SegregationDrawKey {
    std::uint64_t key;
    Stream stream;
};

// Which pair-rows take part in one sub-step q of a step, with which dt and draws
// (segregation.hpp: one_step). Lattice-wide (k == nullptr): every pair-row, with dt and d.
// Per band: pair-row g (global lower row) has its own k_P = k[g], a power of two dividing
// the step's K, and takes part in sub-step q when q % (K / k_P) == 0, as its own sub-step
// q_P = q / (K / k_P) of k_P, with dt_step / k_P (dt_step itself when k_P = 1) and the
// draws of that sub-step: the run seed's segregation stream when k_P = 1, else the key of
// its q_P (keys[q_P], random.hpp: substep_key), so a pair-row's draws depend on its own
// k_P alone, and a pair-row of k_P = K draws as the lattice-wide k = K does.
struct SegregationSubstep {
    double dt;                         // lattice-wide: the sub-step's dt
    SegregationDrawKey d;              // lattice-wide: its draws; per band: those of k_P = 1
    const std::uint32_t* k = nullptr;  // per band: k_P of each pair-row
    std::uint64_t K = 1, q = 0;
    double dt_step = 0;                // per band: time.dt
    const std::uint64_t* keys = nullptr;  // per band: substep_key(seed, q') for q' < K

    bool active(Index g) const { return !k || q % (K / k[g]) == 0; }
    double dt_of(Index g) const { return !k ? dt : k[g] == 1 ? dt_step : dt_step / static_cast<double>(k[g]); }
    SegregationDrawKey key_of(Index g) const {
        if (!k || k[g] == 1) return d;
        return SegregationDrawKey{keys[q / (K / k[g])], Stream::segregation_substep};
    }
};

// The half-steps of segregation on one process's band, and the rates of the state they
// share with the sub-step planning: each row's k_s |gdot| / dz, the means the conversion
// compares with, and the row statistics (sums and extremes) the event layout keeps
// through a step. Each layout returns the swaps of the pairs this process counts; in
// the strict mode (substeps = "off") it refuses a c beyond what the conversion allows.
class SegregationHalfSteps {
  public:
    SegregationHalfSteps(SegregationMean mean, Conversion conv, std::vector<double> k_row, bool strict, bool bits16,
                         bool events)
        : mean_(mean), conv_(conv), strict_(strict), bits16_(bits16), events_(events), k_row_(std::move(k_row)) {}

    SegregationMean mean() const { return mean_; }
    const SegregationConversion& conversion() const { return conv_; }
    bool events() const { return events_; }
    const Band& band() const { return band_; }
    void set_band(const Band& band) { band_ = band; }

    // Cells per chunk of the half-steps: 64 words, or 128 half-words in the 16-bit layout.
    static constexpr int L = 16;  // Philox lanes per chunk: 64 cells (128 in the 16-bit layout)
    static constexpr Index max_chunk = 8 * L;
    Index chunk_cells() const { return bits16_ ? 8 * L : 4 * L; }

    // One half-step h of the scene's layout in sub-step sub (its pair-rows, their dt and
    // draws); dt_step (time.dt) names the admissible dt when the strict mode refuses.
    // means_current: the row means already describe this state (row_stats ran on it).
    std::uint64_t half_step(Lattice& s, const SegregationSubstep& sub, std::uint64_t step, std::uint32_t h, double dt_step,
                            int threads, Collective& coll, bool means_current) {
        if (events_) {
            refresh_halo_tracked(s, coll);
            return event_half_step(s, sub, step, h, threads);
        }
        coll.refresh_halo(s, band_);
        return mean_ == SegregationMean::row ? row_half_step(s, sub, step, h, dt_step, threads, coll, means_current)
                                             : generic_half_step(s, sub, step, h, dt_step, threads, coll);
    }

    // What the pair rate of pair-row g (global lower row) reads, from the rows' own means.
    SegregationPairRow pair_row(Index g, double m_lo, double m_hi, double dt) const {
        SegregationPairRow r;
        conv_.inverse_means(m_lo, m_hi, r.inv_lo, r.inv_hi);
        r.k_lo = k_row_[g] * dt;
        r.k_hi = k_row_[g + 1] * dt;
        return r;
    }
    // pair_row on the row means (row_means()).
    SegregationPairRow row_pair_row(Index g, double dt) const {
        const Index lo = g - band_.offset;
        return pair_row(g, row_mean_[lo], row_mean_[lo + 1], dt);
    }

    // The largest c (with dt) of the chunk of pairs with lower row g (global) from column
    // j0, 4 L of them: the half-steps' own rate loop, on the current row means.
    double chunk_c(const Lattice& s, Index g, Index j0, double dt) const {
        const Index nx = s.cols(), lo = g - band_.offset, n = std::min<Index>(4 * L, nx - j0);
        const double* a = s.data() + lo * nx + j0;
        double c[4 * L];
        return detail::segregation_pair_rates(a, a + nx, c, n, row_pair_row(g, dt));
    }

    // c of the pair whose lower row is local row lo, in column j (any mean).
    double c_of(const Lattice& s, Index lo, Index j, double dt) const {
        const Index nx = s.cols(), g = lo + band_.offset;
        const double s_lo = s.data()[lo * nx + j], s_hi = s.data()[(lo + 1) * nx + j];
        if (!(s_lo > s_hi)) return 0;
        return pair_row(g, own_mean(s, lo, j), own_mean(s, lo + 1, j), dt).c(s_lo, s_hi);
    }

    // The row means of this state (row means only; nothing for neighbour means). Given a
    // sub-step and the pairs of its half-step, only the rows of its active pair-rows, the
    // only ones it reads (each row's mean is its own sum: the same bits either way).
    void prepare_means(const Lattice& s, int threads, const SegregationSubstep* sub = nullptr, Band::Pairs pr = {}) {
        if (mean_ != SegregationMean::row) return;
        row_mean_.resize(static_cast<std::size_t>(s.rows()));
        if (!sub || !sub->k) return row_means(s.data(), s.rows(), s.cols(), row_mean_.data(), threads);
        const Index nx = s.cols(), off = band_.offset;
#pragma omp parallel for schedule(static) num_threads(threads)
        for (Index k = 0; k < pr.count; ++k) {
            const Index g = pr.lo0 + 2 * k, lo = g - off;
            if (!sub->active(g)) continue;
            for (Index i = lo; i <= lo + 1; ++i) row_mean_[i] = row_sum(s.data() + i * nx, nx) / static_cast<double>(nx);
        }
    }

    // Row means (as prepare_means, bit for bit) and each local row's sum, largest and
    // smallest size: the bound on c (segregation_substeps.hpp) reads them at the start of
    // a step, and the event layout keeps them through it.
    void row_stats(const Lattice& s, int threads) {
        const Index rows = s.rows(), nx = s.cols();
        row_mean_.resize(static_cast<std::size_t>(rows));
        stats_.sum.resize(static_cast<std::size_t>(rows));
        stats_.top.resize(static_cast<std::size_t>(rows));
        stats_.bottom.resize(static_cast<std::size_t>(rows));
#pragma omp parallel for schedule(static) num_threads(threads)
        for (Index i = 0; i < rows; ++i) {
            const double* r = s.data() + i * nx;
            const double sum = row_sum(r, nx);
            row_mean_[i] = sum / static_cast<double>(nx);
            stats_.sum[i] = sum;
            detail::segregation_row_range(r, nx, stats_.top[i], stats_.bottom[i]);
        }
    }
    const RowStats& stats() const { return stats_; }

  private:
    // Row means: every decision of a pair reads only the pair's two cells and the
    // two row means, so each chunk is decided and swapped in one pass.
    std::uint64_t row_half_step(Lattice& s, const SegregationSubstep& sub, std::uint64_t step, std::uint32_t h,
                                double dt_step, int threads, Collective& coll, bool means_current) {
        const Band::Pairs pr = band_.pairs(h);
        const Index cw = chunk_cells(), nx = s.cols(), npairs = pr.count, nchunks = (nx + cw - 1) / cw, off = band_.offset;
        if (!means_current) prepare_means(s, threads, &sub, pr);
        std::uint64_t swaps = 0;
        double cmax = 0;
#pragma omp parallel for collapse(2) schedule(static) reduction(+ : swaps) reduction(max : cmax) num_threads(threads)
        for (Index k = 0; k < npairs; ++k)
            for (Index ch = 0; ch < nchunks; ++ch) {
                const Index g = pr.lo0 + 2 * k, lo = g - off, j0 = ch * cw, n = std::min<Index>(cw, nx - j0);
                if (!sub.active(g)) continue;
                double* a = s.data() + lo * nx + j0;
                double* b = a + nx;
                double c[max_chunk];
                const double chunk_max = detail::segregation_pair_rates(a, b, c, n, row_pair_row(g, sub.dt_of(g)));
                cmax = std::max(cmax, chunk_max);
                if (!(chunk_max > 0)) continue;
                std::int64_t mask[max_chunk];
                decide_chunk(sub.key_of(g), step, h, g, j0, c, mask, n);
                const std::uint64_t m = swap_where(a, b, mask, n);
                swaps += band_.counts(g) ? m : 0;
            }
        // Found only once the half-step is done: the simulation then refuses to go on.
        if (strict_) {
            cmax = coll.max(cmax);
            if (cmax > conv_.lim) throw segregation_too_fast(conv_.conv, cmax, dt_step, "at step " + std::to_string(step));
        }
        return swaps;
    }

    // The event layout's half-step (segregation_events.hpp): each pair-row, whole, on one
    // thread, its means from the kept sums, by events below the bound's threshold and by
    // one word per pair above it; every swap updates the kept statistics.
    std::uint64_t event_half_step(Lattice& s, const SegregationSubstep& sub, std::uint64_t step, std::uint32_t h,
                                  int threads) {
        const Band::Pairs pr = band_.pairs(h);
        const Index cw = chunk_cells(), nx = s.cols(), npairs = pr.count, off = band_.offset;
        const SegregationConversion conv = conv_;
        const double n = static_cast<double>(nx);
        std::uint64_t swaps = 0;
#pragma omp parallel for schedule(static) reduction(+ : swaps) num_threads(threads)
        for (Index k = 0; k < npairs; ++k) {
            const Index g = pr.lo0 + 2 * k, lo = g - off;
            if (!sub.active(g)) continue;
            const SegregationDrawKey d = sub.key_of(g);
            const SegregationPairRow row = pair_row(g, stats_.sum[lo] / n, stats_.sum[lo + 1] / n, sub.dt_of(g));
            double cb = row.c(stats_.top[lo], stats_.bottom[lo + 1]);
            if (!(cb > 0)) continue;
            conv.clamp(cb);
            const double pb = conv.probability(cb);
            double* a = s.data() + lo * nx;
            double* b = a + nx;
            double sum_lo = stats_.sum[lo], sum_hi = stats_.sum[lo + 1], bottom_lo = stats_.bottom[lo],
                   top_hi = stats_.top[lo + 1];
            std::uint64_t m = 0;
            if (pb < segregation_events_below) {
                // The events of for_each_event (random.hpp), bit for bit, sixteen at a time:
                // first their positions (the logarithms are independent, so they overlap),
                // then the candidates, decided and swapped without branches, because a
                // branch on a cell just loaded stalls on the load and mispredicts half the time.
                const double log_q = std::log1p(-pb);
                const std::uint32_t c3 = counter3(step, Stream::segregation_events, h);
                std::int64_t pos = -1;
                for (std::uint64_t k0 = 0, more = 1; more; k0 += 16) {
                    std::uint32_t w[4][16];
                    philox_lanes<16>(d.key, static_cast<std::uint32_t>(k0), static_cast<std::uint32_t>(g),
                                     static_cast<std::uint32_t>(step), c3, w);
                    std::int64_t at[16];
                    int count = 0;
                    for (; count < 16; ++count) {
                        const double gap = std::floor(std::log(u01_53(w[0][count], w[1][count])) / log_q);
                        if (!(gap < static_cast<double>(nx - pos - 1))) {
                            more = 0;
                            break;
                        }
                        pos += 1 + static_cast<std::int64_t>(gap);
                        at[count] = pos;
                    }
                    for (int l = 0; l < count; ++l) {
                        const std::int64_t j = at[l];
                        const double x = a[j], y = b[j];
                        const double c = conv.clamped(row.c(x, y));
                        const bool swap = (x > y) & (u01_53(w[2][l], w[3][l]) * pb < conv.probability(c));
                        // as RowStats::swap_update where swap, unchanged where not (+ 0.0 and - 0.0
                        // leave a positive sum's bits alone)
                        const double dd = swap ? y - x : 0.0;
                        sum_lo = sum_lo + dd;
                        sum_hi = sum_hi - dd;
                        bottom_lo = swap && y < bottom_lo ? y : bottom_lo;
                        top_hi = swap && x > top_hi ? x : top_hi;
                        a[j] = swap ? y : x;
                        b[j] = swap ? x : y;
                        m += swap;
                    }
                }
            } else {
                for (Index j0 = 0; j0 < nx; j0 += cw) {
                    const Index len = std::min<Index>(cw, nx - j0);
                    double c[max_chunk];
                    if (!(detail::segregation_pair_rates(a + j0, b + j0, c, len, row) > 0)) continue;
                    std::int64_t mask[max_chunk];
                    decide_chunk(d, step, h, g, j0, c, mask, len);
                    // About one pair in a hundred swaps here, so most groups of eight have
                    // none: one test of the group's OR skips them (a test per pair cost 10
                    // instructions a cell-update). The swaps keep their order, and so the bits.
                    const auto swap_group = [&](Index q, Index e) {
                        for (Index j = q; j < e; ++j)
                            if (mask[j]) {
                                const double x = a[j0 + j], y = b[j0 + j];
                                RowStats::swap_update(x, y, sum_lo, sum_hi, bottom_lo, top_hi);
                                a[j0 + j] = y, b[j0 + j] = x;
                                ++m;
                            }
                    };
                    Index q = 0;
                    for (; q + 8 <= len; q += 8) {
                        const std::int64_t* mq = mask + q;
                        if ((mq[0] | mq[1]) | (mq[2] | mq[3]) | (mq[4] | mq[5]) | (mq[6] | mq[7])) swap_group(q, q + 8);
                    }
                    swap_group(q, len);
                }
            }
            stats_.sum[lo] = sum_lo, stats_.sum[lo + 1] = sum_hi, stats_.bottom[lo] = bottom_lo, stats_.top[lo + 1] = top_hi;
            swaps += band_.counts(g) ? m : 0;
        }
        return swaps;
    }

    // x- and z-neighbour means read cells of other columns or other pairs, so every
    // decision is taken on the start-of-half-step state before any swap is applied.
    std::uint64_t generic_half_step(Lattice& s, const SegregationSubstep& sub, std::uint64_t step, std::uint32_t h,
                                    double dt_step, int threads, Collective& coll) {
        const Band::Pairs pr = band_.pairs(h);
        const Index cw = chunk_cells(), nx = s.cols(), npairs = pr.count, nchunks = (nx + cw - 1) / cw, off = band_.offset;
        swap_.assign(static_cast<std::size_t>(npairs * nx), 0);  // masks: 0 or -1
        double cmax = 0;
#pragma omp parallel for collapse(2) schedule(static) reduction(max : cmax) num_threads(threads)
        for (Index k = 0; k < npairs; ++k)
            for (Index ch = 0; ch < nchunks; ++ch) {
                const Index g = pr.lo0 + 2 * k, lo = g - off, j0 = ch * cw, n = std::min<Index>(cw, nx - j0);
                if (!sub.active(g)) continue;
                const double dt = sub.dt_of(g);
                double c[max_chunk];
                bool any = false;
                for (Index j = 0; j < n; ++j) {
                    c[j] = c_of(s, lo, j0 + j, dt);
                    any |= c[j] > 0;
                    cmax = std::max(cmax, c[j]);
                }
                if (!any) continue;
                decide_chunk(sub.key_of(g), step, h, g, j0, c, swap_.data() + k * nx + j0, n);
            }
        if (strict_) {
            cmax = coll.max(cmax);
            if (cmax > conv_.lim) throw segregation_too_fast(conv_.conv, cmax, dt_step, "at step " + std::to_string(step));
        }
        std::uint64_t swaps = 0;
#pragma omp parallel for schedule(static) reduction(+ : swaps) num_threads(threads)
        for (Index k = 0; k < npairs; ++k) {
            const Index g = pr.lo0 + 2 * k;
            double* a = s.data() + (g - off) * nx;
            const std::uint64_t m = swap_where(a, a + nx, swap_.data() + k * nx, nx);
            swaps += band_.counts(g) ? m : 0;
        }
        return swaps;
    }

    // The decisions (mask: 0 or -1) of the n <= chunk_cells() pairs of pair-row g from column
    // j0, c their c, in the scene's layout: a word per pair, or a leading half per pair and
    // the low half from the ties stream where the leading half cannot decide (random.hpp).
    void decide_chunk(const SegregationDrawKey& d, std::uint64_t step, std::uint32_t h, Index g, Index j0, const double* c,
                      std::int64_t* mask, Index n) const {
        const std::uint64_t i = static_cast<std::uint64_t>(g), j0u = static_cast<std::uint64_t>(j0);
        if (!bits16_) {
            std::uint32_t w[4 * L];
            chunk_words(d.key, step, d.stream, h, i, j0u, w);
            return segregation_decide_words(w, c, mask, n, conv_);
        }
        std::uint32_t w[8 * L];
        chunk_halves(d.key, step, d.stream, h, i, j0u, w);
        segregation_decide_halves(w, c, mask, n, conv_, [&](Index j) {
            return tie_low(d.key, step, Stream::segregation_ties, h, i, j0u + static_cast<std::uint64_t>(j));
        });
    }

    // Brings the halo rows up to date and their kept statistics with them (nothing to do
    // on a single process, which has no halo).
    void refresh_halo_tracked(Lattice& s, Collective& coll) {
        const Index nx = s.cols(), off = band_.offset, below = band_.first - off, above = band_.end - off;
        if (below <= 0 && above >= band_.rows) return coll.refresh_halo(s, band_);
        const Index lower = below > 0 ? below : 0, upper = above < band_.rows ? above : band_.rows;
        halo_copy_.assign(s.data(), s.data() + lower * nx);
        halo_copy_.insert(halo_copy_.end(), s.data() + upper * nx, s.data() + band_.rows * nx);
        coll.refresh_halo(s, band_);
        for (Index i = 0; i < lower; ++i) stats_.absorb(i, halo_copy_.data() + i * nx, s.data() + i * nx, nx);
        for (Index i = upper; i < band_.rows; ++i)
            stats_.absorb(i, halo_copy_.data() + (lower + i - upper) * nx, s.data() + i * nx, nx);
    }

    // The mean size cell (i, j) (local row i) compares itself with.
    double own_mean(const Lattice& s, Index i, Index j) const {
        const Index nx = s.cols(), g = i + band_.offset;
        const double* d = s.data();
        switch (mean_) {
            case SegregationMean::row: return row_mean_[i];
            case SegregationMean::x_neighbours:
                return 0.5 * (d[i * nx + (j + nx - 1) % nx] + d[i * nx + (j + 1) % nx]);
            case SegregationMean::z_neighbours:
                if (g == 0) return d[(i + 1) * nx + j];
                if (g == band_.nz - 1) return d[(i - 1) * nx + j];
                return 0.5 * (d[(i - 1) * nx + j] + d[(i + 1) * nx + j]);
        }
        return 0;
    }

    SegregationMean mean_;
    SegregationConversion conv_;
    bool strict_;  // substeps = "off": refuse a c beyond the conversion
    bool bits16_;  // rates.draw_bits = 16 (random.hpp: chunk_halves)
    bool events_;  // the event layout (segregation_events.hpp)
    std::vector<double> k_row_;  // k_s |gdot_i| / dz
    Band band_;
    std::vector<double> row_mean_;  // of the local rows
    RowStats stats_;  // of the local rows: taken by row_stats, kept through the step by the event layout
    std::vector<double> halo_copy_;  // halo rows before an exchange (event layout)
    std::vector<std::int64_t> swap_;  // scratch: the decisions of one half-step (neighbour means)
};

}  // namespace grainca
