// Mixing (remixing): random swaps with the row above or below, independent of size,
// with diffusivity D (H^2 per unit time; the paper's frequency D / dz^2).
// Brick-wall form as for segregation: half-step h = 0 pairs rows (2k, 2k+1), h = 1
// pairs (2k+1, 2k+2); each pair swaps with probability p(lam), lam = D dt / dz^2
// (conversion.hpp). A pair's decision reads nothing but its own draw, so the swaps of
// a half-step are applied as they are drawn.
#pragma once

#include "conversion.hpp"
#include "lattice.hpp"
#include "parallel.hpp"
#include "random.hpp"

#include <algorithm>
#include <cstdint>

namespace grainca {

class Mixing {
  public:
    Mixing(const MixingParams& p, double dz, double dt, Conversion conv)
        : p_(mixing_probability(p.D * dt / (dz * dz), conv)) {}

    std::uint64_t apply(Lattice& s, std::uint64_t seed, std::uint64_t step, int threads) const {
        const Index nz = s.rows(), nx = s.cols(), nblocks = (nx + 3) / 4;
        std::uint64_t swaps = 0;
        for (std::uint32_t h = 0; h < 2; ++h) {
            const Index npairs = (nz - h) / 2;
#pragma omp parallel for collapse(2) schedule(static) reduction(+ : swaps) num_threads(threads)
            for (Index k = 0; k < npairs; ++k)
                for (Index b = 0; b < nblocks; ++b) {
                    const Index lo = h + 2 * k, j0 = 4 * b, j1 = std::min(j0 + 4, nx);
                    const Block u(seed, step, Stream::mixing, h, static_cast<std::uint64_t>(lo), b);
                    double* a = s.data() + lo * nx;
                    for (Index j = j0; j < j1; ++j)
                        if (u.u[j - j0] < p_) {
                            std::swap(a[j], a[nx + j]);
                            ++swaps;
                        }
                }
        }
        return swaps;
    }

    double probability() const { return p_; }

  private:
    double p_;
};

}  // namespace grainca
