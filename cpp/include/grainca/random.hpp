// Counter-based random streams.
//
// Every draw is a pure function of (seed, step, stream, half-step, i, j):
//   key     = (seed mod 2^32, seed div 2^32)
//   counter = (j-block, i, step mod 2^32, (step div 2^32) | half << 20 | stream << 24)
// through Random123's Philox4x32-10. Nothing is carried from one draw to the next,
// so the lattice a seed produces does not depend on the number of threads, on the
// order in which rows are visited, or on a checkpoint taken in between.
//
// One Philox call gives four 32-bit words, so a row of N_x cells costs N_x / 4 calls.
// Cells come in chunks of 64 (j0 = 64 q): cell j0 + 16 k + l uses word k of the
// draw with first counter word 16 q + l, the order in which sixteen SIMD lanes
// produce them (cell_word gives one cell's word).
// The 16-bit layout (scene rates.draw_bits = 16) halves that: cells come in chunks of 128
// (j0 = 128 q), cell j0 + 16 k + l takes the high half of word k of the draw with first
// counter word 16 q + l, cell j0 + 64 + 16 k + l its low half (chunk_halves). A decision monotone in the word that
// the leading half h alone cannot settle (it differs at h << 16 and h << 16 | 0xffff: a
// tie, probability at most 2^-16) reads the low 16 bits from the rule's ties stream
// (tie_low), so it is exactly the decision of the 32-bit word h << 16 | low.
#pragma once

#include "philox_simd.hpp"

#include <Random123/philox.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <iterator>
#include <string>
#include <vector>

