// Expansion of sweep files (sweep.hpp): the order of the members, zip mode, the base
// by path or inline, and every way a sweep file is refused, by its message.
#include <grainca/sweep.hpp>

#include "sweep_base.hpp"
#include "temp_dir.hpp"

#include <catch2/catch.hpp>

#include <string>
#include <sys/stat.h>

using namespace grainca;
using namespace grainca::test;

namespace {

const std::string& base = sweep_base;

std::string sweep_error(const std::string& sweep_table, const std::string& scene = base) {
    try {
        expand(sweep_table, scene);
    } catch (const SweepError& e) {
        return e.what();
    }
    return "(no error)";
}

}  // namespace

TEST_CASE("product: one dimension per key, sorted by key, the last varying fastest") {
    // Written in the file with seed first: the dimensions are in key order regardless.
    const Sweep sw = expand(R"(
[sweep.vary]
"segregation.k_s" = [0.5, 1.0]
"lattice.seed" = [1, 2, 3]
)");
    REQUIRE(sw.mode == SweepMode::product);
    REQUIRE(sw.parameters.size() == 2);
    CHECK(sw.parameters[0].key == "lattice.seed");
    CHECK(sw.parameters[1].key == "segregation.k_s");
    CHECK(sw.shape() == std::vector<std::size_t>{3, 2});
    REQUIRE(sw.members.size() == 6);
    const std::int64_t seeds[] = {1, 1, 2, 2, 3, 3};
    const double ks[] = {0.5, 1.0, 0.5, 1.0, 0.5, 1.0};
    for (std::size_t k = 0; k < 6; ++k) {
        const SweepMember& m = sw.members[k];
        INFO(m.name);
        CHECK(m.name == "m000" + std::to_string(k));
        REQUIRE(m.valid());
        CHECK(m.index == std::vector<std::size_t>{k / 2, k % 2});
        CHECK(m.scene->lattice.seed == static_cast<std::uint64_t>(seeds[k]));
        CHECK(m.scene->params<Segregation>()->k_s == ks[k]);
        CHECK(m.scene_text == to_toml_text(*m.scene));
        // Everything else is the base's.
        CHECK(m.scene->lattice.nx == 8);
        CHECK(*m.scene->time.end == 0.1);
    }
    CHECK(sw.describe(sw.members[3]) == "lattice.seed = 2, segregation.k_s = 1.0");
}

TEST_CASE("zip: the lists taken together along one dimension") {
    const Sweep sw = expand(R"(
[sweep]
mode = "zip"
[sweep.vary]
"segregation.k_s" = [0.25, 0.5, 2]
"lattice.seed" = [7, 8, 9]
)");
    REQUIRE(sw.mode == SweepMode::zip);
    CHECK(sw.shape() == std::vector<std::size_t>{3});
    REQUIRE(sw.members.size() == 3);
    CHECK(sw.members[2].index == std::vector<std::size_t>{2});
    CHECK(sw.members[0].scene->lattice.seed == 7);
    CHECK(sw.members[0].scene->params<Segregation>()->k_s == 0.25);
    CHECK(sw.members[2].scene->lattice.seed == 9);
    CHECK(sw.members[2].scene->params<Segregation>()->k_s == 2.0);  // an integer where a float is expected
    CHECK(sw.describe(sw.members[2]) == "lattice.seed = 9, segregation.k_s = 2");
}

TEST_CASE("a key in a table the base lacks adds the table, and an unquoted dotted key is the dotted key") {
    const Sweep sw = expand(R"(
[sweep.vary]
mixing.D = [0.001, 0.002]
)");
    REQUIRE(sw.parameters.size() == 1);
    CHECK(sw.parameters[0].key == "mixing.D");
    REQUIRE(sw.members.size() == 2);
    CHECK(sw.members[1].scene->params<Mixing>()->D == 0.002);
}

