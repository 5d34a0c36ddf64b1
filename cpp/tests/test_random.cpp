#include <grainca/random.hpp>

#include <catch2/catch.hpp>

#include <set>

using namespace grainca;

TEST_CASE("a draw is a pure function of its key") {
    const Words a = philox(7, 123, Stream::mixing, 1, 5, 9);
    const Words b = philox(7, 123, Stream::mixing, 1, 5, 9);
    CHECK(a == b);
}

TEST_CASE("every part of the key changes the draw") {
    const Words base = philox(7, 123, Stream::mixing, 1, 5, 9);
    CHECK(philox(8, 123, Stream::mixing, 1, 5, 9) != base);
    CHECK(philox(7 + (std::uint64_t(1) << 32), 123, Stream::mixing, 1, 5, 9) != base);
    CHECK(philox(7, 124, Stream::mixing, 1, 5, 9) != base);
    CHECK(philox(7, 123 + (std::uint64_t(1) << 32), Stream::mixing, 1, 5, 9) != base);
    CHECK(philox(7, 123, Stream::segregation, 1, 5, 9) != base);
    CHECK(philox(7, 123, Stream::mixing, 0, 5, 9) != base);
    CHECK(philox(7, 123, Stream::mixing, 1, 6, 9) != base);
    CHECK(philox(7, 123, Stream::mixing, 1, 5, 10) != base);
}

TEST_CASE("uniforms lie strictly inside (0, 1)") {
    CHECK(u01(0) > 0.0);
    CHECK(u01(0xFFFFFFFFu) < 1.0);
    CHECK(u01_53(0, 0) > 0.0);
    CHECK(u01_53(0xFFFFFFFFu, 0xFFFFFFFFu) < 1.0);
}

TEST_CASE("below(n) covers 0..n-1 and nothing else") {
    std::set<std::uint64_t> seen;
    for (std::uint64_t k = 0; k < 2000; ++k) {
        const Words w = philox(1, 0, Stream::shuffle, 0, 0, k);
        const auto r = below(5, w[0], w[1]);
        REQUIRE(r < 5);
        seen.insert(r);
    }
    CHECK(seen.size() == 5);
    CHECK(below(5, 0xFFFFFFFFu, 0xFFFFFFFFu) == 4);
    CHECK(below(5, 0, 0) == 0);
}

TEST_CASE("the lane-parallel Philox is bit-identical to Random123's") {
    for (std::uint64_t seed : {std::uint64_t(0), std::uint64_t(1), std::uint64_t(0xDEADBEEF12345678ull)}) {
        std::uint32_t out[4][16];
        const std::uint64_t step = 0x123456789ull;
        philox_lanes<16>(seed, 1000, 7, static_cast<std::uint32_t>(step), counter3(step, Stream::mixing, 1), out);
        for (int l = 0; l < 16; ++l) {
            const Words w = philox(seed, step, Stream::mixing, 1, 7, 1000 + l);
            for (int k = 0; k < 4; ++k) REQUIRE(out[k][l] == w[k]);
        }
        std::uint32_t cw[64];
        chunk_words(seed, step, Stream::segregation, 0, 3, 128, cw);
        for (int j = 0; j < 64; ++j) REQUIRE(cw[j] == cell_word(seed, step, Stream::segregation, 0, 3, 128 + j));
        for (int j = 0; j < 64; ++j) REQUIRE(cw[j] == philox(seed, step, Stream::segregation, 0, 3, 32 + j % 16)[j / 16]);
    }
}

TEST_CASE("an integer threshold decides exactly as u01(w) < p") {
    for (double p : {0.0, 1e-12, 0x1p-33, 0x1p-32, 1.5 * 0x1p-32, 0.1, 1.0 / 3.0, 0.5, 1.0 - 0x1p-33, 1.0}) {
        const std::uint64_t t = word_threshold(p);
        for (std::uint64_t w : {t == 0 ? 0 : t - 1, t, t + 1, std::uint64_t(0), std::uint64_t(0xFFFFFFFFu)}) {
            if (w > 0xFFFFFFFFu) continue;
            INFO("p = " << p << ", w = " << w);
            CHECK((w < t) == (u01(static_cast<std::uint32_t>(w)) < p));
        }
    }
}

TEST_CASE("every SIMD width of Philox gives Random123's bits") {
#ifdef GRAINCA_X86_SIMD
    const std::uint64_t seed = 0xDEADBEEF12345678ull, step = 0x123456789ull;
    const std::uint32_t c3 = counter3(step, Stream::segregation, 1);
    std::uint32_t o8[4][8];
    simd::philox8_sse2(seed, 40, 9, static_cast<std::uint32_t>(step), c3, o8);
    for (int l = 0; l < 8; ++l)
        for (int k = 0; k < 4; ++k) REQUIRE(o8[k][l] == philox(seed, step, Stream::segregation, 1, 9, 40 + l)[k]);
    if (__builtin_cpu_supports("avx2")) {
        simd::philox8_avx2(seed, 48, 9, static_cast<std::uint32_t>(step), c3, o8);
        for (int l = 0; l < 8; ++l)
            for (int k = 0; k < 4; ++k) REQUIRE(o8[k][l] == philox(seed, step, Stream::segregation, 1, 9, 48 + l)[k]);
        // the two interleaved sets of eight, the second one's first counter word wrapping
        std::uint32_t o16[4][16];
        simd::philox16_avx2(seed, 0xFFFFFFF4u, 9, static_cast<std::uint32_t>(step), c3, &o16[0][0], 16);
        for (int l = 0; l < 16; ++l)
            for (int k = 0; k < 4; ++k)
                REQUIRE(o16[k][l] == philox(seed, step, Stream::segregation, 1, 9, (0xFFFFFFF4u + l) & 0xFFFFFFFFu)[k]);
    } else {
        WARN("this CPU has no AVX2: its Philox path is not checked here");
    }
    if (__builtin_cpu_supports("avx512f")) {
        std::uint32_t o16[4][16];
        simd::philox16_avx512(seed, 0xFFFFFFF8u, 9, static_cast<std::uint32_t>(step), c3, &o16[0][0], 16);
        for (int l = 0; l < 16; ++l)  // the first counter word wraps inside this block
            for (int k = 0; k < 4; ++k)
                REQUIRE(o16[k][l] == philox(seed, step, Stream::segregation, 1, 9, (0xFFFFFFF8u + l) & 0xFFFFFFFFu)[k]);
    } else {
        WARN("this CPU has no AVX-512: its Philox path is not checked here");
    }
#else
    WARN("not x86-64: only the scalar Random123 path exists");
#endif
}
