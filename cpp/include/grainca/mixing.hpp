// Mixing (remixing): random swaps with the row above or below, independent of size,
// with diffusivity D (H^2 per unit time; the paper's frequency D / dz^2).
// Brick-wall form as for segregation: half-step h = 0 pairs rows (2k, 2k+1), h = 1
// pairs (2k+1, 2k+2); each pair swaps with probability p(lam), lam = D dt / dz^2
// (mixing_probability below). A pair's decision reads nothing but its own draw, so the swaps of
// a half-step are applied as they are drawn.
// Dense form (p >= sparse_below): cell j of pair-row lo swaps when its word of the
// `mixing` stream is below word_threshold(p). Sparse form: the swaps of a pair-row are
// the events of for_each_event over its N_x columns (`mixing_events` stream).
// With rates.draw_bits = 16 the dense word is a leading half-word, and the low half from
// the `mixing_ties` stream where the leading half equals the threshold's: the same
// decision (random.hpp), at half the draws.
#pragma once

#include "band.hpp"
#include "lattice.hpp"
#include "parallel.hpp"
#include "random.hpp"
#include "rule.hpp"

#include <algorithm>
#include <cstdint>

namespace grainca {

struct MixingParams {
    double D = 0.01;
};

// Calibrated: a tagged cell is a persistent walk with diffusivity p/(1-p) dz^2/dt, so
// with lam = D dt / dz^2, p = lam / (1 + lam). Literal: p = lam (lam < 1).
inline double mixing_probability(double lam, Conversion c) {
    return c == Conversion::calibrated ? lam / (1.0 + lam) : lam;
}

class Mixing : public Rule {
  public:
    static constexpr const char* table = "mixing";
    static constexpr int order = 30;
    using Params = MixingParams;
    static Params parse(detail::Reader& r, const Scene&) {
        Params m;
        m.D = r.number_at_least("D", 0.01, 0.0, false);
        return m;
    }
    static TomlTable print(const Params& p) { return TomlTable{{"D", p.D}}; }
    static bool on(const Params& p, const Scene& sc) { return p.D > 0 && sc.lattice.nz > 1; }
    static void check(const Params& p, const Scene& sc) {
        if (sc.conversion != Conversion::literal || !on(p, sc)) return;
        // p = 1 is refused too: every pair would swap every half-step, a deterministic
        // walk that is 7.5-59 % wrong (docs/accuracy.md).
        const double dz = sc.dz(), lam = p.D * sc.time.dt / (dz * dz);
        check_literal("mixing", "D*dt/dz^2", lam, sc.time.dt);
        if (lam >= 1.0)
            throw ProbabilityError("mixing: with rates.conversion = \"literal\", p = D*dt/dz^2 = " + show_number(lam) +
                                   " must be < 1 (p = 1 swaps every pair every half-step); time.dt must be < " +
                                   show_number(sc.time.dt / lam));
    }
    static std::vector<StreamSpec> streams() {
        return {{"mixing", Stream::mixing}, {"mixing_events", Stream::mixing_events}, {"mixing_ties", Stream::mixing_ties}};
    }
    static std::vector<CounterSpec> counters() { return {{"mixing_swaps", "mixing swaps so far", "mixing swaps"}}; }

    Mixing(const MixingParams& p, double dz, double dt, Conversion conv, int draw_bits = 16)
        : p_(mixing_probability(p.D * dt / (dz * dz), conv)), threshold_(word_threshold(p_)),
          sparse_(p_ < sparse_below), bits16_(draw_bits == 16) {}
    Mixing(const MixingParams& p, const RuleSetup& s)
        : Mixing(p, s.scene.dz(), s.scene.time.dt, s.scene.conversion, s.scene.draw_bits) {}

    void apply(StepContext& c, std::uint64_t* counts) override {
        for (std::uint32_t h = 0; h < 2; ++h) {
            c.coll.refresh_halo(c.s, c.band);
            counts[0] += sparse_ ? sparse_half(c.s, c.seed, c.step, h, c.threads, c.band)
                                 : dense_half(c.s, c.seed, c.step, h, c.threads, c.band);
        }
    }

    double probability() const { return p_; }
    bool sparse() const { return sparse_; }

  private:
    static constexpr int L = 16;  // Philox lanes per chunk: 64 cells (128 in the 16-bit layout)