TEST_CASE("a member whose values make a bad scene is invalid alone, with the parser's message") {
    const Sweep sw = expand(R"(
[sweep.vary]
"segregation.k_s" = [0.5, -1, 1.0]
)");
    REQUIRE(sw.members.size() == 3);
    CHECK(sw.members[0].valid());
    CHECK(!sw.members[1].valid());
    CHECK(sw.members[1].error == "segregation.k_s must be >= 0 (got -1)");
    CHECK(sw.members[2].valid());
    // The rendered scene is kept, so `grainca check` on it gives the same message.
    CHECK_THROWS_WITH(parse_scene_text(sw.members[1].scene_text), "segregation.k_s must be >= 0 (got -1)");
    CHECK(sw.describe(sw.members[1]) == "segregation.k_s = -1");
}

TEST_CASE("the base from a file, relative to the sweep file") {
    TempDir d;
    ::mkdir((d.path + "/scenes").c_str(), 0777);
    d.write("scenes/base.toml", base);
    const std::string sweep = d.write("sweep.toml", "[sweep]\nbase = \"scenes/base.toml\"\n[sweep.vary]\n\"lattice.seed\" = [4, 5]\n");
    const Sweep sw = load_sweep(sweep);
    REQUIRE(sw.members.size() == 2);
    CHECK(sw.members[1].scene->lattice.seed == 5);
    CHECK(sw.members[1].scene->params<Segregation>()->k_s == 1.0);
    CHECK(sw.text.find("scenes/base.toml") != std::string::npos);

    const std::string both = d.write("both.toml", "[sweep]\nbase = \"scenes/base.toml\"\n[sweep.vary]\n\"lattice.seed\" = [4]\n" + base);
    CHECK_THROWS_WITH(load_sweep(both),
                      "sweep.base and an inline scene ([initial], [lattice], [segregation], [time]) are both given; keep one");
    const std::string missing = d.write("missing.toml", "[sweep]\nbase = \"nope.toml\"\n[sweep.vary]\n\"lattice.seed\" = [4]\n");
    CHECK_THROWS_WITH(load_sweep(missing), "sweep.base: scene file " + d.path + "/nope.toml does not exist");
    d.write("nested.toml", "[sweep]\nbase = \"scenes/base.toml\"\n[sweep.vary]\n\"lattice.seed\" = [4]\n");
    const std::string of_sweep = d.write("of_sweep.toml", "[sweep]\nbase = \"nested.toml\"\n[sweep.vary]\n\"lattice.seed\" = [4]\n");
    CHECK_THROWS_WITH(load_sweep(of_sweep), "sweep.base: " + d.path + "/nested.toml is a sweep file, not a scene");
    CHECK_THROWS_WITH(load_sweep(d.path + "/none.toml"), "sweep file " + d.path + "/none.toml does not exist");
}

