// The rules grainca ships, in the one registry (rule.hpp). A new rule is its header
// and one line: here for a shipped rule, or `static const bool r = register_rule<R>();`
// in any translation unit of a program that wants it (cpp/tests/io/test_rule_registry.cpp
// adds one that way). Registration happens before main (static initialisation); the
// first use of the registry (a scene parsed, a Simulation built) seals it.
#pragma once

#include "comminution.hpp"
#include "flow/advection.hpp"
#include "mixing.hpp"
#include "rule.hpp"
#include "segregation.hpp"

#include <limits>
#include <string>

namespace grainca {

namespace detail {
inline RuleRegistry& registry_for_registration() {
    static RuleRegistry r = [] {
        RuleRegistry shipped;
        shipped.add<Comminution>();
        shipped.add<Segregation>();
        shipped.add<Mixing>();
        shipped.add<Advection>();
        return shipped;
    }();
    return r;
}
}  // namespace detail

inline const RuleRegistry& rule_registry() { return detail::registry_for_registration(); }

template <class R>
bool register_rule() {
    detail::registry_for_registration().add<R>();
    return true;
}

// Whether a file of scene `sc` holds counter `c` (CounterSpec::only_with_table).
inline bool counter_in_file(const CounterRef& c, const Scene& sc) {
    return !c.spec.only_with_table || sc.has(rule_registry().rules()[c.rule].table);
}

// Halo rows a scene needs on each side of a band: the most any of its rules needs.
inline Index halo_rows(const Scene& sc) {
    Index h = 1;
    for (const RuleEntry& r : rule_registry().rules())
        if (sc.has(r.table)) h = std::max(h, r.halo(sc));
    return h;
}

// Every rank must own at least `halo` rows, so that its halo comes from its nearest
// neighbours alone.
inline void check_split(const Scene& sc, int size) {
    const Index nz = sc.lattice.nz, halo = halo_rows(sc);
    if (nz / size < halo) {
        std::string why;  // the rules that read that far beyond a band
        for (const RuleEntry& r : rule_registry().rules())
            if (halo > 1 && sc.has(r.table) && r.halo(sc) == halo) why += (why.empty() ? ": [" : ", [") + r.table + "] reads " +
                                                                      std::to_string(halo) + " rows beyond its own";
        throw SceneError("lattice.nz = " + std::to_string(nz) + " rows cannot be split over " + std::to_string(size) +
                         " MPI ranks (each rank needs at least " + std::to_string(halo) + (halo > 1 ? " rows" : " row") +
                         why + "); use at most " + std::to_string(std::max<Index>(1, nz / halo)) + " ranks");
    }
    if (sc.lattice.nx > std::numeric_limits<int>::max())
        throw SceneError("lattice.nx = " + std::to_string(sc.lattice.nx) + " is too long a row for MPI messages");
}

}  // namespace grainca
