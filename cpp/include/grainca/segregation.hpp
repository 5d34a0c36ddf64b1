// Segregation (paper, open systems): a cell larger than its mean sbar rises, a smaller
// one sinks, with velocity u = k_s |gdot| (s / sbar - 1) in H per unit time.
// Brick-wall form: half-step h = 0 pairs rows (2k, 2k+1), h = 1 pairs (2k+1, 2k+2).
// A pair (lo, hi) in column j with s_lo > s_hi swaps with rate
//     r = (k_s / dz) ( |gdot_lo| max(s_lo / m_lo - 1, 0) + |gdot_hi| max(1 - s_hi / m_hi, 0) )
// and probability p(c), c = r dt (segregation_probability below); a pair with s_lo <= s_hi never swaps.
// In the code s/m is s * (1/m), and a calibrated decision u < 2c/(2+c) is taken as
// u (2 + c) < 2c (no division); the reference implementation does the same.
// sbar is the row mean, the mean of the x-neighbours (s[i,j-1] + s[i,j+1]) / 2, or of
// the z-neighbours (s[i-1,j] + s[i+1,j]) / 2 (the one that exists at a wall), all taken
// at the start of the half-step. The calibrated conversion gives both cells of a pair
// the shared mean m_lo = m_hi = (sbar_lo + sbar_hi) / 2, which removes the O(c) bias of
// own-row means in a mixture; the literal conversion keeps the paper's m = own sbar.
// Sub-steps: c grows without bound in long coupled runs (fines at the base make s/sbar
// of a coarse grain there large), so at the start of the rule in every step the largest
// c = r dt over the pairs of both half-steps is found on the current state (the same
// expression the half-steps use, agreed across processes by a maximum); if it exceeds
// c_max, the step's segregation is k = ceil(c / c_max) sub-steps of both half-steps
// with dt / k, sub-step q drawing from its own key (random.hpp: substep_key). k = 1
// keeps the unsplit step's draws and arithmetic, so such a step's bits are unchanged.
// With row means a cheap bound comes first: the same expression with the lower row's
// largest and the upper row's smallest size, which is >= every pair's c (each operation
// is monotone, rounding included); only when it exceeds c_max is the exact c computed,
// and not even then when a lower bound already settles k: the c now of the 16 chunks of
// 64 pairs per half-step that held the largest c when it was last computed exactly
// (c_probe <= c <= bound, so equal ceil(c_probe / c_max) and ceil(bound / c_max) are k:
// the same k, so the same bits).
// Draw layouts (segregation.draws): "auto" with row means and sub-steps draws each pair
// of rows' candidate swaps as events at a bound and thins them, keeping the row sums
// and extremes through the step (segregation_events.hpp); "dense" (grainca <= 0.2.0,
// and every other mean or the strict mode) takes one word per pair, as below. With
// rates.draw_bits = 16 "a word" is a leading half-word and, only where it cannot decide,
// the low half from the segregation_ties stream: the same decision as the 32-bit word
// they make (random.hpp), at half the draws.
// Should c still pass what the conversion allows inside a sub-step (it would have to
// grow by 2 / c_max within one step), the decision saturates at p = 1; the strict mode
// (substeps = "off") never splits and refuses that c instead.
#pragma once

#include "band.hpp"
#include "lattice.hpp"
#include "parallel.hpp"
#include "random.hpp"
#include "segregation_events.hpp"
#include "rule.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