TEST_CASE("bad sweep files are refused with one line that names the key") {
    struct Case {
        std::string sweep, scene, message;
    };
    const Case cases[] = {
        {"[sweep]\nmodee = \"zip\"\n[sweep.vary]\n\"lattice.seed\" = [1]\n", base,
         "unknown key sweep.modee (a [sweep] table holds base, mode and vary)"},
        {"[sweep.vary]\n\"lattice.seed\" = []\n", base, "sweep.vary.\"lattice.seed\" is an empty list"},
        {"[sweep]\nmode = \"zip\"\n[sweep.vary]\n\"lattice.seed\" = [1, 2]\n\"segregation.k_s\" = [1.0, 2.0, 3.0]\n", base,
         "sweep.mode = \"zip\" needs lists of equal length: sweep.vary.\"lattice.seed\" has 2 values, "
         "sweep.vary.\"segregation.k_s\" has 3"},
        {"[sweep.vary]\n\"segregation.k_x\" = [1.0]\n", base,
         "sweep.vary.\"segregation.k_x\" is not a scene key (unknown key segregation.k_x (did you mean segregation.k_s?))"},
        {"[sweep.vary]\n\"segregaton.k_s\" = [1.0]\n", base,
         "sweep.vary.\"segregaton.k_s\" is not a scene key (unknown table [segregaton] (did you mean [segregation]?))"},
        {"[sweep.vary]\n\"lattice.nz.x\" = [1]\n", base,
         "sweep.vary.\"lattice.nz.x\" is not a scene key (a scene key is TABLE.KEY, e.g. segregation.k_s)"},
        {"[sweep.vary]\n\"initial.small\" = [0.1]\n", base,
         "sweep.vary.\"initial.small\" is not a scene key (unknown key initial.small)"},
        {"[sweep.vary]\n\"segregation.k_s\" = 0.5\n", base, "sweep.vary.\"segregation.k_s\" must be a list of values, not a float"},
        {"[sweep.vary]\n\"lattice.seed\" = [1, 2, 1]\n", base, "sweep.vary.\"lattice.seed\" holds 1 twice"},
        {"[sweep]\nmode = \"all\"\n[sweep.vary]\n\"lattice.seed\" = [1]\n", base,
         "sweep.mode must be one of \"product\", \"zip\" (got \"all\")"},
        {"[sweep]\nmode = \"zip\"\n[sweep.vary]\n\"lattice.seed\" = [1, 1]\n\"lattice.nz\" = [4, 4]\n", base,
         "sweep.vary gives the same member twice (lattice.nz = 4, lattice.seed = 1)"},
        {"[sweep.vary]\n", base, "sweep.vary is empty (give a scene key and its list of values)"},
        {"[sweep]\nmode = \"zip\"\n", base, "sweep.vary is missing (it maps scene keys to lists of values)"},
        {"[sweep]\nbase = 3\n[sweep.vary]\n\"lattice.seed\" = [1]\n", "",
         "sweep.base must be a string (the path of a scene file), not an integer"},
        {"[sweep.vary]\n\"lattice.seed\" = [1]\n", "", "test.toml: no base scene (give sweep.base = \"scene.toml\", or the scene's tables beside [sweep])"},
        {"", base, "test.toml: no [sweep] table (a sweep file is a [sweep] table and a base scene, docs/sweeps.md)"},
        {"[sweep.vary]\n\"lattice.seed\" = [1]\n", base + "[mixing]\nDD = 1.0\n",
         "the base scene: unknown key mixing.DD (did you mean mixing.D?) (in member m0000: lattice.seed = 1)"},
        {"[sweep.vary\n", base, "test.toml: not valid TOML"},
    };
    for (const auto& c : cases) {
        INFO(c.sweep + c.scene);
        const std::string msg = sweep_error(c.sweep, c.scene);
        if (c.message == "test.toml: not valid TOML") CHECK(msg.rfind(c.message, 0) == 0);
        else CHECK(msg == c.message);
        CHECK(msg.find('\n') == std::string::npos);
    }
}

TEST_CASE("a product too large to hold is refused before it is expanded") {
    std::string vary = "[sweep.vary]\n";
    std::string list = "[";
    for (int k = 0; k < 100; ++k) list += (k ? ", " : "") + std::to_string(k);
    list += "]";
    for (const char* key : {"lattice.seed", "lattice.nz", "lattice.nx", "comminution.neighbourhood"})
        vary += "\"" + std::string(key) + "\" = " + list + "\n";
    CHECK(sweep_error(vary) == "sweep.vary gives more than 1000000 members");
}

TEST_CASE("values are shown as the shortest TOML that reads back the same") {
    CHECK(show_value(TomlValue(0.1)) == "0.1");
    CHECK(show_value(TomlValue(1.0)) == "1.0");
    CHECK(show_value(TomlValue(-1.0)) == "-1.0");
    CHECK(show_value(TomlValue(1e-5)) == "1e-05");
    CHECK(show_value(TomlValue(1000.0)) == "1000.0");
    CHECK(show_value(TomlValue(1.5e10)) == "15000000000.0");
    CHECK(show_value(TomlValue(1e16)) == "1e+16");
    CHECK(show_value(TomlValue(0.0001)) == "0.0001");
    CHECK(show_value(TomlValue(0.1 + 0.2)) == "0.30000000000000004");
    CHECK(show_value(TomlValue(-2.5e-7)) == "-2.5e-07");
    CHECK(show_value(TomlValue(std::int64_t(3))) == "3");
    CHECK(show_value(TomlValue("x-neighbours")) == "\"x-neighbours\"");
    CHECK(show_value(TomlValue(TomlValue::array_type{TomlValue(1.5), TomlValue(std::int64_t(2))})) == "[1.5, 2]");
}
