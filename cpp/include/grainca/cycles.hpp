// Cycles of crushing: crush a closed system to its absorbing state (no cell can
// break), then relocate every grain's neighbours by a uniformly random permutation
// of each row along x, and crush again. The permutation after cycle c of row i is a
// Fisher-Yates shuffle whose k-th draw is keyed by (c, shuffle, i, k).
#pragma once

#include "initial.hpp"
#include "lattice.hpp"
#include "parallel.hpp"
#include "random.hpp"

namespace grainca {

inline void shuffle_rows(Lattice& s, std::uint64_t seed, std::uint64_t cycle, int threads) {
    const Index nz = s.rows(), nx = s.cols();
#pragma omp parallel for schedule(dynamic) num_threads(threads)
    for (Index i = 0; i < nz; ++i) shuffle_strided(s.data() + i * nx, nx, 1, seed, cycle, Stream::shuffle, i);
}

}  // namespace grainca
