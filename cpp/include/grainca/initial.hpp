// Initial gradings.
//   powerlaw(alpha_i): each row holds the N_x sizes s = F^(1/(3 - alpha_i)), F = k / N_x
//     for k = 1..N_x (a cumulative grading F(s) = s^(3 - alpha_i) on (0, 1]), in random
//     order, independently per row (or sorted ascending in j).
//   bidisperse(small, large, phi): every column holds round(phi * N_z) small cells
//     and the rest large, in random order down the column.
//   layered: the same proportions, all small cells below all large ones.
// Random order is a Fisher-Yates shuffle driven by the `initial` stream.
#pragma once

#include "params.hpp"
#include "random.hpp"

#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

namespace grainca {

// Fisher-Yates over n elements at stride, the k-th draw keyed by (step, stream, i, k).
template <class T>
void shuffle_strided(T* a, Index n, Index stride, std::uint64_t seed, std::uint64_t step,
                     Stream stream, std::uint64_t line) {
    for (Index k = n - 1; k > 0; --k) {
        const Words w = philox(seed, step, stream, 0, line, static_cast<std::uint64_t>(k));
        const Index r = static_cast<Index>(below(static_cast<std::uint64_t>(k + 1), w[0], w[1]));
        std::swap(a[k * stride], a[r * stride]);
    }
}

inline Lattice initial_lattice(const Scene& sc) {
    const Index nz = sc.lattice.nz, nx = sc.lattice.nx;
    const std::uint64_t seed = sc.lattice.seed;
    const InitialParams& p = sc.initial;
    Lattice s(nz, nx);
    switch (p.kind) {
        case InitialKind::powerlaw: {
            // Every row holds the same sizes: compute them once, shuffle each row's copy.
            const double e = 1.0 / (3.0 - p.alpha);
            std::vector<double> sizes(static_cast<std::size_t>(nx));
#pragma omp parallel for schedule(static)
            for (Index j = 0; j < nx; ++j) sizes[j] = std::pow(static_cast<double>(j + 1) / nx, e);
#pragma omp parallel for schedule(dynamic)
            for (Index i = 0; i < nz; ++i) {
                double* row = s.data() + i * nx;
                std::copy(sizes.begin(), sizes.end(), row);
                if (p.order == Order::random) shuffle_strided(row, nx, 1, seed, 0, Stream::initial, i);
            }
            break;
        }
        case InitialKind::bidisperse:
        case InitialKind::layered: {
            const Index n_small = static_cast<Index>(std::llround(p.fraction_small * nz));
            for (Index i = 0; i < nz; ++i) s.row(i).setConstant(i < n_small ? p.small : p.large);
            if (p.kind == InitialKind::bidisperse) {
#pragma omp parallel for schedule(static)
                for (Index j = 0; j < nx; ++j) shuffle_strided(s.data() + j, nz, nx, seed, 1, Stream::initial, j);
            }
            break;
        }
        case InitialKind::array:
            throw SceneError("initial.kind = \"array\" needs a lattice supplied with the scene");
    }
    return s;
}

inline void check_lattice(const Scene& sc, const Lattice& s) {
    if (s.rows() != sc.lattice.nz || s.cols() != sc.lattice.nx)
        throw SceneError("the initial lattice is " + std::to_string(s.rows()) + " x " + std::to_string(s.cols()) +
                         " but the scene asks for lattice.nz x lattice.nx = " + std::to_string(sc.lattice.nz) +
                         " x " + std::to_string(sc.lattice.nx));
    for (Index k = 0; k < s.size(); ++k) {
        const double x = s.data()[k];
        if (!(x > 0) || !std::isfinite(x))
            throw SceneError("the initial lattice must hold finite grainsizes > 0 (cell " + std::to_string(k / s.cols()) +
                             ", " + std::to_string(k % s.cols()) + " holds " + show_number(x) + ")");
    }
}

}  // namespace grainca
