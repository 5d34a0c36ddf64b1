// Segregation (paper, open systems): a cell larger than its mean sbar rises, a smaller
// one sinks, with velocity u = k_s |gdot| (s / sbar - 1) in H per unit time.
// Brick-wall form: half-step h = 0 pairs rows (2k, 2k+1), h = 1 pairs (2k+1, 2k+2).
// A pair (lo, hi) in column j with s_lo > s_hi swaps with rate
//     r = (k_s / dz) ( |gdot_lo| max(s_lo / m_lo - 1, 0) + |gdot_hi| max(1 - s_hi / m_hi, 0) )
// and probability p(c), c = r dt (segregation_kernels.hpp: SegregationConversion); a pair with s_lo <= s_hi never swaps.
// In the code s/m is s * (1/m), and a calibrated decision u < 2c/(2+c) is taken as
// u (2 + c) < 2c (no division); the reference implementation does the same.
// sbar is the row mean, the mean of the x-neighbours (s[i,j-1] + s[i,j+1]) / 2, or of
// the z-neighbours (s[i-1,j] + s[i+1,j]) / 2 (the one that exists at a wall), all taken
// at the start of the half-step. The calibrated conversion gives both cells of a pair
// the shared mean m_lo = m_hi = (sbar_lo + sbar_hi) / 2, which removes the O(c) bias of
// own-row means in a mixture; the literal conversion keeps the paper's m = own sbar.
// Sub-steps: c grows without bound in long coupled runs (fines at the base make s/sbar
// of a coarse grain there large), so at the start of the rule in every step the pair
// c = r dt is found on the current state (the same expression the half-steps use).
// Lattice-wide (segregation.substep_k = "lattice", grainca <= 0.2.0): if the largest c
// over the pairs of both half-steps (agreed across processes by a maximum) exceeds c_max,
// the step's segregation is k = ceil(c / c_max) sub-steps of both half-steps with dt / k,
// sub-step q drawing from its own key (random.hpp: substep_key). Per band ("band", the
// default of new scenes): each pair of rows P takes k_P, the smallest power of two
// >= ceil(c_P / c_max) of its own largest c_P; the step is K = max k_P sub-steps, and in
// sub-step q both half-steps run, each over its pair-rows with q % (K / k_P) == 0, each
// such pair-row with dt / k_P and the draws of its own sub-step q / (K / k_P) of k_P
// (segregation_kernels.hpp: SegregationSubstep). The pair-rows of one half-step share no
// row, so their order within it does not matter, as without sub-steps; a pair-row that
// needs no split runs once, in sub-step 0, as in an unsplit step. k = 1 (every k_P = 1)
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
#include "random.hpp"
#include "rule.hpp"
#include "segregation_kernels.hpp"
#include "segregation_substeps.hpp"

#include <cmath>
#include <cstdint>
#include <set>
#include <string>
#include <vector>