namespace grainca {

enum class SegregationMean { row, x_neighbours, z_neighbours };

// Sub-steps (docs/model.md): with substeps = true a step whose largest pair c = r dt
// exceeds c_max takes k = ceil(c / c_max) segregation sub-steps of dt / k; false is
// the strict fixed-step mode, which refuses a c beyond what the conversion allows.
constexpr double default_c_max = 0.2;

// Draw layout (docs/model.md): `events` (scene "auto", the default of new scenes) draws
// a pair of rows' candidate swaps as the events of a Bernoulli process at a bound and
// thins them, where the bound is small; `dense` is the layout of grainca <= 0.2.0 (one
// word per pair), what a stored scene without the key means, so old files resume to
// their bits.
enum class SegregationDraws { events, dense };

struct SegregationParams {
    double k_s = 1.0;
    SegregationMean mean = SegregationMean::row;
    double c_max = default_c_max;
    bool substeps = true;
    SegregationDraws draws = SegregationDraws::events;
};

// A dilute intruder on the brick-wall pairing moves 2p/(2-p) dz per step, so with
// c = rate dt: calibrated p = 2c / (2 + c) (c <= 2), literal p = c (c <= 1).
inline double segregation_probability(double c, Conversion conv) {
    return conv == Conversion::calibrated ? 2.0 * c / (2.0 + c) : c;
}
// The largest c each conversion can represent as a probability.
inline double segregation_c_limit(Conversion conv) { return conv == Conversion::calibrated ? 2.0 : 1.0; }

// c beyond what the conversion can represent: name the parameter and its bound.
inline ProbabilityError segregation_too_fast(Conversion conv, double c, double dt, const std::string& where) {
    const double limit = segregation_c_limit(conv);
    const std::string what = conv == Conversion::literal ? "with rates.conversion = \"literal\", p = rate*dt reaches "
                                                         : "c = rate*dt reaches ";
    return ProbabilityError("segregation: " + what + show_number(c) + " > " + show_number(limit) + " " + where +
                            "; the largest admissible time.dt is " + show_number(dt * limit / c));
}

// One pair's decision on its 32-bit word w (0 or -1): u (alpha + beta c) < alpha c, u = u01(w):
// u (2 + c) < 2c calibrated (alpha = 2, beta = 1), u < c literal, with c at most lim (p = 1
// there; a c beyond it is refused in the strict mode).
inline std::int64_t segregation_decision(std::uint32_t w, double c, double alpha, double beta, double lim) {
    const double cj = c < lim ? c : lim;
    return -static_cast<std::int64_t>(u01_signed(w) * (alpha + beta * cj) < alpha * cj);
}

// segregation_decision of n pairs on their words (the 32-bit layout).
GRAINCA_KERNEL inline void segregation_decide_words(const std::uint32_t* __restrict w, const double* __restrict c,
                                                    std::int64_t* __restrict mask, Index n, double alpha, double beta,
                                                    double lim) {
    for (Index j = 0; j < n; ++j) {
        const double cj = c[j] < lim ? c[j] : lim;
        mask[j] = -static_cast<std::int64_t>(u01_signed(w[j]) * (alpha + beta * cj) < alpha * cj);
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
                                                      std::int64_t* __restrict mask, Index n, double alpha, double beta,
                                                      double lim) {
    typedef std::int32_t I4 __attribute__((vector_size(16)));
    typedef double D4 __attribute__((vector_size(32)));
    typedef std::int64_t L4 __attribute__((vector_size(32)));
    const D4 limv = {lim, lim, lim, lim};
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
        cv = cv < limv ? cv : limv;
        const D4 x = alpha + beta * cv, y = alpha * cv;
        const L4 all = u_max * x < y, any = u_min * x < y;
        std::memcpy(mask + j, &all, sizeof all);
        any_tie |= any ^ all;
    }
    std::int64_t ties = any_tie[0] | any_tie[1] | any_tie[2] | any_tie[3];
    for (; j < n; ++j) {
        const double cj = c[j] < lim ? c[j] : lim;
        const double x = alpha + beta * cj, y = alpha * cj;
        const std::int64_t all = -static_cast<std::int64_t>(u01_signed(h[j] | 0xffffu) * x < y);
        const std::int64_t any = -static_cast<std::int64_t>(u01_signed(h[j]) * x < y);
        mask[j] = all;
        ties |= any & ~all;
    }
    return ties != 0;
}

// The 16-bit layout's decisions: segregation_decision of the word h | low(j), where low(j),
// the pair's low 16 bits, is asked for only on a tie (probability at most 2^-16 a pair).
template <class Low>
inline void segregation_decide_halves(const std::uint32_t* h, const double* c, std::int64_t* mask, Index n, double alpha,
                                      double beta, double lim, Low&& low) {
    if (!segregation_decide_leading(h, c, mask, n, alpha, beta, lim)) return;
    for (Index j = 0; j < n; ++j)  // rare: one chunk in 500 to 1000 meets a tie
        if (segregation_decision(h[j], c[j], alpha, beta, lim) != segregation_decision(h[j] | 0xffffu, c[j], alpha, beta, lim))
            mask[j] = segregation_decision(h[j] | low(j), c[j], alpha, beta, lim);
}

class Segregation : public Rule {
  public:
    static constexpr const char* table = "segregation";
    static constexpr int order = 20;
    using Params = SegregationParams;
    static Params parse(detail::Reader& r, const Scene&) {
        Params s;
        s.k_s = r.number_at_least("k_s", 1.0, 0.0, false);
        const std::string m = r.choice("mean", "row", {"row", "x-neighbours", "z-neighbours"});
        s.mean = m == "row" ? SegregationMean::row
                            : m == "x-neighbours" ? SegregationMean::x_neighbours : SegregationMean::z_neighbours;
        // c_max's upper bound depends on rates.conversion: checked in check(), once it is read.
        s.c_max = r.number_at_least("c_max", default_c_max, 0.0, true);
        s.substeps = r.choice("substeps", "auto", {"auto", "off"}) == "auto";
        s.draws = r.choice("draws", "auto", {"auto", "dense"}) == "auto" ? SegregationDraws::events : SegregationDraws::dense;
        return s;
    }
    static TomlTable print(const Params& p) {
        const char* m = p.mean == SegregationMean::row ? "row"
                        : p.mean == SegregationMean::x_neighbours ? "x-neighbours" : "z-neighbours";
        return TomlTable{{"k_s", p.k_s}, {"mean", m}, {"c_max", p.c_max}, {"substeps", p.substeps ? "auto" : "off"},
                         {"draws", p.draws == SegregationDraws::events ? "auto" : "dense"}};
    }
    static bool on(const Params& p, const Scene& sc) { return p.k_s > 0 && sc.lattice.nz > 1; }
    // The probabilities depend on the sizes: the simulation checks them on its lattice (start()).
    static void check(const Params& p, const Scene& sc) {
        if (p.c_max > segregation_c_limit(sc.conversion))
            throw SceneError("segregation.c_max must be <= " + show_number(segregation_c_limit(sc.conversion)) +
                             (sc.conversion == Conversion::literal ? " with rates.conversion = \"literal\"" : "") +
                             " (got " + show_number(p.c_max) + ")");
    }
    static Index halo(const Params& p) { return p.mean == SegregationMean::z_neighbours ? 2 : 1; }
    static std::set<std::string> keys_added_since_0_1_0() {
        return {"segregation.c_max", "segregation.substeps", "segregation.draws"};
    }
    static std::vector<StreamSpec> streams() {
        return {{"segregation", Stream::segregation},
                {"segregation_substep", Stream::segregation_substep},
                {"segregation_events", Stream::segregation_events},
                {"segregation_ties", Stream::segregation_ties}};
    }
    static std::vector<CounterSpec> counters() {
        // grainca 0.1.0 predates sub-steps: every step with segregation on was one.
        auto unsplit = [](const Scene& sc, std::int64_t steps) {
            return sc.on<Segregation>() ? static_cast<std::uint64_t>(steps) : 0;
        };
        return {{"segregation_swaps", "segregation swaps so far", "segregation swaps"},
                {"segregation_substeps",
                 "segregation sub-steps so far (the steps with segregation on, more where a step was split)",
                 "segregation sub-steps", true, unsplit}};
    }

