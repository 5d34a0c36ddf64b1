// Segregation's sub-steps (docs/model.md; the maths at the top of segregation.hpp): the
// one place that decides how many sub-steps a step takes. At the start of the rule in
// every step the pair c = r dt (time.dt) is found on the current state and the step's
// sub-steps follow from it, in one of two ways (scene segregation.substep_k):
// - lattice-wide (k): the largest c over the pairs of both half-steps, agreed across
//   processes by a maximum, and k = ceil(c / c_max) where it exceeds c_max (1 otherwise).
//   With row means a cheap upper bound comes first (row_bound), then a lower bound from
//   the chunks that held the largest c last time (the probes), and only when they
//   disagree on k the exact c (local_max_c).
// - per band (pair_k): each pair of rows P its own k_P = the smallest power of two
//   >= ceil(c_P / c_max), c_P its own largest c; the step takes K = max k_P sub-steps and
//   P takes part in those q with q % (K / k_P) == 0 (segregation.hpp). c_P reads only
//   the pair's two rows (and their halo with neighbour means), which every holder of
//   them has bit for bit, so every process computes the same k_P; only the largest k of
//   each half-step is agreed, by a maximum. With row means the pair-row's bound settles
//   k_P = 1, then its probe chunk (where its largest c was last time) a lower bound, and
//   only a pair-row where they disagree computes its exact c_P.
// Whatever settles it, k (k_P) is the k of the exact c, so the bits never depend on which did.
#pragma once

#include "band.hpp"
#include "lattice.hpp"
#include "params.hpp"
#include "segregation_kernels.hpp"
#include "show.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

namespace grainca {

class SegregationSubsteps {
  public:
    SegregationSubsteps(double c_max, double dt) : c_max_(c_max), dt_(dt) {}

