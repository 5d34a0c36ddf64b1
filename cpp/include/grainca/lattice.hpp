// The lattice: N_z rows (i = 0 at the bottom wall) by N_x columns (j, periodic),
// one grainsize s[i,j] > 0 per cell, row-major so that a row is contiguous.
// H = 1, dz = 1 / N_z, z_i = (i + 1/2) dz.
#pragma once

#include <Eigen/Core>

#include <cmath>
#include <cstdint>
#include <vector>

namespace grainca {

using Index = std::int64_t;
using Lattice = Eigen::Array<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using Column = Eigen::Array<double, Eigen::Dynamic, 1>;

inline double row_centre(Index i, Index nz) { return (static_cast<double>(i) + 0.5) / nz; }

// Sum of a row in an order fixed by j alone (eight interleaved partial sums,
// combined as a fixed tree), never by the address of the row or the thread that
// sums it: row means feed swap decisions, so their bits must not vary.
inline double row_sum(const double* s, Index nx) {
    double acc[8] = {0, 0, 0, 0, 0, 0, 0, 0};
    Index j = 0;
    for (; j + 8 <= nx; j += 8)
        for (int k = 0; k < 8; ++k) acc[k] += s[j + k];
    for (int k = 0; j < nx; ++j, ++k) acc[k] += s[j];
    return ((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7]));
}

inline std::vector<double> row_means(const Lattice& s) {
    const Index nz = s.rows(), nx = s.cols();
    std::vector<double> m(static_cast<std::size_t>(nz));
    for (Index i = 0; i < nz; ++i) m[i] = row_sum(s.data() + i * nx, nx) / static_cast<double>(nx);
    return m;
}

}  // namespace grainca
