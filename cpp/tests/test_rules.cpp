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
        CHECK(sim.counters()["segregation_swaps"] > 0);
        CHECK(!(sim.lattice() == start).all());
        CHECK((sorted_columns(sim.lattice()) == sorted_columns(start)).all());
    }
}

TEST_CASE("the thread count does not change a bit") {
    // Lattices below 2^16 cells run on one thread whatever is asked, so this one is larger.
    const Scene sc = parse_scene_text("[lattice]\nnz = 64\nnx = 1101\nseed = 5\n[time]\ndt = 0.002\nend = 0.02\n"
                                      "[initial]\n[comminution]\nk_b = 5.0\n[segregation]\n[mixing]\n");
    Simulation one(sc, std::nullopt, 1), two(sc, std::nullopt, 2);
    one.run();
    two.run();
    CHECK((one.lattice() == two.lattice()).all());
    CHECK(one.counters()["crushes"] == two.counters()["crushes"]);
    CHECK(one.counters()["crushes"] > 0);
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

TEST_CASE("segregation too fast for the conversion is refused with the admissible dt in the strict mode") {
    const std::string fast = "[segregation]\nk_s = 1000.0\nsubsteps = \"off\"\n";
    CHECK_THROWS_WITH(Simulation(scene_with(fast)), Catch::Contains("largest admissible time.dt"));
    CHECK_THROWS_AS(Simulation(scene_with(fast + "[rates]\nconversion = \"literal\"\n")), ProbabilityError);
}

TEST_CASE("segregation too fast for dt is split into sub-steps of at most c_max") {
    // k_s = 1000 at dt = 0.002, dz = 1/24: c0 = k_s dt / dz = 48, times the drive s/m - 1.
    for (const char* conv : {"calibrated", "literal"})
        for (const char* how : {"lattice", "band"}) {
        INFO(conv << ", substep_k = " << how);
        const Scene sc = scene_with(std::string("[segregation]\nk_s = 1000.0\nsubstep_k = \"") + how +
                                    "\"\n[rates]\nconversion = \"" + conv + "\"\n");
        Simulation sim(sc);
        Segregation probe(*sc.params<Segregation>(), shear_rate(sc), sc.dz(), sc.time.dt, sc.conversion);
        const double c = std::max(probe.max_c(sim.lattice(), 0, 1), probe.max_c(sim.lattice(), 1, 1));
        REQUIRE(c > 2.0);
        const Lattice start = sim.lattice();
        REQUIRE(sim.step());
        // The first step's k is computed from the initial state: exactly ceil(c / c_max),
        // and per band the largest k_P, the power of two at or above it.
        const std::uint64_t k = static_cast<std::uint64_t>(std::ceil(c / default_c_max));
        std::uint64_t K = 1;
        while (K < k) K *= 2;
        CHECK(sim.last_step_counts()["segregation_substeps"] == (std::string(how) == "band" ? K : k));
        CHECK(sim.counters()["segregation_substeps"] == sim.last_step_counts()["segregation_substeps"]);
        sim.run();
        CHECK(sim.counters()["segregation_substeps"] > static_cast<std::uint64_t>(sim.steps()));
        CHECK((sorted_columns(sim.lattice()) == sorted_columns(start)).all());
    }
}

TEST_CASE("per-band sub-steps: a scene whose every pair of rows needs no split has the lattice-wide bits") {
    // c <= c_max everywhere (k_s small): one sub-step per step either way, the same draws and
    // arithmetic, in every layout (events, dense words and half-words, neighbour means).
    for (const char* extra : {"", "draws = \"dense\"\n", "mean = \"x-neighbours\"\n", "mean = \"z-neighbours\"\n"})
        for (const char* bits : {"16", "32"}) {
            INFO(extra << "draw_bits = " << bits);
            const std::string tables = std::string("[comminution]\nk_b = 2.0\n[mixing]\nD = 0.001\n[segregation]\nk_s = 0.1\n") +
                                       extra + "SUBSTEP_K[rates]\ndraw_bits = " + bits + "\n";
            auto with = [&](const std::string& k) {
                std::string t = tables;
                t.replace(t.find("SUBSTEP_K"), 9, "substep_k = \"" + k + "\"\n");
                return scene_with(t);
            };
            Simulation band(with("band")), lattice(with("lattice"));
            band.run();
            lattice.run();
            CHECK(band.counters()["segregation_substeps"] == static_cast<std::uint64_t>(band.steps()));
            CHECK(band.counters() == lattice.counters());
            CHECK((band.lattice() == lattice.lattice()).all());
            CHECK(band.counters()["segregation_swaps"] > 0);
            CHECK(band.counters()["segregation_pair_substeps_skipped"] == 0);
        }
}

namespace {
// Rows over a base of fines: rows 0-3 hold sizes 0.001 with one coarse grain (1.0) in
// every hundredth column, the rows above sizes in [0.5, 1). At k_s = 0.5, dt = 0.002 and
// N_z = 40 a pair's c is 0.04 (s / m - 1) + ...: about 3.6 for a coarse grain over fines
// at the base (m near 0.011; k = 19), below 0.07 for every pair with a row above row 3.
Lattice graded_base(Index nz, Index nx) {
    Lattice s(nz, nx);
    for (Index i = 0; i < nz; ++i)
        for (Index j = 0; j < nx; ++j)
            s(i, j) = i < 4 ? (j % 100 == i ? 1.0 : 0.001) : 0.5 + 0.5 * static_cast<double>((7 * j + 3 * i) % 97) / 97.0;
    return s;
}
}  // namespace

TEST_CASE("per-band sub-steps split only the pairs of rows that need it") {
    const Index nz = 40, nx = 1700;  // >= 2^16 cells: two threads split the rows between them
    const Scene sc = parse_scene_text("[lattice]\nnz = 40\nnx = 1700\nseed = 3\n[time]\ndt = 0.002\nend = 0.02\n"
                                      "[initial]\nkind = \"array\"\n[segregation]\nk_s = 0.5\n");
    Scene lat = sc;
    lat.params<Segregation>()->substep_k = SegregationSubstepK::lattice;
    Simulation band(sc, graded_base(nz, nx), 1), two(sc, graded_base(nz, nx), 2), whole(lat, graded_base(nz, nx), 1);
    REQUIRE(band.step());
    REQUIRE(two.step());
    REQUIRE(whole.step());
    const Segregation* r = band.rule<Segregation>();
    REQUIRE(r);
    const std::vector<std::uint32_t> k = r->pair_substeps();
    REQUIRE(k.size() == static_cast<std::size_t>(nz - 1));
    const std::uint64_t K = band.last_step_counts()["segregation_substeps"];
    CHECK(K > 4);  // the base needs several
    CHECK(*std::max_element(k.begin(), k.end()) == K);
    std::uint64_t skipped = 0;
    for (Index g = 0; g < nz - 1; ++g) {
        INFO("pair-row " << g);
        CHECK((k[g] & (k[g] - 1)) == 0);  // a power of two
        if (g >= 5) CHECK(k[g] == 1);     // no coarse grain among fines there
        skipped += K - k[g];
    }
    CHECK(k[0] > 1);
    CHECK(band.last_step_counts()["segregation_pair_substeps_skipped"] == skipped);
    // The lattice-wide k splits every pair-row: its K is the same largest need, unrounded.
    const std::uint64_t kl = whole.last_step_counts()["segregation_substeps"];
    CHECK(kl <= K);
    CHECK(2 * kl > K);
    CHECK(whole.last_step_counts()["segregation_pair_substeps_skipped"] == 0);
    for (std::uint32_t x : whole.rule<Segregation>()->pair_substeps()) CHECK(x == kl);
    // Thread counts agree, and keep agreeing over more steps.
    CHECK((band.lattice() == two.lattice()).all());
    band.run();
    two.run();
    CHECK(band.counters() == two.counters());
    CHECK((band.lattice() == two.lattice()).all());
    CHECK(band.counters()["segregation_substeps"] > static_cast<std::uint64_t>(band.steps()));
}

TEST_CASE("a step whose c stays within c_max is not split and keeps its bits") {
    // Today's step (k = 1) draws from the run seed's segregation stream; the sub-step key
    // is used only for k > 1. Raising c_max to 2 must not change a scene whose c <= 0.2.
    const std::string base = "[mixing]\nD = 0.001\n[segregation]\nk_s = 0.1\n";
    // The strict mode has the dense draw layout only, so it is compared with that layout.
    Simulation a(scene_with(base)), b(scene_with(base + "c_max = 2.0\n")),
        dense(scene_with(base + "draws = \"dense\"\n")), dense_b(scene_with(base + "draws = \"dense\"\nc_max = 2.0\n")),
        strict(scene_with(base + "substeps = \"off\"\n"));
    for (Simulation* s : {&a, &b, &dense, &dense_b, &strict}) s->run();
    CHECK(a.counters()["segregation_substeps"] == static_cast<std::uint64_t>(a.steps()));
    CHECK((a.lattice() == b.lattice()).all());
    CHECK((dense.lattice() == dense_b.lattice()).all());
    CHECK((dense.lattice() == strict.lattice()).all());
    CHECK(!(a.lattice() == dense.lattice()).all());  // the two layouts draw differently
    CHECK(a.counters()["segregation_swaps"] > 0);
    // ... and a scene that is split gives other bits than with a larger c_max.
    const std::string fast = "[segregation]\nk_s = 20.0\n";
    Simulation c(scene_with(fast)), d(scene_with(fast + "c_max = 1.0\n"));
    c.run();
    d.run();
    CHECK(c.counters()["segregation_substeps"] > d.counters()["segregation_substeps"]);
    CHECK(!(c.lattice() == d.lattice()).all());
}

TEST_CASE("sub-stepped segregation does not depend on the thread count") {
    const Scene sc = parse_scene_text("[lattice]\nnz = 64\nnx = 1101\nseed = 5\n[time]\ndt = 0.01\nend = 0.05\n"
                                      "[initial]\n[comminution]\nk_b = 5.0\n[segregation]\nk_s = 5.0\n[mixing]\n");
    for (const char* mean : {"row", "x-neighbours", "row-dense", "row-lattice"}) {
        INFO(mean);
        Scene m = sc;
        const std::string how = mean;
        m.params<Segregation>()->mean = how == "x-neighbours" ? SegregationMean::x_neighbours : SegregationMean::row;
        if (how == "row-dense") m.params<Segregation>()->draws = SegregationDraws::dense;
        if (how == "row-lattice") m.params<Segregation>()->substep_k = SegregationSubstepK::lattice;
        Simulation one(m, std::nullopt, 1), two(m, std::nullopt, 2);
        one.run();
        two.run();
        CHECK(one.counters()["segregation_substeps"] > static_cast<std::uint64_t>(one.steps()));
        CHECK(one.counters()["segregation_substeps"] == two.counters()["segregation_substeps"]);
        CHECK((one.lattice() == two.lattice()).all());
    }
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

// The 16-bit layout must decide exactly as the 32-bit word h << 16 | low does, for every
// low half. Near each c's threshold word the leading halves just below, at and just above
// it are taken with all 65536 low halves; at a tie the low half is asked for, elsewhere not.
TEST_CASE("the two-stage 16-bit decision is the 32-bit decision for every low half") {
    for (const Conversion conv : {Conversion::calibrated, Conversion::literal}) {
        const SegregationConversion k(conv);
        std::vector<double> c;
        std::vector<std::uint32_t> h;
        for (const double cj : {1e-9, 0x1p-20, 0.003, 0.07, 0.2, 1.0 / 3.0, 0.9, 1.0, 1.7, 2.0, 5.0}) {
            // the smallest word that does not swap (the decision is monotone in the word)
            std::uint64_t lo = 0, hi = std::uint64_t(1) << 32;
            while (lo < hi) {
                const std::uint64_t mid = (lo + hi) / 2;
                if (segregation_decision(static_cast<std::uint32_t>(mid), cj, k)) lo = mid + 1;
                else hi = mid;
            }
            for (std::int64_t dh = -2; dh <= 2; ++dh) {
                const std::int64_t top = static_cast<std::int64_t>(lo >> 16) + dh;
                if (top < 0 || top > 0xffff) continue;
                c.push_back(cj);
                h.push_back(static_cast<std::uint32_t>(top) << 16);
            }
        }
        const Index n = static_cast<Index>(c.size());
        REQUIRE(n <= 64);
        std::vector<std::uint32_t> words(c.size());
        std::vector<std::int64_t> want(c.size()), got(c.size());
        std::vector<int> asked(c.size(), 0);
        int ties = 0;
        for (std::uint32_t low = 0; low <= 0xffffu; ++low) {
            for (Index j = 0; j < n; ++j) words[j] = h[j] | low;
            segregation_decide_words(words.data(), c.data(), want.data(), n, k);
            std::fill(asked.begin(), asked.end(), 0);
            segregation_decide_halves(h.data(), c.data(), got.data(), n, k, [&](Index j) {
                ++asked[j];
                return low;
            });
            for (Index j = 0; j < n; ++j) {
                if (got[j] != want[j]) FAIL("c = " << c[j] << ", h = " << (h[j] >> 16) << ", low = " << low);
                const bool tie = segregation_decision(h[j], c[j], k) !=
                                 segregation_decision(h[j] | 0xffffu, c[j], k);
                if (asked[j] != (tie ? 1 : 0)) FAIL("low half asked " << asked[j] << " times at c = " << c[j]);
                ties += low == 0 && tie;
            }
        }
        // most c below the limit (7 literal, 9 calibrated) have a threshold word not a multiple of 2^16, so a tie
        CHECK(ties >= 6);
    }
}

TEST_CASE("the two-stage 16-bit mixing decision is the 32-bit decision for every low half") {
    int ties = 0;
    for (const double p : {0.04, 0.1, 1.0 / 3.0, 0.5, 0.9, 1.0 - 0x1p-20, 1.0}) {
        const std::uint64_t t64 = word_threshold(p);
        const bool all = t64 >> 32;
        const std::uint32_t t = static_cast<std::uint32_t>(t64);
        std::vector<std::uint32_t> h;
        for (std::int64_t dh = -2; dh <= 2; ++dh) {
            const std::int64_t top = static_cast<std::int64_t>(all ? 0xffff : t >> 16) + dh;
            if (top >= 0 && top <= 0xffff) h.push_back(static_cast<std::uint32_t>(top) << 16);
        }
        const Index n = static_cast<Index>(h.size());
        std::vector<std::uint32_t> words(h.size());
        std::vector<std::int64_t> want(h.size()), got(h.size());
        for (std::uint32_t low = 0; low <= 0xffffu; ++low) {
            for (Index j = 0; j < n; ++j) words[j] = h[j] | low;
            Mixing::below_threshold(words.data(), want.data(), n, t, all);
            int asked = 0;
            Mixing::halves_below_threshold(h.data(), got.data(), n, t, all, [&](Index) {
                ++asked;
                return low;
            });
            for (Index j = 0; j < n; ++j)
                if (got[j] != want[j]) FAIL("p = " << p << ", h = " << (h[j] >> 16) << ", low = " << low);
            // a tie exactly where the leading half is the threshold's (and t is not a multiple of 2^16)
            const int expect = all ? 0 : static_cast<int>(std::count(h.begin(), h.end(), t & 0xffff0000u)) * ((t & 0xffffu) != 0);
            if (asked != expect) FAIL("p = " << p << ": low half asked " << asked << " times, expected " << expect);
            ties += low == 0 && asked;
        }
    }
    CHECK(ties >= 5);
}