    // The sub-steps k of this step on state s (a collective call when split: every
    // process gets the same k, or the same refusal). means_current is set when the
    // half-steps' row means and row statistics now describe s (row_stats ran on it).
    std::uint64_t k(Lattice& s, int threads, Collective& coll, SegregationHalfSteps& hs, bool& means_current) {
        coll.refresh_halo(s, hs.band());
        double c = 0;
        bool settled = false;
        if (hs.mean() == SegregationMean::row) {
            hs.row_stats(s, threads);
            means_current = true;
            c = coll.max(row_bound(hs));
            if (c > c_max_) {
                const double low = coll.max(probe_c(s, hs));
                settled = substeps_unchecked(low, c_max_) == substeps_unchecked(c, c_max_);
                if (settled) c = low;  // the k of every c in [low, bound]
            }
        }
        if (!settled && (hs.mean() != SegregationMean::row || c > c_max_)) {
            double exact = 0;
            for (std::uint32_t h = 0; h < 2; ++h) exact = std::max(exact, local_max_c(s, h, threads, hs, means_current));
            c = coll.max(exact);
        }
        return substeps_for(c, c_max_);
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

    // The largest c (with time.dt) of this process's pairs of half-step h: with row
    // means the half-step's own rate loop, so an unsplit step's c is the very number
    // its half-step 0 computes. Also notes the probes of half-step h.
    double local_max_c(const Lattice& s, std::uint32_t h, int threads, SegregationHalfSteps& hs, bool means_current = false) {
        if (!means_current) hs.prepare_means(s, threads);
        const Band& band = hs.band();
        const Band::Pairs pr = band.pairs(h);
        const Index nx = s.cols(), npairs = pr.count, off = band.offset, cw = 4 * SegregationHalfSteps::L;
        double cmax = 0;
        if (hs.mean() == SegregationMean::row) {
            const Index nchunks = (nx + cw - 1) / cw;
            chunk_max_.resize(static_cast<std::size_t>(npairs * nchunks));
#pragma omp parallel for collapse(2) schedule(static) reduction(max : cmax) num_threads(threads)
            for (Index k = 0; k < npairs; ++k)
                for (Index ch = 0; ch < nchunks; ++ch) {
                    const double m = hs.chunk_c(s, pr.lo0 + 2 * k, ch * cw, dt_);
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
                probes.push_back(Probe{pr.lo0 + 2 * (i / nchunks), (i % nchunks) * cw});
            }
            return cmax;
        }
#pragma omp parallel for collapse(2) schedule(static) reduction(max : cmax) num_threads(threads)
        for (Index k = 0; k < npairs; ++k)
            for (Index j = 0; j < nx; ++j) cmax = std::max(cmax, hs.c_of(s, pr.lo0 - off + 2 * k, j, dt_));
        return cmax;
    }

    // The smallest power of two >= substeps_for(c, c_max): a pair-row's k_P. Powers of
    // two nest: the pair-rows of k_P take part in every (K / k_P)-th of the K sub-steps.
    static std::uint64_t pair_substeps_for(double c, double c_max) {
        const std::uint64_t k = substeps_for(c, c_max);
        std::uint64_t p = 1;
        while (p < k) p <<= 1;
        return p;  // <= max_substeps, itself a power of two
    }
    // pair_substeps_for as a number, without its refusal.
    static double pair_substeps_unchecked(double c, double c_max) {
        const double k = substeps_unchecked(c, c_max);
        double p = 1;
        while (p < k) p *= 2;
        return p;
    }

    // Per band: each pair-row's k_P on state s into pair_k() (indexed by the global lower
    // row; the pair-rows of this process's band, both half-steps), and the largest k_P of
    // each half-step over all processes into K[0], K[1] (a collective call when split:
    // every process gets the same K, or the same refusal). means_current as for k().
    void pair_k(Lattice& s, int threads, Collective& coll, SegregationHalfSteps& hs, bool& means_current, std::uint64_t K[2]) {
        coll.refresh_halo(s, hs.band());
        const Band& band = hs.band();
        const Index nx = s.cols(), off = band.offset, cw = 4 * SegregationHalfSteps::L, nchunks = (nx + cw - 1) / cw;
        k_pair_.assign(static_cast<std::size_t>(std::max<Index>(band.nz - 1, 0)), 0);
        c_pair_.assign(k_pair_.size(), 0.0);
        if (probe_pair_.size() != k_pair_.size()) probe_pair_.assign(k_pair_.size(), 0);
        // The pair-rows whose exact c_P is needed (their lower rows, global).
        std::vector<Index>& exact = exact_;
        exact.clear();
        if (hs.mean() == SegregationMean::row) {
            hs.row_stats(s, threads);
            means_current = true;
            const RowStats& st = hs.stats();
            for (std::uint32_t h = 0; h < 2; ++h) {
                const Band::Pairs pr = band.pairs(h);
                for (Index k = 0; k < pr.count; ++k) {
                    const Index g = pr.lo0 + 2 * k, lo = g - off;
                    const double bound = hs.row_pair_row(g, dt_).c(st.top[lo], st.bottom[lo + 1]);
                    double& c = c_pair_[static_cast<std::size_t>(g)];
                    c = bound;
                    if (!(bound > c_max_)) continue;  // k_P = 1 for every c <= bound
                    const double low = hs.chunk_c(s, g, probe_pair_[static_cast<std::size_t>(g)] * cw, dt_);
                    if (pair_substeps_unchecked(low, c_max_) == pair_substeps_unchecked(bound, c_max_)) c = low;
                    else exact.push_back(g);
                }
            }
            // The exact c_P of the rest: every chunk of each, in parallel, then each
            // pair-row's largest (and its chunk, the next probe) in chunk order.
            const Index ne = static_cast<Index>(exact.size());
            chunk_max_.resize(static_cast<std::size_t>(ne * nchunks));
#pragma omp parallel for collapse(2) schedule(static) num_threads(threads)
            for (Index e = 0; e < ne; ++e)
                for (Index ch = 0; ch < nchunks; ++ch)
                    chunk_max_[static_cast<std::size_t>(e * nchunks + ch)] = hs.chunk_c(s, exact[e], ch * cw, dt_);
            for (Index e = 0; e < ne; ++e) {
                const std::size_t g = static_cast<std::size_t>(exact[e]);
                Index best = 0;
                for (Index ch = 1; ch < nchunks; ++ch)
                    if (chunk_max_[static_cast<std::size_t>(e * nchunks + ch)] > chunk_max_[static_cast<std::size_t>(e * nchunks + best)])
                        best = ch;
                c_pair_[g] = chunk_max_[static_cast<std::size_t>(e * nchunks + best)];
                probe_pair_[g] = best;
            }
        } else {
            hs.prepare_means(s, threads);
            for (std::uint32_t h = 0; h < 2; ++h) {
                const Band::Pairs pr = band.pairs(h);
#pragma omp parallel for schedule(static) num_threads(threads)
                for (Index k = 0; k < pr.count; ++k) {
                    const Index g = pr.lo0 + 2 * k;
                    double cm = 0;
                    for (Index j = 0; j < nx; ++j) cm = std::max(cm, hs.c_of(s, g - off, j, dt_));
                    c_pair_[static_cast<std::size_t>(g)] = cm;
                }
            }
        }
        // Each half-step's largest k_P, agreed; refused (everywhere) beyond max_substeps.
        double local[2] = {1, 1}, cmax = 0;
        for (std::uint32_t h = 0; h < 2; ++h) {
            const Band::Pairs pr = band.pairs(h);
            for (Index k = 0; k < pr.count; ++k) {
                const double c = c_pair_[static_cast<std::size_t>(pr.lo0 + 2 * k)];
                local[h] = std::max(local[h], pair_substeps_unchecked(c, c_max_));
                cmax = std::max(cmax, c);
            }
        }
        const double K0 = coll.max(local[0]), K1 = coll.max(local[1]);
        if (!(std::max(K0, K1) <= static_cast<double>(max_substeps))) substeps_for(coll.max(cmax), c_max_);  // throws
        K[0] = static_cast<std::uint64_t>(K0);
        K[1] = static_cast<std::uint64_t>(K1);
        for (std::uint32_t h = 0; h < 2; ++h) {
            const Band::Pairs pr = band.pairs(h);
            for (Index k = 0; k < pr.count; ++k) {
                const std::size_t g = static_cast<std::size_t>(pr.lo0 + 2 * k);
                k_pair_[g] = static_cast<std::uint32_t>(pair_substeps_for(c_pair_[g], c_max_));
            }
        }
    }
    // k_P of each pair-row of the last pair_k (0 outside this process's band).
    const std::vector<std::uint32_t>& pair_k() const { return k_pair_; }

  private:
    // An upper bound of every pair's c (time.dt) over both half-steps, from the row
    // statistics: the pair rate of the lower row's largest and the upper row's smallest
    // size, which is >= every pair's c (each operation is monotone, rounding included).
    double row_bound(const SegregationHalfSteps& hs) const {
        const Band& band = hs.band();
        const RowStats& st = hs.stats();
        double bound = 0;
        for (std::uint32_t h = 0; h < 2; ++h) {
            const Band::Pairs pr = band.pairs(h);
            for (Index k = 0; k < pr.count; ++k) {
                const Index g = pr.lo0 + 2 * k, lo = g - band.offset;
                const double b = hs.row_pair_row(g, dt_).c(st.top[lo], st.bottom[lo + 1]);
                bound = b > bound ? b : bound;
            }
        }
        return bound;
    }

    // A lower bound of this process's largest c now: the largest c of its probe chunks (0
    // before any exact search): c_probe <= c <= bound, so where ceil(c_probe / c_max) and
    // ceil(bound / c_max) are equal they are k.
    double probe_c(const Lattice& s, const SegregationHalfSteps& hs) const {
        const Band& band = hs.band();
        double low = 0.0;
        for (const std::vector<Probe>& probes : probes_)
            for (const Probe& q : probes) {
                const Index lo = q.g - band.offset;
                if (lo < 0 || lo + 1 >= band.rows || q.j0 >= s.cols()) continue;
                low = std::max(low, hs.chunk_c(s, q.g, q.j0, dt_));
            }
        return low;
    }

    double c_max_, dt_;
    // Where the largest c were when last computed exactly, per half-step (a speed hint
    // only: it can settle k, never change it, so it is not part of a checkpoint).
    struct Probe {
        Index g, j0;  // lower row (global) and first column of a chunk of pairs
    };
    static constexpr Index probe_chunks = 16;
    std::vector<Probe> probes_[2];
    std::vector<double> chunk_max_;  // scratch: each chunk's largest c (local_max_c, pair_k)
    // Per band (pair_k), per global pair-row: k_P, its c_P (or a c of the same k_P), and the
    // chunk that held its largest c when last computed exactly (a speed hint, as probes_).
    std::vector<std::uint32_t> k_pair_;
    std::vector<double> c_pair_;
    std::vector<Index> probe_pair_, exact_;
};

}  // namespace grainca
