// Comminution (paper, closed systems).
//   sbar[i,j] = mean(s[i,j-n..j-1], s[i,j+1..j+n])            (periodic in j)
//   eligible  : |s[i,j] - sbar[i,j]| <= beta s[i,j]            (state at the start of the step)
//   an eligible cell breaks with probability p_i = P(k_b |gdot_i| dt)   (conversion.hpp)
//   and then s[i,j] <- U s[i,j],  U ~ Uniform(0, 1), never 0.
// Eligibility is judged for the whole lattice before any cell breaks (a synchronous
// update), so the result cannot depend on the order cells are visited.
// Draws. Dense form (p_i >= sparse_below, and always in a closed system): eligible cell
// j breaks when its word of the `comminution_break` stream is below word_threshold(p_i),
// and U comes from the `comminution_fragment` draw keyed by the cell. Sparse form (an
// open system with p_i < sparse_below): candidate breaks are the events of
// for_each_event over the row (`comminution_events`), a candidate on an eligible cell
// breaks (thinning: every eligible cell then breaks with probability p_i exactly), and
// U comes from words 2-3 of the event's draw.
// A closed system (comminution alone) keeps the list of eligible cells: a break can
// change the eligibility only of cells within n of it, so a step costs the few cells
// near the absorbing state rather than the whole lattice.
#pragma once

#include "conversion.hpp"
#include "lattice.hpp"
#include "parallel.hpp"
#include "random.hpp"

#include <algorithm>
#include <cstdint>
#include <limits>
#include <vector>

namespace grainca {

class Comminution {
  public:
    Comminution(const ComminutionParams& p, const std::vector<double>& gdot, double dt, Conversion conv, bool closed)
        : beta_(p.beta), n_(p.neighbourhood), closed_(closed) {
        for (double g : gdot) {
            const double prob = breakage_probability(p.k_b * std::abs(g) * dt, conv);
            p_row_.push_back(prob);
            threshold_.push_back(word_threshold(prob));
            sparse_.push_back(!closed && prob < sparse_below);
        }
    }

    // Cells that can break now: eligible, in a row whose breakage probability is not zero.
    std::uint64_t can_break(const Lattice& s, int threads) {
        if (closed_) {
            if (!lists_ready_) build_lists(s, threads);
            std::uint64_t n = 0;
            for (std::size_t i = 0; i < list_.size(); ++i) n += p_row_[i] > 0 ? list_[i].size() : 0;
            return n;
        }
        mark_all(s, threads);
        std::uint64_t n = 0;
        const Index nz = s.rows(), nx = s.cols();
#pragma omp parallel for schedule(static) reduction(+ : n) num_threads(threads)
        for (Index i = 0; i < nz; ++i) {
            if (!(p_row_[i] > 0)) continue;
            const std::uint8_t* e = eligible_.data() + i * nx;
            std::uint64_t k = 0;
            for (Index j = 0; j < nx; ++j) k += e[j];
            n += k;
        }
        return n;
    }

    // One step of the rule; returns the number of breaks. The lattice must not have
    // changed since can_break() unless invalidate() was called.
    std::uint64_t apply(Lattice& s, std::uint64_t seed, std::uint64_t step, int threads) {
        if (closed_) return apply_closed(s, seed, step, threads);
        const Index nz = s.rows(), nx = s.cols();
        if (eligible_.size() != static_cast<std::size_t>(nz * nx) || !marked_) mark_all(s, threads);
        marked_ = false;
        std::uint64_t breaks = 0;
#pragma omp parallel for schedule(dynamic, 1) reduction(+ : breaks) num_threads(threads)
        for (Index i = 0; i < nz; ++i) {
            if (!(p_row_[i] > 0)) continue;
            double* row = s.data() + i * nx;
            const std::uint8_t* e = eligible_.data() + i * nx;
            if (sparse_[i]) {
                for_each_event(p_row_[i], nx, seed, step, Stream::comminution_events, 0, static_cast<std::uint64_t>(i),
                               [&](std::int64_t j, const Words& w) {
                                   if (!e[j]) return;
                                   row[j] = fragment(row[j], w[2], w[3]);
                                   ++breaks;
                               });
                continue;
            }
            for (Index j0 = 0; j0 < nx; j0 += 4 * L) breaks += dense_chunk(row, e, i, j0, std::min<Index>(4 * L, nx - j0), seed, step);
        }
        return breaks;
    }

