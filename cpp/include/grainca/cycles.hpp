// Cycles of crushing: crush a closed system to its absorbing state (no cell can
// break), then relocate every grain's neighbours by a uniformly random permutation
// of each row along x, and crush again.
// The permutation of row i after cycle c, for a row of n cells:
//   n < 2 * bucket: a Fisher-Yates shuffle whose k-th draw is keyed by (c, shuffle, i, k);
//   otherwise, B = n / bucket buckets: every cell draws a bucket uniformly (its
//   chunk word of the `shuffle` stream, half-step 1, times B, top 32 bits; the bias
//   of that multiply-shift is below B / 2^32), the cells are laid out bucket after
//   bucket (stable), and each bucket is Fisher-Yates shuffled with 64-bit draws from
//   the chunk words of (c, shuffle, half-step 2, line i * B + b).
// Bucket labels i.i.d. uniform, a stable partition and a uniform shuffle of each
// bucket give a uniform permutation (given the bucket sizes, each bucket's members are
// a uniform subset). The buckets fit in cache and shuffle in parallel; the layout is
// computed over fixed segments of the row, so no bit depends on the thread count.
#pragma once

#include "band.hpp"
#include "initial.hpp"
#include "lattice.hpp"
#include "parallel.hpp"
#include "random.hpp"

#include <vector>

namespace grainca {

constexpr Index shuffle_bucket = Index(1) << 14;

inline void shuffle_row(double* a, Index n, std::uint64_t seed, std::uint64_t cycle, Index i, int threads,
                        Index bucket = shuffle_bucket) {
    if (n < 2 * bucket) {
        shuffle_strided(a, n, 1, seed, cycle, Stream::shuffle, static_cast<std::uint64_t>(i));
        return;
    }
    const Index nb = n / bucket;
    const Index nseg = 64, seg = (n + nseg - 1) / nseg;
    std::vector<std::uint32_t> label(static_cast<std::size_t>(n));
    std::vector<Index> count(static_cast<std::size_t>(nseg * nb), 0);
    // Labels chunk by chunk (64 cells a SIMD Philox call), then counts per segment.
    const Index nchunks = (n + 63) / 64;
#pragma omp parallel for schedule(static) num_threads(threads)
    for (Index c = 0; c < nchunks; ++c) {
        std::uint32_t w[64];
        chunk_words(seed, cycle, Stream::shuffle, 1, static_cast<std::uint64_t>(i), static_cast<std::uint64_t>(64 * c), w);
        for (Index j = 64 * c; j < std::min(n, 64 * c + 64); ++j)
            label[j] = static_cast<std::uint32_t>((static_cast<std::uint64_t>(w[j - 64 * c]) * static_cast<std::uint64_t>(nb)) >> 32);
    }
#pragma omp parallel for schedule(static) num_threads(threads)
    for (Index g = 0; g < nseg; ++g)
        for (Index j = g * seg; j < std::min(n, (g + 1) * seg); ++j) ++count[g * nb + label[j]];
    // Where each segment's cells of each bucket start: buckets in order, segments in order.
    std::vector<Index> start(static_cast<std::size_t>(nseg * nb)), bucket_start(static_cast<std::size_t>(nb + 1), 0);
    Index pos = 0;
    for (Index b = 0; b < nb; ++b) {
        bucket_start[b] = pos;
        for (Index g = 0; g < nseg; ++g) {
            start[g * nb + b] = pos;
            pos += count[g * nb + b];
        }
    }
    bucket_start[nb] = n;
    std::vector<double> out(static_cast<std::size_t>(n));
#pragma omp parallel for schedule(static) num_threads(threads)
    for (Index g = 0; g < nseg; ++g) {
        Index* next = start.data() + g * nb;
        for (Index j = g * seg; j < std::min(n, (g + 1) * seg); ++j) out[next[label[j]]++] = a[j];
    }
#pragma omp parallel for schedule(dynamic, 4) num_threads(threads)
    for (Index b = 0; b < nb; ++b) {
        double* x = out.data() + bucket_start[b];
        const Index m = bucket_start[b + 1] - bucket_start[b];
        // Draw k of the bucket's Fisher-Yates is words 2(k % 32), 2(k % 32) + 1 of the
        // chunk of counter k / 32: 32 draws of 64 bits per SIMD Philox call.
        std::uint32_t w[64];
        Index have = -1;
        for (Index k = m - 1; k > 0; --k) {
            if (k / 32 != have) {
                have = k / 32;
                chunk_words(seed, cycle, Stream::shuffle, 2, static_cast<std::uint64_t>(i * nb + b),
                            static_cast<std::uint64_t>(64 * have), w);
            }
            const Index q = k % 32;
            std::swap(x[k], x[below(static_cast<std::uint64_t>(k + 1), w[2 * q], w[2 * q + 1])]);
        }
    }
    std::copy(out.begin(), out.end(), a);
}

// The owned rows of the band (whole rows: a row's permutation is keyed by its global index).
inline void shuffle_rows(Lattice& s, std::uint64_t seed, std::uint64_t cycle, int threads, const Band& band) {
    const Index nx = s.cols(), i0 = band.first - band.offset, i1 = band.end - band.offset, off = band.offset;
    if (i1 - i0 >= threads && i1 - i0 > 1) {
#pragma omp parallel for schedule(dynamic) num_threads(threads)
        for (Index i = i0; i < i1; ++i) shuffle_row(s.data() + i * nx, nx, seed, cycle, i + off, 1);
    } else {
        for (Index i = i0; i < i1; ++i) shuffle_row(s.data() + i * nx, nx, seed, cycle, i + off, threads);
    }
}
inline void shuffle_rows(Lattice& s, std::uint64_t seed, std::uint64_t cycle, int threads) {
    shuffle_rows(s, seed, cycle, threads, Band::whole(s.rows()));
}

}  // namespace grainca