    Segregation(const Params& p, const RuleSetup& s)
        : Segregation(p, s.gdot, s.scene.dz(), s.scene.time.dt, s.scene.conversion, s.scene.draw_bits) {
        band_ = s.band;
    }

    // counts: swaps, then sub-steps (on the process that owns row 0).
    void apply(StepContext& c, std::uint64_t* counts) override {
        const Result r = one_step(c.s, c.seed, c.step, c.threads, c.band, c.coll);
        counts[0] += r.swaps;
        if (c.band.first == 0) counts[1] += r.substeps;
    }
    // The strict mode refuses as early as possible: a c beyond the conversion on the initial lattice.
    void start(StepContext& c) override {
        if (substeps_) return;
        for (std::uint32_t h = 0; h < 2; ++h) {
            c.coll.refresh_halo(c.s, c.band);
            const double cm = max_c(c.s, h, c.threads, c.band, c.coll);
            if (cm > c_limit_) throw segregation_too_fast(conv_, cm, dt_, "on the initial lattice");
        }
    }
    Segregation(const SegregationParams& p, const std::vector<double>& gdot, double dz, double dt, Conversion conv,
                int draw_bits = 16)
        : mean_(p.mean), conv_(conv), dt_(dt), c_limit_(segregation_c_limit(conv)), c_max_(p.c_max),
          substeps_(p.substeps), bits16_(draw_bits == 16),
          events_(p.draws == SegregationDraws::events && p.substeps && p.mean == SegregationMean::row) {
        for (double g : gdot) k_row_.push_back(p.k_s * std::abs(g) / dz);
    }