    // The lattice changed under the rule's feet (a shuffle, a restore).
    void invalidate() { lists_ready_ = false, marked_ = false; }

    bool is_eligible(const double* row, Index nx, Index j) const {
        double sum = 0;
        for (Index k = n_; k >= 1; --k) sum += row[(j - k % nx + nx) % nx];
        for (Index k = 1; k <= n_; ++k) sum += row[(j + k) % nx];
        const double sbar = sum / static_cast<double>(2 * n_);
        return std::abs(row[j] - sbar) <= beta_ * row[j];
    }

  private:
    static constexpr int L = 16;  // Philox lanes per chunk: 64 cells

    static double fragment(double x, std::uint32_t hi, std::uint32_t lo) {
        // A size that underflowed would be zero; the smallest normal double stands in.
        return std::max(u01_53(hi, lo) * x, std::numeric_limits<double>::min());
    }

    std::uint64_t dense_chunk(double* row, const std::uint8_t* e, Index i, Index j0, Index n,
                              std::uint64_t seed, std::uint64_t step) const {
        std::uint8_t any = 0;
        for (Index j = 0; j < n; ++j) any |= e[j0 + j];
        if (!any) return 0;
        std::uint32_t w[4 * L];
        cell_words<L>(seed, step, Stream::comminution_break, 0, static_cast<std::uint64_t>(i),
                      static_cast<std::uint64_t>(j0), w);
        const std::uint64_t t = threshold_[i];
        std::uint64_t breaks = 0;
        for (Index j = 0; j < n; ++j) {
            if (!e[j0 + j] || !(w[j] < t)) continue;
            const Index jj = j0 + j;
            const Words f = philox(seed, step, Stream::comminution_fragment, 0, static_cast<std::uint64_t>(i),
                                   static_cast<std::uint64_t>(jj));
            row[jj] = fragment(row[jj], f[0], f[1]);
            ++breaks;
        }
        return breaks;
    }

    // Eligibility of one row into e[0..nx): a branch-free pass for the interior, the
    // periodic wrap only at the ends.
    void mark_row(const double* row, Index nx, std::uint8_t* e) const {
        if (n_ == 1 && nx >= 3) {
            const double b = beta_;
            for (Index j = 1; j + 1 < nx; ++j) {
                const double sbar = (row[j - 1] + row[j + 1]) / 2.0;
                e[j] = std::abs(row[j] - sbar) <= b * row[j];
            }
            e[0] = is_eligible(row, nx, 0);
            e[nx - 1] = is_eligible(row, nx, nx - 1);
            return;
        }
        for (Index j = 0; j < nx; ++j) e[j] = is_eligible(row, nx, j);
    }

    void mark_all(const Lattice& s, int threads) {
        const Index nz = s.rows(), nx = s.cols();
        eligible_.resize(static_cast<std::size_t>(nz * nx));
        if (nz >= 2 * threads) {
#pragma omp parallel for schedule(static) num_threads(threads)
            for (Index i = 0; i < nz; ++i) mark_row(s.data() + i * nx, nx, eligible_.data() + i * nx);
        } else {
            // Few long rows (closed comminution at N_z = 1): split each row instead.
            for (Index i = 0; i < nz; ++i) {
                const double* row = s.data() + i * nx;
                std::uint8_t* e = eligible_.data() + i * nx;
                const Index chunk = 1 << 14, nchunks = (nx + chunk - 1) / chunk;
#pragma omp parallel for schedule(static) num_threads(threads)
                for (Index c = 0; c < nchunks; ++c)
                    for (Index j = c * chunk; j < std::min(nx, (c + 1) * chunk); ++j) e[j] = is_eligible_fast(row, nx, j);
            }
        }
        marked_ = true;
    }

