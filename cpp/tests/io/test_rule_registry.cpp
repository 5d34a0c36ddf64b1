// The rule registry (rule.hpp) proved on a rule that grainca does not ship: abrasion,
// defined in this file only and added with one registration line. It runs in a
// Simulation, checkpoints and resumes bit for bit, and its counter is in the output
// file, without any other file knowing of it. Registered here, it is in the registry
// of every test of this binary (cpp/tests/io/): those tests, none of whose scenes has
// an [abrasion] table, pass unchanged, which is what "a rule off costs nothing" means.
#include <catch2/catch.hpp>

#include "common.hpp"

#include <cmath>
#include <csignal>
#include <string>

using namespace grainca;
using namespace grainca::test;
namespace gio = grainca::io;

namespace {

// Abrasion (a test rule): every cell independently loses the fraction `loss` of its
// size with probability p = 1 - exp(-k_a dt) per step:  s <- (1 - loss) s.
// Draws: word 0 of (seed; step, stream 100, half 0, global row i, column j). The id is
// far above the shipped ones (random.hpp) so that a new shipped stream cannot take it;
// the registry refuses two rules that share a stream.
constexpr Stream abrasion_stream = static_cast<Stream>(100);

struct AbrasionParams {
    double k_a = 1.0;
    double loss = 0.1;
};

class Abrasion : public Rule {
  public:
    static constexpr const char* table = "abrasion";
    static constexpr int order = 40;  // after mixing
    using Params = AbrasionParams;
    static Params parse(detail::Reader& r, const Scene&) {
        Params p;
        p.k_a = r.number_at_least("k_a", 1.0, 0.0, false);
        p.loss = r.number_at_least("loss", 0.1, 0.0, true);
        if (!(p.loss < 1.0)) throw SceneError("abrasion.loss must be < 1 (got " + show_number(p.loss) + ")");
        return p;
    }
    static TomlTable print(const Params& p) { return TomlTable{{"k_a", p.k_a}, {"loss", p.loss}}; }
    static bool on(const Params& p, const Scene&) { return p.k_a > 0; }
    static std::vector<StreamSpec> streams() { return {{"abrasion", abrasion_stream}}; }
    static std::vector<CounterSpec> counters() {
        // Files from before this rule existed never had it on.
        return {{"abrasions", "abrasion events so far", "abrasions", false, [](const Scene&, std::int64_t) { return 0; }}};
    }

    Abrasion(const Params& p, const RuleSetup& s)
        : keep_(1.0 - p.loss), threshold_(word_threshold(-std::expm1(-p.k_a * s.scene.time.dt))) {}

    void apply(StepContext& c, std::uint64_t* counts) override {
        const Index nx = c.s.cols();
        std::uint64_t n = 0;
        for (Index g = c.band.first; g < c.band.end; ++g) {
            double* row = c.s.data() + (g - c.band.offset) * nx;
            for (Index j = 0; j < nx; ++j)
                if (philox(c.seed, c.step, abrasion_stream, 0, static_cast<std::uint64_t>(g), static_cast<std::uint64_t>(j))[0] <
                    threshold_) {
                    row[j] *= keep_;
                    ++n;
                }
        }
        counts[0] += n;
    }

  private:
    double keep_;
    std::uint64_t threshold_;
};

// The one registration line.
const bool abrasion_registered = register_rule<Abrasion>();

// The io tests' scene (all three shipped rules, checkpoints, snapshots) with abrasion
// on as well: the test rule checkpoints and resumes among the shipped ones.
const std::string abraded_scene = std::string(mixed_scene) + "[abrasion]\nk_a = 0.5\n";

std::size_t abrasions() { return rule_registry().counter_index("abrasions"); }

}  // namespace

TEST_CASE("a rule registered in a test is in the registry: its table, stream and counter", "[rules]") {
    REQUIRE(abrasion_registered);
    const auto& rules = rule_registry().rules();
    REQUIRE(rules.size() == 5);  // comminution, segregation, mixing, flow, abrasion
    CHECK(rules.back().table == "abrasion");  // by its order, whatever the order of registration
    // Per-event counters first, then the per-step ones: the shipped files' order is kept.
    std::vector<std::string> names;
    for (const CounterRef& c : rule_registry().counters()) names.push_back(c.spec.name);
    CHECK(names == std::vector<std::string>{"crushes", "segregation_swaps", "mixing_swaps", "advected", "abrasions",
                                            "segregation_substeps", "segregation_pair_substeps_skipped"});
    bool stream = false;
    for (const StreamSpec& s : rule_registry().streams()) stream = stream || (s.name == "abrasion" && s.id == abrasion_stream);
    CHECK(stream);
    // A second rule on the same stream, or a second registration, is refused.
    RuleRegistry other;
    other.add<Abrasion>();
    CHECK_THROWS_WITH(other.add<Abrasion>(), Catch::Contains("two rules with table abrasion"));
}