    // The sub-steps a step with largest pair c takes: 1 up to c_max, else ceil(c / c_max).
    static std::uint64_t substeps_for(double c, double c_max) {
        if (!(c > c_max)) return 1;
        const double k = std::ceil(c / c_max);
        if (!(k <= max_substeps))
            throw ProbabilityError("segregation: c = rate*dt reaches " + show_number(c) + ", which would need more than " +
                                   std::to_string(max_substeps) + " sub-steps of time.dt; a smaller time.dt is needed");
        return static_cast<std::uint64_t>(k);
    }
    static constexpr std::uint64_t max_substeps = std::uint64_t(1) << 24;
    // substeps_for's k as a number, without its refusal (a bound may pass max_substeps
    // where the exact c does not).
    static double substeps_unchecked(double c, double c_max) { return c > c_max ? std::ceil(c / c_max) : 1.0; }

    struct Result {
        std::uint64_t swaps = 0;
        std::uint64_t substeps = 1;  // k
    };

  private:  // one_step: through apply() only
    // One step of the rule: k sub-steps of both half-steps. Throws ProbabilityError
    // in the strict mode if some pair's c exceeds what the conversion allows (the
    // generic path before its half-step changes anything, the row-mean path after it:
    // either way the Simulation then refuses to continue), and in the default mode
    // only if k would pass max_substeps (c > 2^24 c_max), before anything changes.
    // Split across processes (band.hpp), each half-step first refreshes the halo rows,
    // and the largest c is agreed before it is judged, so every process throws or none.
    Result one_step(Lattice& s, std::uint64_t seed, std::uint64_t step, int threads, const Band& band, Collective& coll) {
        band_ = band;
        Result res;
        bool means_current = false;  // row_mean_ holds this state's row means
        if (substeps_) {
            coll.refresh_halo(s, band);
            double c = 0;
            bool settled = false;
            if (mean_ == SegregationMean::row) {
                row_stats(s, threads);
                means_current = true;
                c = coll.max(row_bound());
                if (c > c_max_) {
                    const double low = coll.max(probe_c(s));
                    settled = substeps_unchecked(low, c_max_) == substeps_unchecked(c, c_max_);
                    if (settled) c = low;  // the k of every c in [low, bound]
                }
            }
            if (!settled && (mean_ != SegregationMean::row || c > c_max_)) {
                double exact = 0;
                for (std::uint32_t h = 0; h < 2; ++h) exact = std::max(exact, local_max_c(s, h, threads, means_current));
                c = coll.max(exact);
            }
            res.substeps = substeps_for(c, c_max_);
        }
        const std::uint64_t k = res.substeps;
        const double dt = k == 1 ? dt_ : dt_ / static_cast<double>(k);
        for (std::uint64_t q = 0; q < k; ++q) {
            const Draws d = k == 1 ? Draws{seed, Stream::segregation} : Draws{substep_key(seed, q), Stream::segregation_substep};
            for (std::uint32_t h = 0; h < 2; ++h) {
                if (events_) {
                    refresh_halo_tracked(s, coll);
                    res.swaps += event_half_step(s, d, step, h, dt, threads);
                    continue;
                }
                coll.refresh_halo(s, band);
                res.swaps += mean_ == SegregationMean::row ? row_half_step(s, d, step, h, dt, threads, coll, means_current)
                                                           : generic_half_step(s, d, step, h, dt, threads, coll);
                means_current = false;
            }
        }
        return res;
    }

  public:
    // The largest c = r dt (time.dt, not a sub-step's) of the pairs of half-step h on
    // this state (no draws).
    double max_c(const Lattice& s, std::uint32_t h, int threads, const Band& band, Collective& coll) {
        band_ = band;
        return coll.max(local_max_c(s, h, threads));
    }
    double max_c(const Lattice& s, std::uint32_t h, int threads) {
        return max_c(s, h, threads, Band::whole(s.rows()), Collective::single());
    }
    bool substeps() const { return substeps_; }

  private:
    static constexpr int L = 16;  // Philox lanes per chunk: 64 cells (128 in the 16-bit layout)
    // Cells per chunk of the half-steps: 64 words, or 128 half-words in the 16-bit layout.
    static constexpr Index max_chunk = 8 * L;
    Index chunk_cells() const { return bits16_ ? 8 * L : 4 * L; }

