#include <grainca/grainca.hpp>

#include <catch2/catch.hpp>

#include <algorithm>

using namespace grainca;

static Scene scene_with(const std::string& tables) {
    return parse_scene_text("[lattice]\nnz = 24\nnx = 37\nseed = 5\n[time]\ndt = 0.002\nend = 0.1\n[initial]\nkind = \"powerlaw\"\n" + tables);
}

static Lattice sorted_columns(Lattice s) {
    for (Index j = 0; j < s.cols(); ++j) {
        Column c = s.col(j);
        std::sort(c.data(), c.data() + c.size());
        s.col(j) = c;
    }
    return s;
}

TEST_CASE("segregation and mixing permute each column") {
    for (const char* mean : {"row", "x-neighbours", "z-neighbours"}) {
        Simulation sim(scene_with(std::string("[segregation]\nmean = \"") + mean + "\"\n[mixing]\nD = 0.01\n"));
        const Lattice start = sim.lattice();
        sim.run();
        CHECK(sim.counters().segregation_swaps > 0);
        CHECK(!(sim.lattice() == start).all());
        CHECK((sorted_columns(sim.lattice()) == sorted_columns(start)).all());
    }
}

TEST_CASE("the thread count does not change a bit") {
    const Scene sc = scene_with("[comminution]\n[segregation]\n[mixing]\n");
    Simulation one(sc, std::nullopt, 1), two(sc, std::nullopt, 2);
    one.run();
    two.run();
    CHECK((one.lattice() == two.lattice()).all());
    CHECK(one.counters().crushes == two.counters().crushes);
    CHECK(one.counters().crushes > 0);
}

TEST_CASE("a scene with no rules changes nothing") {
    Simulation sim(scene_with(""));
    const Lattice start = sim.lattice();
    sim.run();
    CHECK(sim.steps() == 50);
    CHECK((sim.lattice() == start).all());
}

TEST_CASE("closed comminution stops at the absorbing state") {
    Simulation sim(parse_scene_text("[lattice]\nnz = 1\nnx = 500\n[time]\ndt = 0.05\nend = 1e4\n[initial]\n[comminution]\nbeta = 0.05\n"));
    sim.run();
    CHECK(sim.absorbing());
    CHECK(sim.time() < 1e4);
    CHECK(!sim.step());
}

TEST_CASE("segregation too fast for the conversion is refused with the admissible dt") {
    const std::string fast = "[segregation]\nk_s = 1000.0\n";
    CHECK_THROWS_WITH(Simulation(scene_with(fast)), Catch::Contains("largest admissible time.dt"));
    CHECK_THROWS_AS(Simulation(scene_with(fast + "[rates]\nconversion = \"literal\"\n")), ProbabilityError);
}

TEST_CASE("a supplied lattice must fit the scene and hold sizes > 0") {
    const Scene sc = scene_with("");
    CHECK_THROWS_WITH(Simulation(sc, Lattice::Ones(3, 3)), Catch::Contains("lattice.nz x lattice.nx"));
    Lattice bad = Lattice::Ones(24, 37);
    bad(2, 3) = 0.0;
    CHECK_THROWS_WITH(Simulation(sc, bad), Catch::Contains("cell 2, 3"));
}

TEST_CASE("the bucket shuffle is a uniform permutation and ignores the thread count") {
    // n = 64 cells in 8 buckets of 8; 40000 shuffles. Each (cell, position) count is
    // Binomial(40000, 1/64): mean 625, sd 24.8; the band 625 +- 5 sd fails by chance with
    // probability about 2.3e-3 over all 4096 counts together (Bonferroni: 4096 * 5.7e-7).
    const Index n = 64, reps = 40000;
    std::vector<std::vector<int>> hits(n, std::vector<int>(n, 0));
    for (Index r = 0; r < reps; ++r) {
        std::vector<double> a(n), b(n);
        for (Index k = 0; k < n; ++k) a[k] = b[k] = static_cast<double>(k);
        shuffle_row(a.data(), n, 11, static_cast<std::uint64_t>(r), 3, 1, 8);
        shuffle_row(b.data(), n, 11, static_cast<std::uint64_t>(r), 3, 2, 8);
        REQUIRE(a == b);
        std::vector<double> sorted = a;
        std::sort(sorted.begin(), sorted.end());
        for (Index k = 0; k < n; ++k) REQUIRE(sorted[k] == static_cast<double>(k));
        for (Index p = 0; p < n; ++p) ++hits[static_cast<std::size_t>(a[p])][p];
    }
    int worst = 0;
    for (const auto& row : hits)
        for (int h : row) worst = std::max(worst, std::abs(h - 625));
    CHECK(worst < 5 * 24.8);
}
