// Comminution (paper, closed systems).
//   sbar[i,j] = mean(s[i,j-n..j-1], s[i,j+1..j+n])            (periodic in j)
//   eligible  : |s[i,j] - sbar[i,j]| <= beta s[i,j]            (state at the start of the step)
//   an eligible cell breaks with probability p_i = P(k_b |gdot_i| dt)   (breakage_probability below)
//   and then s[i,j] <- U s[i,j],  U ~ Uniform(0, 1), never 0.
// Eligibility is judged for the whole lattice before any cell breaks (a synchronous
// update), so the result cannot depend on the order cells are visited.
// Draws (all from counter-based streams, so the same for any thread count):
// - open system, p_i >= sparse_below (dense): eligible cell j breaks when its word of
//   the `comminution_break` stream is below word_threshold(p_i); U comes from the
//   `comminution_fragment` draw keyed by the cell;
// - open system, p_i < sparse_below: candidate breaks are the events of for_each_event
//   over the row's N_x cells (`comminution_events`); a candidate on an eligible cell
//   breaks (thinning: each eligible cell then breaks with probability p_i exactly);
//   when every row draws so, eligibility is judged at the candidates alone, on the row
//   before any of its breaks, instead of marking the lattice (the same bits);
// - closed system (comminution alone): the events of for_each_event over the row's
//   eligible cells in increasing j (`comminution_events`).
//   The rule keeps the eligibility of every cell and a count per block of 64 cells: a
//   break can change the eligibility only of cells within n of it, so a step costs
//   its events and a walk over the block counts rather than the whole lattice.
// In both event forms U comes from words 2-3 of the event's draw.
// What the rule remembers (the eligibility, the closed system's counts) is tied to the
// lattice version it describes (rule.hpp), so a shuffle or a restore needs no call.
#pragma once

#include "band.hpp"
#include "lattice.hpp"
#include "parallel.hpp"
#include "random.hpp"
#include "rule.hpp"

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <limits>
#include <utility>
#include <vector>

namespace grainca {

struct ComminutionParams {
    double k_b = 1.0;
    double beta = 0.2;
    Index neighbourhood = 1;
};

// The survival of an eligible cell decays at rate b = k_b |gdot|: calibrated
// p = 1 - exp(-b dt), literal p = b dt.
inline double breakage_probability(double b_dt, Conversion c) {
    return c == Conversion::calibrated ? -std::expm1(-b_dt) : b_dt;
}

class Comminution : public Rule {
  public:
    static constexpr const char* table = "comminution";
    static constexpr int order = 10;
    using Params = ComminutionParams;
    static Params parse(detail::Reader& r, const Scene& sc) {
        Params c;
        c.k_b = r.number_at_least("k_b", 1.0, 0.0, false);
        c.beta = r.number_at_least("beta", 0.2, 0.0, false);
        c.neighbourhood = r.integer("neighbourhood", 1, 1, 1 << 20);
        if (sc.lattice.nx < 2 * c.neighbourhood + 1)
            throw SceneError("comminution.neighbourhood = " + std::to_string(c.neighbourhood) +
                             " needs lattice.nx >= " + std::to_string(2 * c.neighbourhood + 1) + " (got " +
                             std::to_string(sc.lattice.nx) + ")");
        return c;
    }
    static TomlTable print(const Params& p) {
        return TomlTable{{"k_b", p.k_b}, {"beta", p.beta}, {"neighbourhood", p.neighbourhood}};
    }
    static bool on(const Params& p, const Scene&) { return p.k_b > 0; }
    static void check(const Params& p, const Scene& sc) {
        if (sc.conversion != Conversion::literal || !on(p, sc)) return;
        double gmax = 0;
        for (double x : shear_rate(sc)) gmax = std::max(gmax, std::abs(x));
        check_literal("comminution", "k_b*|gdot|*dt", p.k_b * gmax * sc.time.dt, sc.time.dt);
    }
    static std::vector<StreamSpec> streams() {
        return {{"comminution_break", Stream::comminution_break},
                {"comminution_fragment", Stream::comminution_fragment},
                {"comminution_events", Stream::comminution_events}};
    }
    static std::vector<CounterSpec> counters() { return {{"crushes", "breakage events so far", "crushes"}}; }
    // Alone, the rule reaches a state in which no cell can break.
    static constexpr bool can_stop = true;