    // Row means: every decision of a pair reads only the pair's two cells and the
    // two row means, so each chunk is decided and swapped in one pass.
    // Whose draws a sub-step takes: the run seed's segregation stream, or a sub-step key's.
    struct Draws {
        std::uint64_t key;
        Stream stream;
    };

    std::uint64_t row_half_step(Lattice& s, const Draws& d, std::uint64_t step, std::uint32_t h, double dt,
                                int threads, Collective& coll, bool means_current) {
        const Band::Pairs pr = band_.pairs(h);
        const Index cw = chunk_cells(), nx = s.cols(), npairs = pr.count, nchunks = (nx + cw - 1) / cw, off = band_.offset;
        if (!means_current) prepare_means(s, threads);
        // One expression for both conversions, bit for bit: u (2 + c) < 2c calibrated, u < c literal.
        const double alpha = conv_ == Conversion::calibrated ? 2.0 : 1.0, beta = alpha - 1.0, lim = c_limit_;
        std::uint64_t swaps = 0;
        double cmax = 0;
#pragma omp parallel for collapse(2) schedule(static) reduction(+ : swaps) reduction(max : cmax) num_threads(threads)
        for (Index k = 0; k < npairs; ++k)
            for (Index ch = 0; ch < nchunks; ++ch) {
                const Index g = pr.lo0 + 2 * k, lo = g - off, j0 = ch * cw, n = std::min<Index>(cw, nx - j0);
                double inv_lo, inv_hi;
                inverse_means(row_mean_[lo], row_mean_[lo + 1], inv_lo, inv_hi);
                const double k_lo = k_row_[g] * dt, k_hi = k_row_[g + 1] * dt;
                double* a = s.data() + lo * nx + j0;
                double* b = a + nx;
                double c[max_chunk];
                const double chunk_max = pair_rates(a, b, c, n, k_lo, k_hi, inv_lo, inv_hi);
                cmax = std::max(cmax, chunk_max);
                if (!(chunk_max > 0)) continue;
                std::int64_t mask[max_chunk];
                decide_chunk(d, step, h, g, j0, c, mask, n, alpha, beta, lim);
                const std::uint64_t m = swap_where(a, b, mask, n);
                swaps += band_.counts(g) ? m : 0;
            }
        // Found only once the half-step is done: the simulation then refuses to go on.
        if (!substeps_) {
            cmax = coll.max(cmax);
            if (cmax > c_limit_) throw segregation_too_fast(conv_, cmax, dt_, "at step " + std::to_string(step));
        }
        return swaps;
    }

