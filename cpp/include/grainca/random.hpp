// Counter-based random streams.
//
// Every draw is a pure function of (seed, step, stream, half-step, i, j):
//   key     = (seed mod 2^32, seed div 2^32)
//   counter = (j-block, i, step mod 2^32, (step div 2^32) | half << 20 | stream << 24)
// through Random123's Philox4x32-10. Nothing is carried from one draw to the next,
// so the lattice a seed produces does not depend on the number of threads, on the
// order in which rows are visited, or on a checkpoint taken in between.
//
// One Philox call gives four 32-bit words; cell j uses word j % 4 of block j / 4,
// so a row of N_x cells costs N_x / 4 calls.
#pragma once

#include <Random123/philox.h>

#include <array>
#include <cstdint>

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
};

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

// (x + 1/2) / 2^32: strictly inside (0, 1), so a fragment is never zero and
// `u < p` with p = 1 always succeeds.
inline double u01(std::uint32_t x) {
    return (static_cast<double>(x) + 0.5) * 0x1p-32;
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

// The four uniforms of one block of cells of one stream.
struct Block {
    std::array<double, 4> u;
    Block(std::uint64_t seed, std::uint64_t step, Stream stream, std::uint32_t half,
          std::uint64_t i, std::uint64_t jblock) {
        const Words w = philox(seed, step, stream, half, i, jblock);
        for (int k = 0; k < 4; ++k) u[k] = u01(w[k]);
    }
};

}  // namespace grainca
