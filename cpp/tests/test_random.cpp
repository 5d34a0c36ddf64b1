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