namespace grainca {

// The one registry of stream ids. A new rule adds a line here; ids never change
// meaning, because files written by earlier versions must resume to the same bits.
enum class Stream : std::uint32_t {
    initial = 1,               // placement of the initial grading
    comminution_break = 2,     // does an eligible cell break this step?
    comminution_fragment = 3,  // the fraction U of the size that survives
    segregation = 4,           // does a pair swap?
    mixing = 5,                // does a pair swap?
    shuffle = 6,               // the permutation of a row between cycles of crushing
    comminution_events = 7,    // sparse form: gaps between candidate breaks in a row
    mixing_events = 8,         // sparse form: gaps between swaps in a pair of rows
    segregation_substep = 9,   // a step split into k > 1 segregation sub-steps (substep_key)
    segregation_events = 10,   // event form: candidate swaps of a pair of rows at a bound, thinned
    segregation_ties = 11,     // 16-bit layout: the low half of a pair's word, drawn only on a tie
    mixing_ties = 12,          // 16-bit layout: the low half of a pair's word, drawn only on a tie
    station = 13,              // [flow]: the seed of station c >= 1 (station_seed, flow/advection.hpp)
    advection = 14,            // [flow]: which columns of a station's row leave it this step
    inflow = 15,               // [flow]: the sizes of the grains fed to station 0
};

// The key of sub-step q of a step split into k > 1 segregation sub-steps: words 0-1 of
// the draw (seed; step q, segregation_substep, half 0, i 0, block 0). The sub-step's
// pair decisions are then the segregation_substep words of (that key; step, half, i, j),
// so every sub-step of every step has its own draws, whatever the threads or ranks,
// and an unsplit step (k = 1) keeps the segregation stream's draws of the run seed.
inline std::uint64_t substep_key(std::uint64_t seed, std::uint64_t q);

// Below this per-step probability a rule draws the gaps between its events
// (geometric, from the *_events streams) instead of one uniform per cell: an event
// costs about as much as 30 cell draws. The choice depends only on the scene.
constexpr double sparse_below = 1.0 / 32.0;

using Words = std::array<std::uint32_t, 4>;

inline Words philox(std::uint64_t seed, std::uint64_t step, Stream stream,
                    std::uint32_t half, std::uint64_t i, std::uint64_t jblock) {
    using G = r123::Philox4x32;
    const G::key_type key = {{static_cast<std::uint32_t>(seed),
                              static_cast<std::uint32_t>(seed >> 32)}};
    const G::ctr_type ctr = {{static_cast<std::uint32_t>(jblock),
                              static_cast<std::uint32_t>(i),
                              static_cast<std::uint32_t>(step),
                              static_cast<std::uint32_t>((step >> 32) & 0xFFFFFu) |
                                  ((half & 0xFu) << 20) |
                                  (static_cast<std::uint32_t>(stream) << 24)}};
    const G::ctr_type r = G()(ctr, key);
    return {r[0], r[1], r[2], r[3]};
}

inline std::uint64_t substep_key(std::uint64_t seed, std::uint64_t q) {
    const Words w = philox(seed, q, Stream::segregation_substep, 0, 0, 0);
    return static_cast<std::uint64_t>(w[0]) | (static_cast<std::uint64_t>(w[1]) << 32);
}

// Philox4x32-10 on L counters (L a multiple of 8) that differ only in their first
// word: out[w][l] is word w of the draw with counter (c0 + l, c1, c2, c3), the same
// bits as philox() (see philox_simd.hpp for why it is not a plain loop).
template <int L>
inline void philox_lanes(std::uint64_t seed, std::uint32_t c0, std::uint32_t c1, std::uint32_t c2,
                         std::uint32_t c3, std::uint32_t (&out)[4][L]) {
    static_assert(L % 8 == 0, "lanes come in eights");
#ifdef GRAINCA_X86_SIMD
    const simd::Width width = simd::width();
    if constexpr (L % 16 == 0) {
        if (width == simd::Width::avx512) {
            for (int g = 0; g < L; g += 16)
                simd::philox16_avx512(seed, c0 + static_cast<std::uint32_t>(g), c1, c2, c3, &out[0][g], L);
            return;
        }
        if (width == simd::Width::avx2) {
            for (int g = 0; g < L; g += 16)
                simd::philox16_avx2(seed, c0 + static_cast<std::uint32_t>(g), c1, c2, c3, &out[0][g], L);
            return;
        }
    }
    const bool avx2 = width >= simd::Width::avx2;
#endif
    for (int g = 0; g < L; g += 8) {
        std::uint32_t o[4][8];
        const std::uint32_t base = c0 + static_cast<std::uint32_t>(g);
#ifdef GRAINCA_X86_SIMD
        if (avx2) simd::philox8_avx2(seed, base, c1, c2, c3, o);
        else simd::philox8_sse2(seed, base, c1, c2, c3, o);
#else
        using G = r123::Philox4x32;
        const G::key_type key = {{static_cast<std::uint32_t>(seed), static_cast<std::uint32_t>(seed >> 32)}};
        for (int l = 0; l < 8; ++l) {
            const G::ctr_type r = G()(G::ctr_type{{base + static_cast<std::uint32_t>(l), c1, c2, c3}}, key);
            for (int k = 0; k < 4; ++k) o[k][l] = r[k];
        }
#endif
        for (int k = 0; k < 4; ++k)
            for (int l = 0; l < 8; ++l) out[k][g + l] = o[k][l];
    }
}

// Which Philox path this process runs ("avx512", "avx2", "sse2" or "scalar").
inline const char* simd_width_name() {
#ifdef GRAINCA_X86_SIMD
    return simd::width_name();
#else
    return "scalar";
#endif
}

// Every Philox path compiled, widest first.
inline std::vector<std::string> simd_width_names() {
#ifdef GRAINCA_X86_SIMD
    return {std::rbegin(simd::width_names), std::rend(simd::width_names)};
#else
    return {"scalar"};
#endif
}

// The last three counter words of a stream, shared by every block of one row.
inline std::uint32_t counter3(std::uint64_t step, Stream stream, std::uint32_t half) {
    return static_cast<std::uint32_t>((step >> 32) & 0xFFFFFu) | ((half & 0xFu) << 20) |
           (static_cast<std::uint32_t>(stream) << 24);
}

// The draws of counters jblock0 .. jblock0 + nblocks - 1 of one line, four words each
// (out[4b + k] = word k of block b): the SIMD generator for callers outside the rules
// (the benchmarks measure the RNG bound with it).
inline void philox_batch(std::uint64_t seed, std::uint64_t step, Stream stream, std::uint32_t half, std::uint64_t i,
                         std::uint64_t jblock0, std::size_t nblocks, std::uint32_t* out) {
    const std::uint32_t c3 = counter3(step, stream, half);
    std::size_t b = 0;
    for (; b + 16 <= nblocks; b += 16) {
        std::uint32_t o[4][16];
        philox_lanes<16>(seed, static_cast<std::uint32_t>(jblock0 + b), static_cast<std::uint32_t>(i),
                         static_cast<std::uint32_t>(step), c3, o);
        for (int l = 0; l < 16; ++l)
            for (int k = 0; k < 4; ++k) out[4 * (b + l) + k] = o[k][l];
    }
    for (; b < nblocks; ++b) {
        const Words w = philox(seed, step, stream, half, i, jblock0 + b);
        for (int k = 0; k < 4; ++k) out[4 * b + k] = w[k];
    }
}

// The words of the 64 cells j0 .. j0 + 63 (j0 a multiple of 64), in cell order.
inline void chunk_words(std::uint64_t seed, std::uint64_t step, Stream stream, std::uint32_t half,
                        std::uint64_t i, std::uint64_t j0, std::uint32_t (&w)[64]) {
    std::uint32_t (&out)[4][16] = *reinterpret_cast<std::uint32_t (*)[4][16]>(&w);
    philox_lanes<16>(seed, static_cast<std::uint32_t>(j0 / 4), static_cast<std::uint32_t>(i),
                     static_cast<std::uint32_t>(step), counter3(step, stream, half), out);
}

// 16-bit layout: the leading halves h of the 128 cells j0 .. j0 + 127 (j0 a multiple of
// 128), in cell order, each as the top of a word (h << 16): the 64 words of one sixteen-lane
// Philox call, half the draws of chunk_words per cell.
inline void chunk_halves(std::uint64_t seed, std::uint64_t step, Stream stream, std::uint32_t half,
                         std::uint64_t i, std::uint64_t j0, std::uint32_t (&h)[128]) {
    std::uint32_t out[4][16];
    philox_lanes<16>(seed, static_cast<std::uint32_t>(j0 / 8), static_cast<std::uint32_t>(i),
                     static_cast<std::uint32_t>(step), counter3(step, stream, half), out);
    const std::uint32_t* w = &out[0][0];
    for (int m = 0; m < 64; ++m) {
        h[m] = w[m] & 0xffff0000u;
        h[64 + m] = w[m] << 16;
    }
}

// The leading half of one cell (as the top of a word), the same as chunk_halves gives it.
inline std::uint32_t cell_half(std::uint64_t seed, std::uint64_t step, Stream stream, std::uint32_t half,
                               std::uint64_t i, std::uint64_t j) {
    const std::uint64_t m = j % 128;
    const std::uint32_t w = philox(seed, step, stream, half, i, 16 * (j / 128) + m % 16)[(m % 64) / 16];
    return m < 64 ? w & 0xffff0000u : w << 16;
}

// The low 16 bits of cell j's word on a tie: the low half of word j % 4 of the ties
// stream's draw with first counter word j / 4 (one draw per column, drawn only on a tie).
inline std::uint32_t tie_low(std::uint64_t seed, std::uint64_t step, Stream stream, std::uint32_t half,
                             std::uint64_t i, std::uint64_t j) {
    return philox(seed, step, stream, half, i, j / 4)[j % 4] & 0xffffu;
}

// The word of one cell, the same as chunk_words gives it.
inline std::uint32_t cell_word(std::uint64_t seed, std::uint64_t step, Stream stream, std::uint32_t half,
                               std::uint64_t i, std::uint64_t j) {
    return philox(seed, step, stream, half, i, 16 * (j / 64) + j % 16)[(j % 64) / 16];
}

// The largest word count T with u01(w) < p exactly when w < T, so a decision can be
// an integer comparison and still agree bit for bit with `u01(w) < p`.
inline std::uint64_t word_threshold(double p) {
    if (!(p > 0)) return 0;
    const double x = p * 0x1p32 - 0.5;  // exact: p <= 1 needs at most 33 bits here
    if (x >= 0x1p32) return std::uint64_t(1) << 32;
    return static_cast<std::uint64_t>(std::ceil(x));
}

// (x + 1/2) / 2^32: strictly inside (0, 1), so a fragment is never zero and
// `u < p` with p = 1 always succeeds.
inline double u01(std::uint32_t x) {
    return (static_cast<double>(x) + 0.5) * 0x1p-32;
}

// The same value as u01(x), through a signed conversion, which SSE2 can vectorise.
inline double u01_signed(std::uint32_t x) {
    return (static_cast<double>(static_cast<std::int32_t>(x ^ 0x80000000u)) + 2147483648.5) * 0x1p-32;
}

// Fine uniform from two words: the centres of 2^52 equal bins, strictly inside
// (0, 1) (with 53 bits the top centre would round to 1). Used where resolution
// matters more than speed: fragment sizes, drawn only for the cells that break.
inline double u01_53(std::uint32_t hi, std::uint32_t lo) {
    const std::uint64_t bits = ((static_cast<std::uint64_t>(hi) << 32) | lo) >> 12;
    return (static_cast<double>(bits) + 0.5) * 0x1p-52;
}

// Uniform integer in [0, n) from 64 random bits (multiply-shift, bias < n / 2^64).
inline std::uint64_t below(std::uint64_t n, std::uint32_t hi, std::uint32_t lo) {
    const std::uint64_t bits = (static_cast<std::uint64_t>(hi) << 32) | lo;
    return static_cast<std::uint64_t>((static_cast<unsigned __int128>(bits) * n) >> 64);
}

// Walks the events of a Bernoulli(p) process over positions 0..n-1 by geometric gaps:
// the k-th gap is floor(ln u_k / ln(1 - p)), u_k from words 0-1 of the draw keyed by
// (step, stream, half, line, k). Calls visit(position, words) for each event, in
// increasing position; words 2-3 of the same draw are the event's own to use.
template <class Visit>
inline std::uint64_t for_each_event(double p, std::int64_t n, std::uint64_t seed, std::uint64_t step,
                                    Stream stream, std::uint32_t half, std::uint64_t line, Visit&& visit) {
    const double log_q = std::log1p(-p);
    const std::uint32_t c3 = counter3(step, stream, half);
    std::int64_t pos = -1;
    // Sixteen events' draws at a time: draw k has counter (k, line, step, ...) whatever
    // the batch, so the bits are those of philox(seed, step, stream, half, line, k).
    for (std::uint64_t k0 = 0;; k0 += 16) {
        std::uint32_t out[4][16];
        philox_lanes<16>(seed, static_cast<std::uint32_t>(k0), static_cast<std::uint32_t>(line),
                         static_cast<std::uint32_t>(step), c3, out);
        for (int l = 0; l < 16; ++l) {
            const double gap = std::floor(std::log(u01_53(out[0][l], out[1][l])) / log_q);
            if (!(gap < static_cast<double>(n - pos - 1))) return k0 + static_cast<std::uint64_t>(l);
            pos += 1 + static_cast<std::int64_t>(gap);
            visit(pos, Words{out[0][l], out[1][l], out[2][l], out[3][l]});
        }
    }
}

}  // namespace grainca
