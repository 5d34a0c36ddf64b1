// The lattice: N_z rows (i = 0 at the bottom wall) by N_x columns (j, periodic),
// one grainsize s[i,j] > 0 per cell, row-major so that a row is contiguous.
// H = 1, dz = 1 / N_z, z_i = (i + 1/2) dz.
#pragma once

#include "parallel.hpp"

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <vector>

namespace grainca {

using Index = std::int64_t;
using Lattice = Eigen::Array<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Column = Eigen::Array<double, Eigen::Dynamic, 1>;

inline double row_centre(Index i, Index nz) { return (static_cast<double>(i) + 0.5) / nz; }

// Sum of a row in an order fixed by j alone (eight interleaved partial sums,
// combined as a fixed tree), never by the address of the row or the thread that
// sums it: row means feed swap decisions, so their bits must not vary.
GRAINCA_KERNEL inline double row_sum(const double* __restrict s, Index nx) {
    double acc[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    Index j = 0;
    for (; j + 8 <= nx; j += 8)
        for (int k = 0; k < 8; ++k) acc[k] += s[j + k];
    for (int k = 0; j < nx; ++j, ++k) acc[k] += s[j];
    return ((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7]));
}

// Swaps a[j] and b[j] where mask[j] is all ones (mask 0 or -1); returns the count.
// Integer blends, so the loop vectorises and no value passes through an FP unit.
GRAINCA_KERNEL inline std::uint64_t swap_where(double* __restrict a, double* __restrict b,
                                              const std::int64_t* __restrict mask, Index n) {
    std::int64_t count = 0;
    for (Index j = 0; j < n; ++j) {
        std::uint64_t x, y;
        std::memcpy(&x, a + j, 8);
        std::memcpy(&y, b + j, 8);
        const std::uint64_t d = (x ^ y) & static_cast<std::uint64_t>(mask[j]);
        x ^= d;
        y ^= d;
        std::memcpy(a + j, &x, 8);
        std::memcpy(b + j, &y, 8);
        count -= mask[j];
    }
    return static_cast<std::uint64_t>(count);
}

// The means of `rows` consecutive rows starting at s, into out: the one place a row
// mean is computed (segregation's decisions, the records, Python), so all agree.
inline void row_means(const double* s, Index rows, Index nx, double* out, int threads = 1) {
#pragma omp parallel for schedule(static) num_threads(threads)
    for (Index i = 0; i < rows; ++i) out[i] = row_sum(s + i * nx, nx) / static_cast<double>(nx);
}

// The grading bin of size s: the first upper edge >= s (numpy: searchsorted(edges, s,
// side="left")); a size above the top edge (which cannot occur) counts in the last bin.
inline std::size_t size_bin(const std::vector<double>& edges, double s) {
    const auto k = static_cast<std::size_t>(std::lower_bound(edges.begin(), edges.end(), s) - edges.begin());
    return std::min(k, edges.size() - 1);
}

inline std::vector<double> row_means(const Lattice& s) {
    std::vector<double> m(static_cast<std::size_t>(s.rows()));
    row_means(s.data(), s.rows(), s.cols(), m.data());
    return m;
}

}  // namespace grainca