namespace grainca {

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

// How a step's sub-steps are chosen (docs/model.md, "Sub-steps"): `band` (scene "band",
// the default of new scenes) each pair of rows its own k; `lattice` one k for the whole
// lattice, the way of grainca <= 0.2.0 and what a stored scene without the key means.
enum class SegregationSubstepK { band, lattice };

struct SegregationParams {
    double k_s = 1.0;
    SegregationMean mean = SegregationMean::row;
    double c_max = default_c_max;
    bool substeps = true;
    SegregationDraws draws = SegregationDraws::events;
    SegregationSubstepK substep_k = SegregationSubstepK::band;
};

// The rule: its scene table and declarations (rule.hpp), and one step as k sub-steps
// (segregation_substeps.hpp) of both half-steps (segregation_kernels.hpp).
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
        // c_max's upper bound depends on rates.conversion, which is read after the rules'
        // tables (rule.hpp: the parse order): checked in check(), once it is read.
        s.c_max = r.number_at_least("c_max", default_c_max, 0.0, true);
        s.substeps = r.choice("substeps", "auto", {"auto", "off"}) == "auto";
        s.draws = r.choice("draws", "auto", {"auto", "dense"}) == "auto" ? SegregationDraws::events : SegregationDraws::dense;
        s.substep_k = r.choice("substep_k", "band", {"band", "lattice"}) == "band" ? SegregationSubstepK::band
                                                                                    : SegregationSubstepK::lattice;
        return s;
    }
    static TomlTable print(const Params& p) {
        const char* m = p.mean == SegregationMean::row ? "row"
                        : p.mean == SegregationMean::x_neighbours ? "x-neighbours" : "z-neighbours";
        return TomlTable{{"k_s", p.k_s}, {"mean", m}, {"c_max", p.c_max}, {"substeps", p.substeps ? "auto" : "off"},
                         {"draws", p.draws == SegregationDraws::events ? "auto" : "dense"},
                         {"substep_k", p.substep_k == SegregationSubstepK::band ? "band" : "lattice"}};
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
        return {"segregation.c_max", "segregation.substeps", "segregation.draws", "segregation.substep_k"};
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
                 "segregation sub-steps so far (the steps with segregation on, more where a step was split: "
                 "the step's largest k)",
                 "segregation sub-steps", true, unsplit},
                // Per band, the pair-row sub-steps a step left out against its largest k K:
                // the sum over pairs of rows of K - k_P. With one k for the lattice, and in
                // every file written before the counter, 0. The pair-row sub-steps taken are
                // (N_z - 1) segregation_substeps - this.
                {"segregation_pair_substeps_skipped",
                 "pair-row sub-steps of segregation not taken, against the step's largest k (per-band sub-steps)",
                 "segregation pair-row sub-steps skipped", true,
                 [](const Scene&, std::int64_t) { return std::uint64_t(0); }}};
    }

    Segregation(const Params& p, const RuleSetup& s)
        : Segregation(p, s.gdot, s.scene.dz(), s.scene.time.dt, s.scene.conversion, s.scene.draw_bits) {
        halves_.set_band(s.band);
    }
    Segregation(const SegregationParams& p, const std::vector<double>& gdot, double dz, double dt, Conversion conv,
                int draw_bits = 16)
        : dt_(dt), substeps_(p.substeps), per_band_(p.substep_k == SegregationSubstepK::band),
          halves_(p.mean, conv, k_rows(p.k_s, gdot, dz), !p.substeps, draw_bits == 16,
                  p.draws == SegregationDraws::events && p.substeps && p.mean == SegregationMean::row),
          plan_(p.c_max, dt) {}

    // counts: swaps, sub-steps (on the process that owns row 0), and the pair-row
    // sub-steps skipped (by the owner of each pair-row's lower row).
    void apply(StepContext& c, std::uint64_t* counts) override {
        const Result r = one_step(c.s, c.seed, c.step, c.threads, c.band, c.coll);
        counts[0] += r.swaps;
        if (c.band.first == 0) counts[1] += r.substeps;
        counts[2] += r.skipped;
    }
    // The strict mode refuses as early as possible: a c beyond the conversion on the initial lattice.
    void start(StepContext& c) override {
        if (substeps_) return;
        for (std::uint32_t h = 0; h < 2; ++h) {
            c.coll.refresh_halo(c.s, c.band);
            const double cm = max_c(c.s, h, c.threads, c.band, c.coll);
            if (cm > halves_.conversion().lim) throw segregation_too_fast(halves_.conversion().conv, cm, dt_, "on the initial lattice");
        }
    }

    struct Result {
        std::uint64_t swaps = 0;
        std::uint64_t substeps = 1;  // k (per band: K, the largest k_P)
        std::uint64_t skipped = 0;   // per band: the sum of K - k_P over the pair-rows this process counts
    };

    // The largest c = r dt (time.dt, not a sub-step's) of the pairs of half-step h on
    // this state (no draws).
    double max_c(const Lattice& s, std::uint32_t h, int threads, const Band& band, Collective& coll) {
        halves_.set_band(band);
        return coll.max(plan_.local_max_c(s, h, threads, halves_));
    }
    double max_c(const Lattice& s, std::uint32_t h, int threads) {
        return max_c(s, h, threads, Band::whole(s.rows()), Collective::single());
    }
    bool substeps() const { return substeps_; }
    // The sub-steps each pair of rows took in the last step, indexed by its lower row
    // (N_z - 1 of them): per band its k_P (0 for a pair-row outside this process's band),
    // lattice-wide the step's k for all; 1 before the first step and in the strict mode.
    std::vector<std::uint32_t> pair_substeps() const {
        if (per_band_ && substeps_ && !plan_.pair_k().empty()) return plan_.pair_k();
        return std::vector<std::uint32_t>(static_cast<std::size_t>(std::max<Index>(halves_.band().nz - 1, 0)),
                                          static_cast<std::uint32_t>(last_k_));
    }

  private:  // one_step: through apply() only
    // One step of the rule: k sub-steps of both half-steps. Throws ProbabilityError
    // in the strict mode if some pair's c exceeds what the conversion allows (the
    // generic path before its half-step changes anything, the row-mean path after it:
    // either way the Simulation then refuses to continue), and in the default mode
    // only if k would pass max_substeps (c > 2^24 c_max), before anything changes.
    // Split across processes (band.hpp), each half-step first refreshes the halo rows,
    // and the largest c is agreed before it is judged, so every process throws or none.
    Result one_step(Lattice& s, std::uint64_t seed, std::uint64_t step, int threads, const Band& band, Collective& coll) {
        halves_.set_band(band);
        Result res;
        bool means_current = false;  // the half-steps' row means describe this state
        if (substeps_ && per_band_) return per_band_step(s, seed, step, threads, coll, means_current);
        if (substeps_) res.substeps = plan_.k(s, threads, coll, halves_, means_current);
        const std::uint64_t k = res.substeps;
        last_k_ = k;
        const double dt = k == 1 ? dt_ : dt_ / static_cast<double>(k);
        for (std::uint64_t q = 0; q < k; ++q) {
            const SegregationDrawKey d = k == 1 ? SegregationDrawKey{seed, Stream::segregation}
                                                : SegregationDrawKey{substep_key(seed, q), Stream::segregation_substep};
            const SegregationSubstep sub{dt, d};
            for (std::uint32_t h = 0; h < 2; ++h) {
                res.swaps += halves_.half_step(s, sub, step, h, dt_, threads, coll, means_current);
                means_current = false;
            }
        }
        return res;
    }

    // Per band: K = max k_P sub-steps, sub-step q running the pair-rows of each half-step
    // whose k_P it is a sub-step of (SegregationSubstep). A half-step none of whose
    // pair-rows, on any process, takes part in q (its largest k_P, agreed, says so) is
    // skipped, halo exchange and all, on every process alike: it would change nothing.
    Result per_band_step(Lattice& s, std::uint64_t seed, std::uint64_t step, int threads, Collective& coll,
                         bool& means_current) {
        Result res;
        std::uint64_t Kh[2];
        plan_.pair_k(s, threads, coll, halves_, means_current, Kh);
        const std::uint64_t K = std::max(Kh[0], Kh[1]);
        res.substeps = K;
        const std::vector<std::uint32_t>& kp = plan_.pair_k();
        const Band& band = halves_.band();
        for (std::uint32_t h = 0; h < 2; ++h) {
            const Band::Pairs pr = band.pairs(h);
            for (Index k = 0; k < pr.count; ++k) {
                const Index g = pr.lo0 + 2 * k;
                if (band.counts(g)) res.skipped += K - kp[static_cast<std::size_t>(g)];
            }
        }
        keys_.resize(static_cast<std::size_t>(K));
        if (K > 1)
            for (std::uint64_t q = 0; q < K; ++q) keys_[q] = substep_key(seed, q);
        SegregationSubstep sub{dt_, SegregationDrawKey{seed, Stream::segregation}, kp.data(), K, 0, dt_, keys_.data()};
        for (std::uint64_t q = 0; q < K; ++q) {
            sub.q = q;
            for (std::uint32_t h = 0; h < 2; ++h) {
                if (q % (K / Kh[h]) != 0) continue;  // no pair-row of half-step h takes part in q
                res.swaps += halves_.half_step(s, sub, step, h, dt_, threads, coll, means_current);
                means_current = false;
            }
        }
        return res;
    }

    static std::vector<double> k_rows(double k_s, const std::vector<double>& gdot, double dz) {
        std::vector<double> k;
        for (double g : gdot) k.push_back(k_s * std::abs(g) / dz);
        return k;
    }

    double dt_;
    bool substeps_;
    bool per_band_;  // substep_k = "band"
    SegregationHalfSteps halves_;
    SegregationSubsteps plan_;
    std::vector<std::uint64_t> keys_;  // per band: substep_key(seed, q) of the step's sub-steps
    std::uint64_t last_k_ = 1;         // lattice-wide: the last step's k (pair_substeps)
};

}  // namespace grainca
