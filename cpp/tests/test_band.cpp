// Bands (band.hpp): how a lattice is split over P processes. Exact: every row owned
// once, every pair of a half-step decided by a holder of both its rows and counted once.
#include <grainca/band.hpp>
#include <grainca/rules.hpp>
#include <grainca/scene.hpp>

#include <catch2/catch.hpp>

#include <map>

using namespace grainca;

TEST_CASE("bands own every row once and count every pair once", "[band]") {
    for (Index halo = 1; halo <= 2; ++halo)
        for (Index nz = 1; nz <= 13; ++nz)
            for (int size = 1; size <= 4; ++size) {
                if (nz / size < halo) continue;  // check_split refuses these
                std::vector<int> owner(static_cast<std::size_t>(nz), 0);
                for (std::uint32_t h = 0; h < 2; ++h) {
                    std::map<Index, int> counted;
                    for (int r = 0; r < size; ++r) {
                        const Band b = band_of_rank(nz, halo, r, size);
                        REQUIRE(b.offset >= 0);
                        REQUIRE(b.offset + b.rows <= nz);
                        REQUIRE(b.first - b.offset == std::min<Index>(halo, b.first));
                        REQUIRE(b.offset + b.rows - b.end == std::min<Index>(halo, nz - b.end));
                        if (h == 0)
                            for (Index i = b.first; i < b.end; ++i) ++owner[static_cast<std::size_t>(i)];
                        const Band::Pairs p = b.pairs(h);
                        for (Index k = 0; k < p.count; ++k) {
                            const Index lo = p.lo0 + 2 * k;
                            REQUIRE(lo % 2 == static_cast<Index>(h));
                            // both rows held, and (for z-neighbour means) the rows beside them
                            REQUIRE(lo - std::min<Index>(halo - 1, lo) >= b.offset);
                            REQUIRE(lo + 1 + std::min<Index>(halo - 1, nz - 2 - lo) < b.offset + b.rows);
                            // it touches an owned row
                            REQUIRE((b.first <= lo + 1 && lo < b.end));
                            if (b.counts(lo)) ++counted[lo];
                        }
                    }
                    for (Index lo = h; lo + 1 < nz; lo += 2) REQUIRE(counted[lo] == 1);
                    REQUIRE(counted.size() == static_cast<std::size_t>(nz > static_cast<Index>(h) ? (nz - h) / 2 : 0));
                }
                for (int c : owner) REQUIRE(c == 1);
            }
}

TEST_CASE("a whole band is the serial lattice", "[band]") {
    for (Index nz = 1; nz <= 9; ++nz) {
        const Band b = Band::whole(nz);
        for (std::uint32_t h = 0; h < 2; ++h) {
            REQUIRE(b.pairs(h).lo0 == static_cast<Index>(h));
            REQUIRE(b.pairs(h).count == (nz - static_cast<Index>(h)) / 2);
        }
    }
}

TEST_CASE("a split that leaves a rank too few rows is refused by name", "[band]") {
    Scene sc;
    sc.lattice.nz = 5;
    sc.lattice.nx = 10;
    REQUIRE_NOTHROW(check_split(sc, 5));
    REQUIRE_THROWS_WITH(check_split(sc, 6), Catch::Contains("lattice.nz = 5 rows cannot be split over 6 MPI ranks") &&
                                                Catch::Contains("use at most 5 ranks"));
}

TEST_CASE("a split refused for a rule's halo names the rule", "[band]") {
    const Scene sc = parse_scene_text("[lattice]\nnz = 5\nnx = 10\n[time]\ndt = 0.1\nend = 1\n[initial]\n"
                                      "[segregation]\nmean = \"z-neighbours\"\n");
    REQUIRE(halo_rows(sc) == 2);
    REQUIRE_NOTHROW(check_split(sc, 2));
    REQUIRE_THROWS_WITH(check_split(sc, 3), "lattice.nz = 5 rows cannot be split over 3 MPI ranks (each rank needs at "
                                            "least 2 rows: [segregation] reads 2 rows beyond its own); use at most 2 ranks");
}