    bool is_eligible_fast(const double* row, Index nx, Index j) const {
        if (n_ == 1 && j > 0 && j + 1 < nx) return std::abs(row[j] - (row[j - 1] + row[j + 1]) / 2.0) <= beta_ * row[j];
        return is_eligible(row, nx, j);
    }

    // -- closed systems: lists of eligible cells ---------------------------------
    void build_lists(const Lattice& s, int threads) {
        mark_all(s, threads);
        const Index nz = s.rows(), nx = s.cols();
        list_.assign(static_cast<std::size_t>(nz), {});
        for (Index i = 0; i < nz; ++i) {
            const std::uint8_t* e = eligible_.data() + i * nx;
            for (Index j = 0; j < nx; ++j)
                if (e[j]) list_[i].push_back(j);
        }
        lists_ready_ = true;
    }

    std::uint64_t apply_closed(Lattice& s, std::uint64_t seed, std::uint64_t step, int threads) {
        const Index nz = s.rows(), nx = s.cols();
        if (!lists_ready_) build_lists(s, threads);
        std::uint64_t breaks = 0;
#pragma omp parallel for schedule(dynamic, 1) reduction(+ : breaks) num_threads(threads)
        for (Index i = 0; i < nz; ++i) {
            std::vector<Index>& list = list_[i];
            if (list.empty() || !(p_row_[i] > 0)) continue;
            double* row = s.data() + i * nx;
            std::uint8_t* e = eligible_.data() + i * nx;
            const std::uint64_t t = threshold_[i];
            std::vector<Index> broken;
            // Decide every listed cell on the start-of-step state, then break them.
            Index last_block = -1;
            Words w{};
            for (Index j : list) {
                const Index b = j / 4;
                if (b != last_block) {
                    w = philox(seed, step, Stream::comminution_break, 0, static_cast<std::uint64_t>(i), static_cast<std::uint64_t>(b));
                    last_block = b;
                }
                if (w[j % 4] < t) broken.push_back(j);
            }
            for (Index j : broken) {
                const Words f = philox(seed, step, Stream::comminution_fragment, 0, static_cast<std::uint64_t>(i),
                                       static_cast<std::uint64_t>(j));
                row[j] = fragment(row[j], f[0], f[1]);
            }
            breaks += broken.size();
            if (broken.empty()) continue;
            // Re-judge the cells within n of a break; the rest keep their verdict.
            std::vector<Index> touched;
            for (Index j : broken)
                for (Index k = -n_; k <= n_; ++k) touched.push_back(((j + k) % nx + nx) % nx);
            std::sort(touched.begin(), touched.end());
            touched.erase(std::unique(touched.begin(), touched.end()), touched.end());
            for (Index j : touched) e[j] = is_eligible(row, nx, j);
            // New list, in increasing j: the old cells still eligible plus the touched ones now eligible.
            std::vector<Index> next;
            next.reserve(list.size() + touched.size());
            std::merge(list.begin(), list.end(), touched.begin(), touched.end(), std::back_inserter(next));
            next.erase(std::unique(next.begin(), next.end()), next.end());
            list.clear();
            for (Index j : next)
                if (e[j]) list.push_back(j);
        }
        return breaks;
    }

    double beta_;
    Index n_;
    bool closed_;
    std::vector<double> p_row_;
    std::vector<std::uint64_t> threshold_;
    std::vector<bool> sparse_;
    std::vector<std::uint8_t> eligible_;  // one byte per cell
    bool marked_ = false;                 // eligible_ describes the current lattice
    std::vector<std::vector<Index>> list_;  // closed systems: eligible cells of each row, increasing j
    bool lists_ready_ = false;
};

}  // namespace grainca
