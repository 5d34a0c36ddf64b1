#include <grainca/scene.hpp>

#include <catch2/catch.hpp>

#include <string>

using namespace grainca;

static const std::string base = R"(
[lattice]
nz = 10
nx = 20
[time]
dt = 0.01
end = 1.0
[initial]
kind = "powerlaw"
)";

TEST_CASE("a minimal scene gets its defaults") {
    const Scene sc = parse_scene_text(base);
    CHECK(sc.lattice.seed == 1);
    CHECK(sc.conversion == Conversion::calibrated);
    CHECK(sc.initial.alpha == -2.0);
    CHECK(!sc.has("comminution"));
    CHECK(!sc.on<Segregation>());
    CHECK(sc.shear.profile == ShearProfile::simple);
}

TEST_CASE("the canonical text parses back to the same canonical text") {
    const Scene sc = parse_scene_text(base + "[comminution]\nbeta = 0.1\n[mixing]\nD = 0.003\n[shear]\nprofile = \"inclined\"\n");
    const std::string text = to_toml_text(sc);
    CHECK(to_toml_text(parse_scene_text(text)) == text);
    CHECK(parse_scene_text(text).params<Mixing>()->D == 0.003);
}

static std::string error_of(const std::string& text) {
    try {
        parse_scene_text(text);
    } catch (const SceneError& e) {
        return e.what();
    }
    return "";
}

TEST_CASE("bad scenes are refused with a message that names the problem") {
    struct Case { std::string text, needle; };
    const Case cases[] = {
        {base + "[mixing]\nD = -1.0\n", "mixing.D"},
        {base + "[mixing]\nD = nan\n", "mixing.D must be finite"},
        {base + "[mixing]\nDD = 1.0\n", "unknown key mixing.DD"},
        {base + "[mixer]\nD = 1.0\n", "unknown table [mixer]"},
        {base + "[comminution]\nbeta = \"big\"\n", "comminution.beta must be a number"},
        {base + "[comminution]\nneighbourhood = 1.5\n", "comminution.neighbourhood must be an integer"},
        {base + "[comminution]\nk_b = 200.0\n[rates]\nconversion = \"literal\"\n", "largest admissible time.dt"},
        {base + "[rates]\nconversion = \"exact\"\n", "rates.conversion must be one of"},
        {base + "[segregation]\nmean = \"column\"\n", "segregation.mean"},
        {base + "[segregation]\nc_max = 0.0\n", "segregation.c_max must be > 0"},
        {base + "[segregation]\nc_max = 2.5\n", "segregation.c_max must be <= 2"},
        {base + "[segregation]\nc_max = 1.5\n[rates]\nconversion = \"literal\"\n", "segregation.c_max must be <= 1"},
        {base + "[segregation]\nc_max = \"big\"\n", "segregation.c_max must be a number"},
        {base + "[segregation]\nsubsteps = \"never\"\n", "segregation.substeps must be one of"},
        {base + "[segregation]\nsubstep_k = \"row\"\n",
         "segregation.substep_k must be one of \"band\", \"lattice\" (got \"row\")"},
        {base + "[segregation]\nsubstep_k = 2\n", "segregation.substep_k must be a string"},
        {base + "[segregation]\nsubsteps_k = \"band\"\n", "did you mean segregation.substep_k"},
        // lam = D dt / dz^2 = 1 exactly: admitted before, refused now (p = 1 is deterministic)
        {"[lattice]\nnz = 8\n[time]\ndt = 0.01\nend = 1.0\n[initial]\n[mixing]\nD = 1.5625\n[rates]\nconversion = \"literal\"\n",
         "p = D*dt/dz^2 = 1 must be < 1"},
        {base + "[shear]\nprofile = [1.0, 2.0]\n", "shear.profile must hold lattice.nz = 10"},
        {base + "[cycles]\ncount = 3\n", "[cycles] needs a [comminution]"},
        {"[time]\ndt = 0.1\nend = 1.0\n[initial]\nkind = \"powerlaw\"\n", "missing table [lattice]"},
        {"[lattice]\nnz = 0\n[time]\ndt = 0.1\nend = 1.0\n[initial]\n", "lattice.nz"},
        {"[lattice]\n[time]\ndt = 0.0\nend = 1.0\n[initial]\n", "time.dt must be > 0"},
        {"[lattice]\n[time]\ndt = 0.1\n[initial]\n", "time.end is required"},
        {"[lattice]\nnx = 2\n[time]\ndt = 0.1\nend = 1.0\n[initial]\n[comminution]\n", "needs lattice.nx >= 3"},
        {"[lattice]\n[time]\ndt = 0.1\nend = 1.0\n[initial]\nalpha = 3.0\n", "initial.alpha must be < 3"},
        {"[lattice]\n[time]\ndt = 0.1\nend = 1.0\n[initial]\nkind = \"bidisperse\"\nalpha = 1.0\n", "unknown key initial.alpha"},
        {"[lattice]\n[time]\ndt = 0.1\nend = 1.0\n[initial]\nkind = \"bidisperse\"\nfraction_small = 1.5\n", "initial.fraction_small"},
        {"this is not toml", "not valid TOML"},
        {"", "missing table [lattice]"},
    };
    for (const auto& c : cases) {
        INFO(c.text);
        const std::string msg = error_of(c.text);
        CHECK(msg.find(c.needle) != std::string::npos);
        CHECK(msg.find('\n') == std::string::npos);
    }
}

TEST_CASE("segregation.substep_k: per band in a new scene, lattice-wide in a stored scene without it") {
    const std::string base = "[lattice]\nnz = 10\nnx = 20\n[time]\ndt = 0.01\nend = 1.0\n[initial]\n[segregation]\n";
    CHECK(parse_scene_text(base).params<Segregation>()->substep_k == SegregationSubstepK::band);
    CHECK(parse_scene_text(base + "substep_k = \"lattice\"\n").params<Segregation>()->substep_k == SegregationSubstepK::lattice);
    // a stored scene of grainca <= 0.2.0 lacks the key: it meant the lattice-wide k
    CHECK(parse_stored_scene_text(base).params<Segregation>()->substep_k == SegregationSubstepK::lattice);
    CHECK(parse_stored_scene_text(base + "substep_k = \"band\"\n").params<Segregation>()->substep_k == SegregationSubstepK::band);
    // the canonical form names it, so a stored scene keeps its own
    const std::string text = to_toml_text(parse_scene_text(base));
    CHECK(text.find("substep_k = \"band\"") != std::string::npos);
    CHECK(parse_stored_scene_text(text).params<Segregation>()->substep_k == SegregationSubstepK::band);
}
