// A sweep's members and its one index (io/sweep_dir.hpp): the valid members share one
// station count, so that one index stacks them.
#include <grainca/io/sweep_dir.hpp>

#include <catch2/catch.hpp>

#include <string>

using namespace grainca;
namespace io = grainca::io;

namespace {

const std::string base = R"(
[lattice]
nz = 4
nx = 8
seed = 1
[time]
dt = 0.01
end = 0.1
[initial]
kind = "powerlaw"
[segregation]
k_s = 1.0
)";

Sweep expand(const std::string& sweep_table, const std::string& scene = base) {
    return parse_sweep_text(sweep_table + scene, "test.toml");
}

}  // namespace

TEST_CASE("one index stacks one station count: channels of other counts are refused, invalid members aside") {
    const std::string flow = base + R"(
[flow]
stations = 3
dx = 0.25
[flow.inflow]
kind = "powerlaw"
)";
    // A swept spacing keeps the count: accepted.
    CHECK_NOTHROW(io::check_member_stations(expand("[sweep.vary]\n\"flow.dx\" = [0.25, 0.5]\n", flow)));
    // Closed columns all: accepted.
    CHECK_NOTHROW(io::check_member_stations(expand("[sweep.vary]\n\"lattice.seed\" = [1, 2]\n")));
    // An invalid member has no channel to count.
    const Sweep bad = expand("[sweep.vary]\n\"flow.stations\" = [3, -1]\n", flow);
    REQUIRE(!bad.members[1].valid());
    CHECK_NOTHROW(io::check_member_stations(bad));
    try {
        io::check_member_stations(expand("[sweep.vary]\n\"flow.stations\" = [3, 1]\n", flow));
        FAIL("not refused");
    } catch (const SweepError& e) {
        CHECK(std::string(e.what()) ==
              "member m0000 (flow.stations = 3) is a channel of 3 stations but member m0001 (flow.stations = 1) is a "
              "channel of 1 station: one sweep's members have one station count (sweep the others apart)");
    }
}
