// The grading of the output file: log-spaced size bins and the cells of each row per bin.
#pragma once

#include "../flow/channel.hpp"
#include "../parallel.hpp"
#include "../simulation.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

namespace grainca::io {

// Log-spaced grading bins: `bins_per_decade` upper edges per decade over `decades`
// decades below the top edge, a power of ten at or above the largest initial size
// (sizes never grow). Bin 0 is (0, edge_0], bin k is (edge_{k-1}, edge_k].
constexpr int bins_per_decade = 8;
constexpr int decades = 12;

inline std::vector<double> grading_edges(double max_size) {
    const double top = std::ceil(std::log10(max_size));
    std::vector<double> e(bins_per_decade * decades + 1);
    for (std::size_t k = 0; k < e.size(); ++k)
        e[k] = std::pow(10.0, top - decades + static_cast<double>(k) / bins_per_decade);
    e.back() = std::max(e.back(), max_size);
    return e;
}

// Cells of each row per bin: out[i * nbins + k]. The bin of s is the first upper
// edge >= s (numpy: searchsorted(edges, s, side="left")); sizes above the top
// edge cannot occur and would be counted in the last bin.
// Rows in parallel: each row's counts are its own, so the thread count changes no bit.
inline void grading_rows(const double* s, Index nz, Index nx, const std::vector<double>& edges, std::int64_t* out,
                         int threads = 1) {
    const std::size_t nb = edges.size();
    threads = threads_for(static_cast<double>(nz) * static_cast<double>(nx), threads);
#pragma omp parallel for schedule(static) num_threads(threads)
    for (Index i = 0; i < nz; ++i) {
        std::int64_t* h = out + static_cast<std::size_t>(i) * nb;
        std::fill(h, h + nb, 0);
        const double* row = s + i * nx;
        for (Index j = 0; j < nx; ++j) ++h[size_bin(edges, row[j])];
    }
}
inline void grading(const Lattice& s, const std::vector<double>& edges, std::int64_t* out, int threads = 1) {
    grading_rows(s.data(), s.rows(), s.cols(), edges, out, threads);
}
// The grading of every row of a simulation (mpi::Distributed has its own: ADL finds it).
inline void grading_of(const Simulation& sim, const std::vector<double>& edges, std::int64_t* out) {
    grading(sim.lattice(), edges, out, sim.threads());
}
// A channel's: station after station, nz rows each.
inline void grading_of(const Channel& ch, const std::vector<double>& edges, std::int64_t* out) {
    const std::size_t per = static_cast<std::size_t>(ch.scene().lattice.nz) * edges.size();
    for (Index c = 0; c < ch.stations(); ++c)
        grading(ch.station(c).lattice(), edges, out + static_cast<std::size_t>(c) * per, ch.threads());
}

}  // namespace grainca::io
