// A sweep's members and its one index (io/sweep_dir.hpp): the valid members share one
// station count, so that one index stacks them.
#include <grainca/io/sweep_dir.hpp>

#include "../sweep_base.hpp"

#include <catch2/catch.hpp>

#include <string>

using namespace grainca;
using namespace grainca::test;
namespace io = grainca::io;

namespace {
const std::string& base = sweep_base;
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