    std::uint64_t dense_half(Lattice& s, std::uint64_t seed, std::uint64_t step, std::uint32_t h, int threads,
                             const Band& band) const {
        const Band::Pairs pr = band.pairs(h);
        const Index cw = bits16_ ? 8 * L : 4 * L;  // cells per chunk: 64 words, or 128 half-words
        const Index nx = s.cols(), npairs = pr.count, nchunks = (nx + cw - 1) / cw;
        const bool all = threshold_ >> 32;  // p = 1
        const std::uint32_t t = static_cast<std::uint32_t>(threshold_);
        std::uint64_t swaps = 0;
#pragma omp parallel for collapse(2) schedule(static) reduction(+ : swaps) num_threads(threads)
        for (Index k = 0; k < npairs; ++k)
            for (Index c = 0; c < nchunks; ++c) {
                const Index g = pr.lo0 + 2 * k, j0 = c * cw, n = std::min<Index>(cw, nx - j0);
                std::int64_t mask[8 * L];
                if (!bits16_) {
                    std::uint32_t w[4 * L];
                    chunk_words(seed, step, Stream::mixing, h, static_cast<std::uint64_t>(g), static_cast<std::uint64_t>(j0), w);
                    below_threshold(w, mask, n, t, all);
                } else {
                    std::uint32_t w[8 * L];
                    chunk_halves(seed, step, Stream::mixing, h, static_cast<std::uint64_t>(g), static_cast<std::uint64_t>(j0), w);
                    halves_below_threshold(w, mask, n, t, all, [&](Index j) {
                        return tie_low(seed, step, Stream::mixing_ties, h, static_cast<std::uint64_t>(g),
                                       static_cast<std::uint64_t>(j0 + j));
                    });
                }
                double* a = s.data() + (g - band.offset) * nx + j0;
                const std::uint64_t m = swap_where(a, a + nx, mask, n);
                swaps += band.counts(g) ? m : 0;
            }
        return swaps;
    }

    std::uint64_t sparse_half(Lattice& s, std::uint64_t seed, std::uint64_t step, std::uint32_t h, int threads,
                              const Band& band) const {
        const Band::Pairs pr = band.pairs(h);
        const Index nx = s.cols(), npairs = pr.count;
        std::uint64_t swaps = 0;
#pragma omp parallel for schedule(dynamic, 4) reduction(+ : swaps) num_threads(threads)
        for (Index k = 0; k < npairs; ++k) {
            const Index g = pr.lo0 + 2 * k;
            double* a = s.data() + (g - band.offset) * nx;
            const std::uint64_t m = for_each_event(p_, nx, seed, step, Stream::mixing_events, h, static_cast<std::uint64_t>(g),
                                                   [&](std::int64_t j, const Words&) { std::swap(a[j], a[nx + j]); });
            swaps += band.counts(g) ? m : 0;
        }
        return swaps;
    }

  public:
    // The dense decisions (mask: 0 or -1): word w swaps when w < t, every pair when all (p = 1).
    GRAINCA_KERNEL static void below_threshold(const std::uint32_t* __restrict w, std::int64_t* __restrict mask, Index n,
                                               std::uint32_t t, bool all) {
        const std::int64_t a = all ? -1 : 0;
        for (Index j = 0; j < n; ++j) mask[j] = a | -static_cast<std::int64_t>(w[j] < t);
    }

    // below_threshold of the words h | low(j) in the 16-bit layout, h the leading halves (as
    // h << 16): a pair swaps where even h | 0xffff is below t; a tie (h < t <= h | 0xffff,
    // the leading half equal to t's; none at p = 1) asks for its low 16 bits.
    template <class Low>
    static void halves_below_threshold(const std::uint32_t* h, std::int64_t* mask, Index n, std::uint32_t t, bool all,
                                       Low&& low) {
        if (!leading_below_threshold(h, mask, n, t, all))
            return;
        for (Index j = 0; j < n; ++j)  // rare: one chunk in 500 to 1000 meets a tie
            if (h[j] < t && !((h[j] | 0xffffu) < t)) mask[j] = -static_cast<std::int64_t>((h[j] | low(j)) < t);
    }
    // The first stage: returns whether some pair is a tie.
    GRAINCA_KERNEL static bool leading_below_threshold(const std::uint32_t* __restrict h, std::int64_t* __restrict mask,
                                                       Index n, std::uint32_t t, bool all) {
        const std::int64_t a = all ? -1 : 0;
        std::int64_t ties = 0;
        for (Index j = 0; j < n; ++j) {
            const std::int64_t yes = -static_cast<std::int64_t>((h[j] | 0xffffu) < t);
            mask[j] = a | yes;
            ties |= -static_cast<std::int64_t>(h[j] < t) & ~yes;
        }
        return !all && ties != 0;
    }

  private:

    double p_;
    std::uint64_t threshold_;
    bool sparse_;
    bool bits16_;  // rates.draw_bits = 16 (random.hpp: chunk_halves)
};

}  // namespace grainca
