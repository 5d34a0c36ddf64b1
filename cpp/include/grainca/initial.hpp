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
#include "toml_reader.hpp"

#include <algorithm>
#include <cmath>
#include <utility>
#include <vector>

namespace grainca {

// A grading's keys, read from `r` ([initial], or [flow.inflow] with `array` false: a
// grading grains are drawn from, so neither "array" nor an order). The one reading of
// a grading's table, so the two tables check the same keys with the same words.
inline InitialParams read_grading(detail::Reader& r, bool array) {
    using detail::show;
    InitialParams g;
    const TomlValue* k = r.has("kind") ? r.get("kind") : nullptr;
    if (!array && k && k->is_string() && k->as_string().str == "array")
        throw SceneError(r.key("kind") + " = \"array\" is not a grading grains can be drawn from; give \"powerlaw\", "
                         "\"bidisperse\" or \"layered\"");
    const std::string kind = array ? r.choice("kind", "powerlaw", {"powerlaw", "bidisperse", "layered", "array"})
                                   : r.choice("kind", "powerlaw", {"powerlaw", "bidisperse", "layered"});
    if (kind == "powerlaw") {
        g.kind = InitialKind::powerlaw;
        g.alpha = r.number("alpha", -2.0);
        if (!(g.alpha < 3.0)) throw SceneError(r.key("alpha") + " must be < 3 (got " + show(g.alpha) + ")");
        if (array) g.order = r.choice("order", "random", {"random", "sorted"}) == "sorted" ? Order::sorted : Order::random;
    } else if (kind == "bidisperse" || kind == "layered") {
        g.kind = kind == "layered" ? InitialKind::layered : InitialKind::bidisperse;
        g.small = r.number_at_least("small", 0.5, 0.0, true);
        g.large = r.number_at_least("large", 1.0, 0.0, true);
        g.fraction_small = r.number_at_least("fraction_small", 0.5, 0.0, false);
        if (g.fraction_small > 1.0)
            throw SceneError(r.key("fraction_small") + " must be <= 1 (got " + show(g.fraction_small) + ")");
        if (g.small > g.large)
            throw SceneError(r.key("small") + " must be <= " + r.key("large") + " (got small = " + show(g.small) +
                             ", large = " + show(g.large) + ")");
    } else {
        g.kind = InitialKind::array;
    }
    return g;
}

// A grading as its table (the canonical form): `order` only where it means something.
inline TomlTable grading_table(const InitialParams& g, bool array) {
    switch (g.kind) {
        case InitialKind::powerlaw:
            if (!array) return TomlTable{{"kind", "powerlaw"}, {"alpha", g.alpha}};
            return TomlTable{{"kind", "powerlaw"}, {"alpha", g.alpha}, {"order", g.order == Order::sorted ? "sorted" : "random"}};
        case InitialKind::bidisperse:
        case InitialKind::layered:
            return TomlTable{{"kind", g.kind == InitialKind::layered ? "layered" : "bidisperse"},
                             {"small", g.small}, {"large", g.large}, {"fraction_small", g.fraction_small}};
        case InitialKind::array: break;
    }
    return TomlTable{{"kind", "array"}};
}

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

// Rows [first, end) of the initial lattice: the same bits as those rows of the whole,
// so each MPI rank can make its own band (a bidisperse column is shuffled whole and
// the band's rows kept).
inline Lattice initial_rows(const Scene& sc, Index first, Index end) {
    const Index nz = sc.lattice.nz, nx = sc.lattice.nx, rows = end - first;
    const std::uint64_t seed = sc.lattice.seed;
    const InitialParams& p = sc.initial;
    Lattice s(rows, nx);
    switch (p.kind) {
        case InitialKind::powerlaw: {
            // Every row holds the same sizes: compute them once, shuffle each row's copy.
            const double e = 1.0 / (3.0 - p.alpha);
            std::vector<double> sizes(static_cast<std::size_t>(nx));
#pragma omp parallel for schedule(static)
            for (Index j = 0; j < nx; ++j) sizes[j] = std::pow(static_cast<double>(j + 1) / nx, e);
#pragma omp parallel for schedule(dynamic)
            for (Index r = 0; r < rows; ++r) {
                double* row = s.data() + r * nx;
                std::copy(sizes.begin(), sizes.end(), row);
                if (p.order == Order::random)
                    shuffle_strided(row, nx, 1, seed, 0, Stream::initial, static_cast<std::uint64_t>(first + r));
            }
            break;
        }
        case InitialKind::bidisperse:
        case InitialKind::layered: {
            const Index n_small = static_cast<Index>(std::llround(p.fraction_small * nz));
            if (p.kind == InitialKind::layered) {
                for (Index r = 0; r < rows; ++r) s.row(r).setConstant(first + r < n_small ? p.small : p.large);
                break;
            }
#pragma omp parallel
            {
                std::vector<double> column(static_cast<std::size_t>(nz));
#pragma omp for schedule(static)
                for (Index j = 0; j < nx; ++j) {
                    for (Index i = 0; i < nz; ++i) column[i] = i < n_small ? p.small : p.large;
                    shuffle_strided(column.data(), nz, 1, seed, 1, Stream::initial, static_cast<std::uint64_t>(j));
                    for (Index r = 0; r < rows; ++r) s(r, j) = column[first + r];
                }
            }
            break;
        }
        case InitialKind::array:
            throw SceneError("initial.kind = \"array\" needs a lattice supplied with the scene");
    }
    return s;
}

inline Lattice initial_lattice(const Scene& sc) { return initial_rows(sc, 0, sc.lattice.nz); }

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