    // The event layout's half-step (segregation_events.hpp): each pair-row, whole, on one
    // thread, its means from the kept sums, by events below the bound's threshold and by
    // one word per pair above it; every swap updates the kept statistics.
    std::uint64_t event_half_step(Lattice& s, const Draws& d, std::uint64_t step, std::uint32_t h, double dt,
                                  int threads) {
        const Band::Pairs pr = band_.pairs(h);
        const Index cw = chunk_cells(), nx = s.cols(), npairs = pr.count, off = band_.offset;
        const double alpha = conv_ == Conversion::calibrated ? 2.0 : 1.0, beta = alpha - 1.0, lim = c_limit_;
        const double n = static_cast<double>(nx);
        std::uint64_t swaps = 0;
#pragma omp parallel for schedule(static) reduction(+ : swaps) num_threads(threads)
        for (Index k = 0; k < npairs; ++k) {
            const Index g = pr.lo0 + 2 * k, lo = g - off;
            double inv_lo, inv_hi;
            inverse_means(stats_.sum[lo] / n, stats_.sum[lo + 1] / n, inv_lo, inv_hi);
            const double k_lo = k_row_[g] * dt, k_hi = k_row_[g + 1] * dt;
            const double rise_b = stats_.top[lo] * inv_lo - 1.0, sink_b = 1.0 - stats_.bottom[lo + 1] * inv_hi;
            double cb = k_lo * (rise_b > 0.0 ? rise_b : 0.0) + k_hi * (sink_b > 0.0 ? sink_b : 0.0);
            if (!(cb > 0)) continue;
            cb = cb < lim ? cb : lim;
            const double pb = alpha * cb / (alpha + beta * cb);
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
                        const double rise = x * inv_lo - 1.0, sink = 1.0 - y * inv_hi;
                        double c = k_lo * (rise > 0.0 ? rise : 0.0) + k_hi * (sink > 0.0 ? sink : 0.0);
                        c = c < lim ? c : lim;
                        const bool swap = (x > y) & (u01_53(w[2][l], w[3][l]) * pb < alpha * c / (alpha + beta * c));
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
                    if (!(pair_rates(a + j0, b + j0, c, len, k_lo, k_hi, inv_lo, inv_hi) > 0)) continue;
                    std::int64_t mask[max_chunk];
                    decide_chunk(d, step, h, g, j0, c, mask, len, alpha, beta, lim);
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

    // c of each pair of a chunk (0 where s_lo <= s_hi); returns the largest.
    // Selects rather than std::max, and the maximum in vectors of four (order does not
    // matter to a maximum), so that both loops vectorise.
    GRAINCA_KERNEL static double pair_rates(const double* __restrict a, const double* __restrict b, double* __restrict c,
                                            Index n, double k_lo, double k_hi, double inv_lo, double inv_hi) {
        for (Index j = 0; j < n; ++j) {
            const double rise = a[j] * inv_lo - 1.0, sink = 1.0 - b[j] * inv_hi;
            const double r = k_lo * (rise > 0.0 ? rise : 0.0) + k_hi * (sink > 0.0 ? sink : 0.0);
            c[j] = a[j] > b[j] ? r : 0.0;
        }
        V4 m0 = {0, 0, 0, 0}, m1 = m0;
        Index j = 0;
        for (; j + 8 <= n; j += 8) {
            V4 x, y;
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

    // The decisions (mask: 0 or -1) of the n <= chunk_cells() pairs of pair-row g from column
    // j0, c their c, in the scene's layout: a word per pair, or a leading half per pair and
    // the low half from the ties stream where the leading half cannot decide (random.hpp).
    void decide_chunk(const Draws& d, std::uint64_t step, std::uint32_t h, Index g, Index j0, const double* c,
                      std::int64_t* mask, Index n, double alpha, double beta, double lim) const {
        const std::uint64_t i = static_cast<std::uint64_t>(g), j0u = static_cast<std::uint64_t>(j0);
        if (!bits16_) {
            std::uint32_t w[4 * L];
            chunk_words(d.key, step, d.stream, h, i, j0u, w);
            return segregation_decide_words(w, c, mask, n, alpha, beta, lim);
        }
        std::uint32_t w[8 * L];
        chunk_halves(d.key, step, d.stream, h, i, j0u, w);
        segregation_decide_halves(w, c, mask, n, alpha, beta, lim, [&](Index j) {
            return tie_low(d.key, step, Stream::segregation_ties, h, i, j0u + static_cast<std::uint64_t>(j));
        });
    }

    // x- and z-neighbour means read cells of other columns or other pairs, so every
    // decision is taken on the start-of-half-step state before any swap is applied.
    std::uint64_t generic_half_step(Lattice& s, const Draws& d, std::uint64_t step, std::uint32_t h, double dt,
                                    int threads, Collective& coll) {
        const Band::Pairs pr = band_.pairs(h);
        const Index cw = chunk_cells(), nx = s.cols(), npairs = pr.count, nchunks = (nx + cw - 1) / cw, off = band_.offset;
        swap_.assign(static_cast<std::size_t>(npairs * nx), 0);  // masks: 0 or -1
        const double alpha = conv_ == Conversion::calibrated ? 2.0 : 1.0, beta = alpha - 1.0, lim = c_limit_;
        double cmax = 0;
#pragma omp parallel for collapse(2) schedule(static) reduction(max : cmax) num_threads(threads)
        for (Index k = 0; k < npairs; ++k)
            for (Index ch = 0; ch < nchunks; ++ch) {
                const Index g = pr.lo0 + 2 * k, lo = g - off, j0 = ch * cw, n = std::min<Index>(cw, nx - j0);
                double c[max_chunk];
                bool any = false;
                for (Index j = 0; j < n; ++j) {
                    c[j] = c_of(s, lo, j0 + j, dt);
                    any |= c[j] > 0;
                    cmax = std::max(cmax, c[j]);
                }
                if (!any) continue;
                decide_chunk(d, step, h, g, j0, c, swap_.data() + k * nx + j0, n, alpha, beta, lim);
            }
        if (!substeps_) {
            cmax = coll.max(cmax);
            if (cmax > c_limit_) throw segregation_too_fast(conv_, cmax, dt_, "at step " + std::to_string(step));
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

    // The largest c (with time.dt) of this process's pairs of half-step h: with row
    // means the half-step's own rate loop, so an unsplit step's c is the very number
    // its half-step 0 computes.
    double local_max_c(const Lattice& s, std::uint32_t h, int threads, bool means_current = false) {
        if (!means_current) prepare_means(s, threads);
        const Band::Pairs pr = band_.pairs(h);
        const Index nx = s.cols(), npairs = pr.count, off = band_.offset;
        double cmax = 0;
        if (mean_ == SegregationMean::row) {
            const Index nchunks = (nx + 4 * L - 1) / (4 * L);
            chunk_max_.resize(static_cast<std::size_t>(npairs * nchunks));
#pragma omp parallel for collapse(2) schedule(static) reduction(max : cmax) num_threads(threads)
            for (Index k = 0; k < npairs; ++k)
                for (Index ch = 0; ch < nchunks; ++ch) {
                    const double m = chunk_c(s, pr.lo0 + 2 * k, ch * 4 * L);
                    chunk_max_[static_cast<std::size_t>(k * nchunks + ch)] = m;
                    cmax = std::max(cmax, m);
                }
            // The probes of half-step h: its probe_chunks chunks of largest c (ties in pair and
            // column order, whatever the threads). More than one, because the pair of largest
            // c is the likeliest to swap, after which its c is 0.
            const Index nall = npairs * nchunks, keep = std::min<Index>(probe_chunks, nall);
            std::vector<Index> order(static_cast<std::size_t>(nall));
            for (Index i = 0; i < nall; ++i) order[static_cast<std::size_t>(i)] = i;
            std::partial_sort(order.begin(), order.begin() + keep, order.end(), [&](Index x, Index y) {
                const double cx = chunk_max_[static_cast<std::size_t>(x)], cy = chunk_max_[static_cast<std::size_t>(y)];
                return cx > cy || (cx == cy && x < y);
            });
            std::vector<Probe>& probes = probes_[h & 1];
            probes.clear();
            for (Index r = 0; r < keep; ++r) {
                const Index i = order[static_cast<std::size_t>(r)];
                probes.push_back(Probe{pr.lo0 + 2 * (i / nchunks), (i % nchunks) * 4 * L});
            }
            return cmax;
        }
#pragma omp parallel for collapse(2) schedule(static) reduction(max : cmax) num_threads(threads)
        for (Index k = 0; k < npairs; ++k)
            for (Index j = 0; j < nx; ++j) cmax = std::max(cmax, c_of(s, pr.lo0 - off + 2 * k, j, dt_));
        return cmax;
    }

    // The largest c (time.dt) of the chunk of pairs with lower row g (global) from column
    // j0: the half-steps' own rate loop, on the current row means.
    double chunk_c(const Lattice& s, Index g, Index j0) const {
        const Index nx = s.cols(), lo = g - band_.offset, n = std::min<Index>(4 * L, nx - j0);
        double inv_lo, inv_hi;
        inverse_means(row_mean_[lo], row_mean_[lo + 1], inv_lo, inv_hi);
        const double* a = s.data() + lo * nx + j0;
        double c[4 * L];
        return pair_rates(a, a + nx, c, n, k_row_[g] * dt_, k_row_[g + 1] * dt_, inv_lo, inv_hi);
    }
    // A lower bound of this process's largest c now: the largest c of its probe chunks (0
    // before any exact search).
    double probe_c(const Lattice& s) const {
        double low = 0.0;
        for (const std::vector<Probe>& probes : probes_)
            for (const Probe& q : probes) {
                const Index lo = q.g - band_.offset;
                if (lo < 0 || lo + 1 >= band_.rows || q.j0 >= s.cols()) continue;
                low = std::max(low, chunk_c(s, q.g, q.j0));
            }
        return low;
    }

    void inverse_means(double m_lo, double m_hi, double& inv_lo, double& inv_hi) const {
        if (conv_ == Conversion::calibrated) {
            inv_lo = inv_hi = 1.0 / (0.5 * (m_lo + m_hi));
        } else {
            inv_lo = 1.0 / m_lo;
            inv_hi = 1.0 / m_hi;
        }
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

    // c of the pair whose lower row is local row lo.
    double c_of(const Lattice& s, Index lo, Index j, double dt) const {
        const Index nx = s.cols(), g = lo + band_.offset;
        const double s_lo = s.data()[lo * nx + j], s_hi = s.data()[(lo + 1) * nx + j];
        if (!(s_lo > s_hi)) return 0;
        double inv_lo, inv_hi;
        inverse_means(own_mean(s, lo, j), own_mean(s, lo + 1, j), inv_lo, inv_hi);
        return (k_row_[g] * dt) * std::max(s_lo * inv_lo - 1.0, 0.0) +
               (k_row_[g + 1] * dt) * std::max(1.0 - s_hi * inv_hi, 0.0);
    }

    // Row means (as prepare_means, bit for bit) and each row's largest and smallest size.
    void row_stats(const Lattice& s, int threads) {
        const Index rows = s.rows(), nx = s.cols();
        row_mean_.resize(static_cast<std::size_t>(rows));
        row_max_.resize(static_cast<std::size_t>(rows));
        row_min_.resize(static_cast<std::size_t>(rows));
        if (events_) {
            stats_.sum.resize(static_cast<std::size_t>(rows));
            stats_.top.resize(static_cast<std::size_t>(rows));
            stats_.bottom.resize(static_cast<std::size_t>(rows));
        }
#pragma omp parallel for schedule(static) num_threads(threads)
        for (Index i = 0; i < rows; ++i) {
            const double* r = s.data() + i * nx;
            const double sum = row_sum(r, nx);
            row_mean_[i] = sum / static_cast<double>(nx);
            row_range(r, nx, row_max_[i], row_min_[i]);
            if (events_) stats_.sum[i] = sum, stats_.top[i] = row_max_[i], stats_.bottom[i] = row_min_[i];
        }
    }
    // Vector types of four doubles (GCC/Clang vector extensions, which every clone
    // lowers to its own width): the compiler does not vectorise these reductions itself.
    // (Loaded by memcpy in place: a function returning one would change the ABI per clone.)
    typedef double V4 __attribute__((vector_size(32)));
    GRAINCA_KERNEL static void row_range(const double* __restrict r, Index nx, double& top, double& bottom) {
        V4 hi0 = {r[0], r[0], r[0], r[0]}, hi1 = hi0, lo0 = hi0, lo1 = hi0;
        Index j = 0;
        for (; j + 8 <= nx; j += 8) {
            V4 x, y;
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
    // An upper bound of every pair's c (time.dt) over both half-steps, from row_stats.
    double row_bound() const {
        const Index off = band_.offset;
        double bound = 0;
        for (std::uint32_t h = 0; h < 2; ++h) {
            const Band::Pairs pr = band_.pairs(h);
            for (Index k = 0; k < pr.count; ++k) {
                const Index g = pr.lo0 + 2 * k, lo = g - off;
                double inv_lo, inv_hi;
                inverse_means(row_mean_[lo], row_mean_[lo + 1], inv_lo, inv_hi);
                const double rise = row_max_[lo] * inv_lo - 1.0, sink = 1.0 - row_min_[lo + 1] * inv_hi;
                const double b = (k_row_[g] * dt_) * (rise > 0.0 ? rise : 0.0) + (k_row_[g + 1] * dt_) * (sink > 0.0 ? sink : 0.0);
                bound = b > bound ? b : bound;
            }
        }
        return bound;
    }

    void prepare_means(const Lattice& s, int threads) {
        if (mean_ != SegregationMean::row) return;
        row_mean_.resize(static_cast<std::size_t>(s.rows()));
        row_means(s.data(), s.rows(), s.cols(), row_mean_.data(), threads);
    }

    SegregationMean mean_;
    Conversion conv_;
    double dt_, c_limit_, c_max_;
    bool substeps_;
    bool bits16_;  // rates.draw_bits = 16 (random.hpp: chunk_halves)
    bool events_;  // the event layout (segregation_events.hpp)
    RowStats stats_;  // of the local rows, kept through the step (event layout)
    std::vector<double> halo_copy_;  // halo rows before an exchange (event layout)
    std::vector<double> k_row_;  // k_s |gdot_i| / dz
    std::vector<double> row_mean_;  // of the local rows
    std::vector<double> row_max_, row_min_;  // of the local rows (the bound on c)
    Band band_;
    std::vector<std::int64_t> swap_;  // scratch: the decisions of one half-step
    // Where the largest c were when last computed exactly, per half-step (a speed hint
    // only: it can settle k, never change it, so it is not part of a checkpoint).
    struct Probe {
        Index g, j0;  // lower row (global) and first column of a chunk of pairs
    };
    static constexpr Index probe_chunks = 16;
    std::vector<Probe> probes_[2];
    std::vector<double> chunk_max_;  // scratch: each chunk's largest c (local_max_c)
};

}  // namespace grainca
