// Segregation (paper, open systems): a cell larger than its mean sbar rises, a smaller
// one sinks, with velocity u = k_s |gdot| (s / sbar - 1) in H per unit time.
// Brick-wall form: half-step h = 0 pairs rows (2k, 2k+1), h = 1 pairs (2k+1, 2k+2).
// A pair (lo, hi) in column j with s_lo > s_hi swaps with rate
//     r = (k_s / dz) ( |gdot_lo| max(s_lo / m_lo - 1, 0) + |gdot_hi| max(1 - s_hi / m_hi, 0) )
// and probability p(r dt) (conversion.hpp); a pair with s_lo <= s_hi never swaps.
// sbar is the row mean, the mean of the x-neighbours (s[i,j-1] + s[i,j+1]) / 2, or of
// the z-neighbours (s[i-1,j] + s[i+1,j]) / 2 (the one that exists at a wall), all taken
// at the start of the half-step. The calibrated conversion gives both cells of a pair
// the shared mean m_lo = m_hi = (sbar_lo + sbar_hi) / 2, which removes the O(c) bias of
// own-row means in a mixture; the literal conversion keeps the paper's m = own sbar.
#pragma once

#include "conversion.hpp"
#include "lattice.hpp"
#include "parallel.hpp"
#include "random.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

namespace grainca {

// c beyond what the conversion can represent: name the parameter and its bound.
inline ProbabilityError segregation_too_fast(Conversion conv, double c, double dt, const std::string& where) {
    const double limit = segregation_c_limit(conv);
    const std::string what = conv == Conversion::literal ? "with rates.conversion = \"literal\", p = rate*dt reaches "
                                                         : "c = rate*dt reaches ";
    return ProbabilityError("segregation: " + what + show_number(c) + " > " + show_number(limit) + " " + where +
                            "; the largest admissible time.dt is " + show_number(dt * limit / c));
}

class Segregation {
  public:
    Segregation(const SegregationParams& p, const std::vector<double>& gdot, double dz, double dt, Conversion conv)
        : mean_(p.mean), conv_(conv), dt_(dt), c_limit_(segregation_c_limit(conv)) {
        for (double g : gdot) k_row_.push_back(p.k_s * std::abs(g) / dz);
    }

    // Both half-steps; returns the number of swaps. Throws ProbabilityError, before
    // the half-step changes anything, if some pair's c exceeds what the conversion allows.
    std::uint64_t apply(Lattice& s, std::uint64_t seed, std::uint64_t step, int threads) {
        std::uint64_t swaps = 0;
        for (std::uint32_t h = 0; h < 2; ++h) swaps += half_step(s, seed, step, h, threads);
        return swaps;
    }

    // The largest c = r dt of the pairs of half-step h on this state (no draws).
    double max_c(const Lattice& s, std::uint32_t h, int threads) {
        prepare_means(s, threads);
        const Index nz = s.rows(), nx = s.cols(), npairs = (nz - h) / 2;
        double cmax = 0;
#pragma omp parallel for collapse(2) schedule(static) reduction(max : cmax) num_threads(threads)
        for (Index k = 0; k < npairs; ++k)
            for (Index j = 0; j < nx; ++j) cmax = std::max(cmax, c_of(s, h + 2 * k, j));
        return cmax;
    }

  private:
    std::uint64_t half_step(Lattice& s, std::uint64_t seed, std::uint64_t step, std::uint32_t h, int threads) {
        const Index nz = s.rows(), nx = s.cols(), npairs = (nz - h) / 2, nblocks = (nx + 3) / 4;
        prepare_means(s, threads);
        swap_.assign(static_cast<std::size_t>(npairs * nx), 0);
        double cmax = 0;
        // Decide every pair from the state at the start of the half-step ...
#pragma omp parallel for collapse(2) schedule(static) reduction(max : cmax) num_threads(threads)
        for (Index k = 0; k < npairs; ++k)
            for (Index b = 0; b < nblocks; ++b) {
                const Index lo = h + 2 * k, j0 = 4 * b, j1 = std::min(j0 + 4, nx);
                double c[4] = {0, 0, 0, 0};
                bool any = false;
                for (Index j = j0; j < j1; ++j) {
                    c[j - j0] = c_of(s, lo, j);
                    any |= c[j - j0] > 0;
                    cmax = std::max(cmax, c[j - j0]);
                }
                if (!any) continue;
                const Block u(seed, step, Stream::segregation, h, static_cast<std::uint64_t>(lo), b);
                for (Index j = j0; j < j1; ++j)
                    swap_[k * nx + j] = c[j - j0] > 0 && u.u[j - j0] < segregation_probability(c[j - j0], conv_);
            }
        if (cmax > c_limit_) throw segregation_too_fast(conv_, cmax, dt_, "at step " + std::to_string(step));
        // ... then apply them, so no decision sees a swap of the same half-step.
        std::uint64_t swaps = 0;
#pragma omp parallel for collapse(2) schedule(static) reduction(+ : swaps) num_threads(threads)
        for (Index k = 0; k < npairs; ++k)
            for (Index j = 0; j < nx; ++j)
                if (swap_[k * nx + j]) {
                    const Index lo = h + 2 * k;
                    std::swap(s.data()[lo * nx + j], s.data()[(lo + 1) * nx + j]);
                    ++swaps;
                }
        return swaps;
    }

    // The mean size cell (i, j) compares itself with.
    double own_mean(const Lattice& s, Index i, Index j) const {
        const Index nz = s.rows(), nx = s.cols();
        const double* d = s.data();
        switch (mean_) {
            case SegregationMean::row: return row_mean_[i];
            case SegregationMean::x_neighbours:
                return 0.5 * (d[i * nx + (j + nx - 1) % nx] + d[i * nx + (j + 1) % nx]);
            case SegregationMean::z_neighbours:
                if (i == 0) return d[nx + j];
                if (i == nz - 1) return d[(nz - 2) * nx + j];
                return 0.5 * (d[(i - 1) * nx + j] + d[(i + 1) * nx + j]);
        }
        return 0;
    }

    double c_of(const Lattice& s, Index lo, Index j) const {
        const Index nx = s.cols();
        const double s_lo = s.data()[lo * nx + j], s_hi = s.data()[(lo + 1) * nx + j];
        if (!(s_lo > s_hi)) return 0;
        double m_lo = own_mean(s, lo, j), m_hi = own_mean(s, lo + 1, j);
        if (conv_ == Conversion::calibrated) m_lo = m_hi = 0.5 * (m_lo + m_hi);
        const double r = k_row_[lo] * std::max(s_lo / m_lo - 1.0, 0.0) + k_row_[lo + 1] * std::max(1.0 - s_hi / m_hi, 0.0);
        return r * dt_;
    }

    void prepare_means(const Lattice& s, int threads) {
        if (mean_ != SegregationMean::row) return;
        const Index nz = s.rows(), nx = s.cols();
        row_mean_.resize(static_cast<std::size_t>(nz));
#pragma omp parallel for schedule(static) num_threads(threads)
        for (Index i = 0; i < nz; ++i) row_mean_[i] = row_sum(s.data() + i * nx, nx) / static_cast<double>(nx);
    }

    SegregationMean mean_;
    Conversion conv_;
    double dt_, c_limit_;
    std::vector<double> k_row_;  // k_s |gdot_i| / dz
    std::vector<double> row_mean_;
    std::vector<std::uint8_t> swap_;  // scratch: the decisions of one half-step
};

}  // namespace grainca
