// Comminution (paper, closed systems).
//   sbar[i,j] = mean(s[i,j-n..j-1], s[i,j+1..j+n])            (periodic in j)
//   eligible  : |s[i,j] - sbar[i,j]| <= beta s[i,j]            (state at the start of the step)
//   an eligible cell breaks with probability p_i = P(k_b |gdot_i| dt)   (conversion.hpp)
//   and then s[i,j] <- U s[i,j],  U ~ Uniform(0, 1), never 0.
// Eligibility is judged for the whole lattice before any cell breaks (a synchronous
// update), so the result cannot depend on the order cells are visited.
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
    Comminution(const ComminutionParams& p, const std::vector<double>& gdot, double dt, Conversion conv)
        : beta_(p.beta), n_(p.neighbourhood) {
        for (double g : gdot) p_row_.push_back(breakage_probability(p.k_b * std::abs(g) * dt, conv));
    }

    // Marks the eligible cells of the current state; returns how many can break
    // (eligible in a row whose breakage probability is not zero).
    std::uint64_t mark_eligible(const Lattice& s, int threads) {
        const Index nz = s.rows(), nx = s.cols();
        eligible_.resize(static_cast<std::size_t>(nz * nx));
        std::uint64_t count = 0;
#pragma omp parallel for collapse(2) schedule(static) reduction(+ : count) num_threads(threads)
        for (Index i = 0; i < nz; ++i)
            for (Index j = 0; j < nx; ++j) {
                const double* row = s.data() + i * nx;
                const bool e = is_eligible(row, nx, j);
                eligible_[i * nx + j] = e;
                count += (e && p_row_[i] > 0);
            }
        return count;
    }

    // Breaks the cells marked by mark_eligible; returns the number of breaks.
    std::uint64_t apply(Lattice& s, std::uint64_t seed, std::uint64_t step, int threads) const {
        const Index nz = s.rows(), nx = s.cols(), nblocks = (nx + 3) / 4;
        std::uint64_t breaks = 0;
#pragma omp parallel for collapse(2) schedule(static) reduction(+ : breaks) num_threads(threads)
        for (Index i = 0; i < nz; ++i)
            for (Index b = 0; b < nblocks; ++b) {
                const double p = p_row_[i];
                const Index j0 = 4 * b, j1 = std::min(j0 + 4, nx);
                const std::uint8_t* e = eligible_.data() + i * nx;
                bool any = false;
                for (Index j = j0; j < j1; ++j) any |= e[j] != 0;
                if (!any || p <= 0) continue;
                const Block u(seed, step, Stream::comminution_break, 0, i, b);
                for (Index j = j0; j < j1; ++j) {
                    if (!e[j] || !(u.u[j - j0] < p)) continue;
                    const Words w = philox(seed, step, Stream::comminution_fragment, 0, i, j);
                    double& x = s.data()[i * nx + j];
                    // A size that underflowed would be zero; the smallest normal double stands in.
                    x = std::max(u01_53(w[0], w[1]) * x, std::numeric_limits<double>::min());
                    ++breaks;
                }
            }
        return breaks;
    }

    bool is_eligible(const double* row, Index nx, Index j) const {
        double sum = 0;
        for (Index k = n_; k >= 1; --k) sum += row[(j - k % nx + nx) % nx];
        for (Index k = 1; k <= n_; ++k) sum += row[(j + k) % nx];
        const double sbar = sum / static_cast<double>(2 * n_);
        return std::abs(row[j] - sbar) <= beta_ * row[j];
    }

    const std::vector<std::uint8_t>& eligible() const { return eligible_; }

  private:
    double beta_;
    Index n_;
    std::vector<double> p_row_;
    std::vector<std::uint8_t> eligible_;  // scratch, one byte per cell
};

}  // namespace grainca
