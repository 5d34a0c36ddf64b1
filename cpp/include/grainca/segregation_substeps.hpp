// Segregation's sub-steps (docs/model.md; the maths at the top of segregation.hpp): the
// one place that decides how many sub-steps k a step takes. At the start of the rule in
// every step the largest c = r dt (time.dt) over the pairs of both half-steps is found on
// the current state, agreed across processes by a maximum, and k = ceil(c / c_max)
// where it exceeds c_max (1 otherwise). With row means a cheap upper bound comes first
// (row_bound), then a lower bound from the chunks that held the largest c last time
// (the probes), and only when they disagree on k the exact c (local_max_c). Whatever
// settles it, k is the k of the exact c, so the bits never depend on which did.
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
    std::vector<double> chunk_max_;  // scratch: each chunk's largest c (local_max_c)
};

}  // namespace grainca