    // closed: comminution alone (nothing else changes the lattice between its steps).
    Comminution(const ComminutionParams& p, const std::vector<double>& gdot, double dt, Conversion conv, bool closed,
                const Band& band)
        : beta_(p.beta), n_(p.neighbourhood), closed_(closed), band_(band) {
        for (double g : gdot) {
            const double prob = breakage_probability(p.k_b * std::abs(g) * dt, conv);
            p_row_.push_back(prob);
            threshold_.push_back(word_threshold(prob));
            sparse_.push_back(!closed && prob < sparse_below);
        }
    }
    Comminution(const Params& p, const RuleSetup& s)
        : Comminution(p, s.gdot, s.scene.time.dt, s.scene.conversion, s.alone, s.band) {}

    // Cells of the owned rows that can break now (lattice at `version`): eligible, in
    // a row whose breakage probability is not zero.
    std::uint64_t active(const Lattice& s, int threads, std::uint64_t version) override {
        const Band& b = band_;
        if (closed_) {
            if (counts_at_ != version) count_eligible(s, threads, version);
            std::uint64_t n = 0;
            for (Index g = b.first; g < b.end; ++g) n += p_row_[g] > 0 ? row_count_[g - b.offset] : 0;
            return n;
        }
        mark_all(s, threads, version);
        std::uint64_t n = 0;
        const Index nx = s.cols();
#pragma omp parallel for schedule(static) reduction(+ : n) num_threads(threads)
        for (Index g = b.first; g < b.end; ++g) {
            if (!(p_row_[g] > 0)) continue;
            const Index i = g - b.offset;
            const std::uint8_t* e = eligible_.data() + i * nx;
            std::uint64_t k = 0;
            for (Index j = 0; j < nx; ++j) k += e[j];
            n += k;
        }
        return n;
    }

    void apply(StepContext& c, std::uint64_t* counts) override {
        counts[0] += closed_ ? apply_closed(c.s, c.seed, c.step, c.threads, c.version)
                             : apply_open(c.s, c.seed, c.step, c.threads, c.version);
    }

    bool is_eligible(const double* row, Index nx, Index j) const {
        // nx >= 2n + 1 (checked with the scene), so one wrap at most each way.
        double sum = 0;
        for (Index k = n_; k >= 1; --k) sum += row[j - k < 0 ? j - k + nx : j - k];
        for (Index k = 1; k <= n_; ++k) sum += row[j + k >= nx ? j + k - nx : j + k];
        const double sbar = sum / static_cast<double>(2 * n_);
        return std::abs(row[j] - sbar) <= beta_ * row[j];
    }

  private:
    static constexpr int L = 16;  // Philox lanes per chunk: 64 cells

    static double fragment(double x, std::uint32_t hi, std::uint32_t lo) {
        // A size that underflowed would be zero; the smallest normal double stands in.
        return std::max(u01_53(hi, lo) * x, std::numeric_limits<double>::min());
    }