TEST_CASE("the scene parser and printer know the registered rule", "[rules][scene]") {
    const std::string base = "[lattice]\nnz = 4\nnx = 8\n[time]\ndt = 0.1\nend = 1\n[initial]\n";
    const Scene sc = parse_scene_text(base + "[abrasion]\nk_a = 2\n");
    REQUIRE(sc.params<Abrasion>() != nullptr);
    CHECK(sc.params<Abrasion>()->k_a == 2.0);
    CHECK(sc.params<Abrasion>()->loss == 0.1);  // the default, printed back
    const std::string text = to_toml_text(sc);
    CHECK(text.find("[abrasion]") != std::string::npos);
    CHECK(parse_scene_text(text).params<Abrasion>()->loss == 0.1);
    CHECK_THROWS_WITH(parse_scene_text(base + "[abrasion]\nloss = 1.0\n"), "abrasion.loss must be < 1 (got 1)");
    CHECK_THROWS_WITH(parse_scene_text(base + "[abrasion]\nk_a = -1\n"), "abrasion.k_a must be >= 0 (got -1)");
    CHECK_THROWS_WITH(parse_scene_text(base + "[abrasion]\nrate = 1\n"), "unknown key abrasion.rate");
    // Cycles of crushing need rules that can stop; abrasion cannot.
    CHECK_THROWS_WITH(parse_scene_text("[lattice]\nnz = 1\nnx = 8\n[time]\ndt = 0.1\n[initial]\n[comminution]\n"
                                       "[abrasion]\n[cycles]\ncount = 2\n"),
                      Catch::Contains("[cycles] is for closed systems") && Catch::Contains("[abrasion]"));
}

TEST_CASE("the registered rule runs in a Simulation and counts its events exactly", "[rules]") {
    // Abrasion alone: each event multiplies one cell by 0.9, so the log of the sizes'
    // product falls by exactly abrasions * log(0.9) (to rounding: a few ulps per event).
    const Scene sc = parse_scene_text("[lattice]\nnz = 6\nnx = 40\nseed = 3\n[time]\ndt = 0.05\nend = 1\n"
                                      "[initial]\n[abrasion]\nk_a = 1\n");
    Simulation sim(sc);
    const Lattice start = sim.lattice();
    sim.run();
    const std::uint64_t n = sim.counters()[abrasions()];
    // 240 cells, 20 steps, p = 1 - exp(-0.05): about 234 events; 0 would mean it never ran.
    CHECK(n > 100);
    CHECK(sim.counters()["abrasions"] == n);
    double logs = 0;
    for (Index k = 0; k < start.size(); ++k) logs += std::log(sim.lattice().data()[k] / start.data()[k]);
    CHECK(std::llround(logs / std::log(0.9)) == static_cast<long long>(n));
    // Comminution is not alone any more: the state is never absorbing.
    Simulation both(parse_scene_text("[lattice]\nnz = 1\nnx = 40\n[time]\ndt = 0.05\nend = 1\n[initial]\n"
                                     "[comminution]\n[abrasion]\n"));
    CHECK_FALSE(both.absorbing());
}

TEST_CASE("the registered rule checkpoints, resumes bit for bit, and its counter is in the file", "[rules][io][restart]") {
    TempDir d;
    const Scene sc = parse_scene_text(abraded_scene);
    const std::string full = d.path + "/full.h5", cut = d.path + "/cut.h5";
    run_complete(sc, full);
    run_interrupted_at(sc, cut, 37);
    resume_complete(cut, 2);

    const gio::RunFile x = gio::read_run_file(full), y = gio::read_run_file(cut);
    CHECK((x.lattice == y.lattice).all());
    CHECK(x.progress.counters == y.progress.counters);
    CHECK(x.series.counters == y.series.counters);
    CHECK(x.series.mean_size == y.series.mean_size);
    CHECK(x.progress.counters[abrasions()] > 0);
    CHECK(x.series.counters[abrasions()].back() == x.progress.counters[abrasions()]);
    // In the file: an attribute and a series with its long_name, as the shipped counters.
    gio::h5::quiet();
    gio::h5::Handle f(H5Fopen(full.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose, full);
    CHECK(gio::h5::read_attr_scalar<std::uint64_t>(f, "abrasions", full) == x.progress.counters[abrasions()]);
    CHECK(gio::h5::has_link(f, "abrasions"));
    gio::h5::Handle ds(H5Dopen2(f, "abrasions", H5P_DEFAULT), H5Dclose, full);
    CHECK(gio::h5::read_attr_string(ds, "long_name", full) == "abrasion events so far");
}
