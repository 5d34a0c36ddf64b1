// The OpenMP wait policy of the executable: grainca's short spin (parallel.hpp's
// wait_spin_count) unless the user chose one. libgomp reads GOMP_SPINCOUNT only while
// it is loaded, before main(), so main() sets it and executes the same program again,
// once (the second time it is set). Done before the signal handlers are installed, so a
// handler a parent sees installed (/proc/PID/status) is the one of the final image.
#pragma once

#include <grainca/parallel.hpp>

#include <cstdlib>
#include <string>
#include <unistd.h>

namespace grainca::app {

inline void choose_wait_policy(char** argv) {
#ifdef _OPENMP
    if (wait_policy_chosen([](const char* name) { return std::getenv(name); })) return;
    if (setenv("GOMP_SPINCOUNT", wait_spin_count, 0) != 0) return;
    execv("/proc/self/exe", argv);
    // No /proc (or exec refused): run on with libgomp's own spin; the results are the same.
#else
    (void)argv;
#endif
}

// What --version says of it: the spin this process runs with, and who chose it.
inline std::string wait_policy_text() {
    const char* policy = std::getenv("OMP_WAIT_POLICY");
    const char* spin = std::getenv("GOMP_SPINCOUNT");
    std::string s;
    if (policy && *policy) s += std::string("OMP_WAIT_POLICY=") + policy;
    if (spin && *spin) s += std::string(s.empty() ? "" : ", ") + "GOMP_SPINCOUNT=" + spin;
    if (s.empty()) return "libgomp's default";
    if (!(policy && *policy) && std::string(spin) == wait_spin_count) s += " (grainca's default)";
    return s;
}

}  // namespace grainca::app