    // Row i is the global row.
    std::uint64_t dense_chunk(double* row, const std::uint8_t* e, Index i, Index j0, Index n,
                              std::uint64_t seed, std::uint64_t step) const {
        std::uint8_t any = 0;
        for (Index j = 0; j < n; ++j) any |= e[j0 + j];
        if (!any) return 0;
        std::uint32_t w[64];
        chunk_words(seed, step, Stream::comminution_break, 0, static_cast<std::uint64_t>(i),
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
    GRAINCA_KERNEL static void mark_interior(const double* __restrict row, Index nx, std::uint8_t* __restrict e, double b) {
        for (Index j = 1; j + 1 < nx; ++j) {
            const double sbar = (row[j - 1] + row[j + 1]) / 2.0;
            const double d = row[j] - sbar;
            e[j] = (d < 0.0 ? -d : d) <= b * row[j];
        }
    }

    void mark_row(const double* row, Index nx, std::uint8_t* e) const {
        if (n_ == 1 && nx >= 3) {
            mark_interior(row, nx, e, beta_);
            e[0] = is_eligible(row, nx, 0);
            e[nx - 1] = is_eligible(row, nx, nx - 1);
            return;
        }
        for (Index j = 0; j < nx; ++j) e[j] = is_eligible(row, nx, j);
    }

    // Eligibility of the owned rows (halo rows are never broken here).
    void mark_all(const Lattice& s, int threads, std::uint64_t version) {
        const Band& b = band_;
        const Index nz = s.rows(), nx = s.cols(), i0 = b.first - b.offset, i1 = b.end - b.offset;
        eligible_.resize(static_cast<std::size_t>(nz * nx));
        if (i1 - i0 >= 2 * threads) {
#pragma omp parallel for schedule(static) num_threads(threads)
            for (Index i = i0; i < i1; ++i) mark_row(s.data() + i * nx, nx, eligible_.data() + i * nx);
        } else {
            // Few long rows (closed comminution at N_z = 1): split each row instead.
            for (Index i = i0; i < i1; ++i) {
                const double* row = s.data() + i * nx;
                std::uint8_t* e = eligible_.data() + i * nx;
                const Index chunk = 1 << 14, nchunks = (nx + chunk - 1) / chunk;
#pragma omp parallel for schedule(static) num_threads(threads)
                for (Index c = 0; c < nchunks; ++c) {
                    const Index j0 = c * chunk, j1 = std::min(nx, (c + 1) * chunk);
                    if (n_ == 1 && j0 > 0 && j1 < nx) {
                        // the interior kernel on cells j0..j1-1 (it skips its first and last)
                        mark_interior(row + j0 - 1, j1 - j0 + 2, e + j0 - 1, beta_);
                    } else {
                        for (Index j = j0; j < j1; ++j) e[j] = is_eligible(row, nx, j);
                    }
                }
            }
        }
        marked_at_ = version;
    }

    // -- closed systems: counts of eligible cells per block of 64 --------------
    void count_eligible(const Lattice& s, int threads, std::uint64_t version) {
        mark_all(s, threads, version);
        const Band& b = band_;
        const Index nz = s.rows(), nx = s.cols(), nb = (nx + 63) / 64;
        block_count_.assign(static_cast<std::size_t>(nz * nb), 0);
        row_count_.assign(static_cast<std::size_t>(nz), 0);
        for (Index i = b.first - b.offset; i < b.end - b.offset; ++i) {
            const std::uint8_t* e = eligible_.data() + i * nx;
            std::uint32_t* cnt = block_count_.data() + i * nb;
            std::uint64_t total = 0;
            for (Index j = 0; j < nx; ++j) cnt[j / 64] += e[j];
            for (Index b = 0; b < nb; ++b) total += cnt[b];
            row_count_[i] = total;
        }
        counts_at_ = version;
    }

    // The r-th (from 0) eligible cell of the block starting at j0: eight bytes at a
    // time (the bytes are 0 or 1, so their sum is a multiply away), then byte by byte.
    static Index nth_eligible(const std::uint8_t* e, Index j0, Index nx, std::uint64_t r) {
        Index j = j0;
        for (; j + 8 <= nx; j += 8) {
            std::uint64_t x;
            std::memcpy(&x, e + j, 8);
            const std::uint64_t ones = (x * 0x0101010101010101ull) >> 56;
            if (r < ones) break;
            r -= ones;
        }
        for (;; ++j)
            if (e[j] && r-- == 0) return j;
    }

    // One step of an open system: breaks on the eligibility of the start-of-step state.
    std::uint64_t apply_open(Lattice& s, std::uint64_t seed, std::uint64_t step, int threads, std::uint64_t version) {
        const Band& b = band_;
        const Index nz = s.rows(), nx = s.cols();
        // When every row draws events, eligibility is judged at the candidates alone (below).
        bool dense_rows = false;
        for (Index g = b.first; g < b.end; ++g) dense_rows |= p_row_[g] > 0 && !sparse_[g];
        if (dense_rows && (eligible_.size() != static_cast<std::size_t>(nz * nx) || marked_at_ != version))
            mark_all(s, threads, version);
        std::uint64_t breaks = 0;
#pragma omp parallel for schedule(dynamic, 1) reduction(+ : breaks) num_threads(threads)
        for (Index i = b.first - b.offset; i < b.end - b.offset; ++i) {
            const Index g = i + b.offset;
            if (!(p_row_[g] > 0)) continue;
            double* row = s.data() + i * nx;
            if (sparse_[g] && !dense_rows) {
                // The same candidates and the same eligibility as marking the row first: every
                // candidate is judged on the row at the start of the step, before any breaks.
                thread_local std::vector<std::pair<Index, Words>> found;
                found.clear();
                for_each_event(p_row_[g], nx, seed, step, Stream::comminution_events, 0, static_cast<std::uint64_t>(g),
                               [&](std::int64_t j, const Words& w) {
                                   if (is_eligible(row, nx, j)) found.emplace_back(j, w);
                               });
                for (const auto& [j, w] : found) row[j] = fragment(row[j], w[2], w[3]);
                breaks += found.size();
                continue;
            }
            const std::uint8_t* e = eligible_.data() + i * nx;
            if (sparse_[g]) {
                for_each_event(p_row_[g], nx, seed, step, Stream::comminution_events, 0, static_cast<std::uint64_t>(g),
                               [&](std::int64_t j, const Words& w) {
                                   if (!e[j]) return;
                                   row[j] = fragment(row[j], w[2], w[3]);
                                   ++breaks;
                               });
                continue;
            }
            for (Index j0 = 0; j0 < nx; j0 += 4 * L) breaks += dense_chunk(row, e, g, j0, std::min<Index>(4 * L, nx - j0), seed, step);
        }
        return breaks;
    }

    // One step of a closed system; the counts it keeps then describe the lattice it
    // leaves (version + 1).
    std::uint64_t apply_closed(Lattice& s, std::uint64_t seed, std::uint64_t step, int threads, std::uint64_t version) {
        const Band& b = band_;
        const Index nx = s.cols(), nb = (nx + 63) / 64, i0 = b.first - b.offset, i1 = b.end - b.offset;
        if (counts_at_ != version) count_eligible(s, threads, version);
        std::uint64_t breaks = 0;
#pragma omp parallel for schedule(dynamic, 1) reduction(+ : breaks) num_threads(threads) if (i1 - i0 > 1)
        for (Index i = i0; i < i1; ++i) {
            const Index g = i + b.offset;
            if (row_count_[i] == 0 || !(p_row_[g] > 0)) continue;
            double* row = s.data() + i * nx;
            std::uint8_t* e = eligible_.data() + i * nx;
            std::uint32_t* cnt = block_count_.data() + i * nb;
            // The breaks are the events of the row's eligible cells taken in increasing j:
            // each breaks with probability p_i, decided on the start-of-step state. The
            // k-th eligible cell is found from the block counts with a cursor that only
            // moves forward, as the events come in increasing k.
            std::vector<Index> broken;
            Index b = 0;
            std::uint64_t before = 0;  // eligible cells in blocks < b
            for_each_event(p_row_[g], static_cast<std::int64_t>(row_count_[i]), seed, step, Stream::comminution_events, 0,
                           static_cast<std::uint64_t>(g), [&](std::int64_t k, const Words& w) {
                               while (before + cnt[b] <= static_cast<std::uint64_t>(k)) before += cnt[b++];
                               const Index j = nth_eligible(e, 64 * b, nx, static_cast<std::uint64_t>(k) - before);
                               row[j] = fragment(row[j], w[2], w[3]);
                               broken.push_back(j);
                           });
            breaks += broken.size();
            // Re-judge the cells within n of a break; the rest keep their verdict.
            for (Index j : broken)
                for (Index d = -n_; d <= n_; ++d) {
                    const Index jj = j + d < 0 ? j + d + nx : (j + d >= nx ? j + d - nx : j + d);
                    const std::uint8_t now = is_eligible(row, nx, jj);
                    cnt[jj / 64] += static_cast<std::uint32_t>(now) - e[jj];
                    row_count_[i] += static_cast<std::uint64_t>(now) - e[jj];
                    e[jj] = now;
                }
        }
        counts_at_ = version + 1;
        return breaks;
    }

    double beta_;
    Index n_;
    bool closed_;
    std::vector<double> p_row_;
    std::vector<std::uint64_t> threshold_;
    std::vector<bool> sparse_;
    std::vector<std::uint8_t> eligible_;  // one byte per cell
    static constexpr std::uint64_t never = ~std::uint64_t(0);
    std::uint64_t marked_at_ = never;      // the lattice version eligible_ describes
    std::vector<std::uint32_t> block_count_;  // closed systems: eligible cells per block of 64
    std::vector<std::uint64_t> row_count_;    // closed systems: eligible cells per row
    std::uint64_t counts_at_ = never;     // the lattice version the counts describe
    Band band_;
};

}  // namespace grainca
