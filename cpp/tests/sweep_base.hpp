// What the sweep tests (test_sweep.cpp, io/test_sweep_members.cpp) share: a small base
// scene and the expansion of a [sweep] table over it.
#pragma once

#include <grainca/sweep.hpp>

#include <string>

namespace grainca::test {

inline const std::string sweep_base = R"(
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

inline Sweep expand(const std::string& sweep_table, const std::string& scene = sweep_base) {
    return parse_sweep_text(sweep_table + scene, "test.toml");
}

}  // namespace grainca::test
