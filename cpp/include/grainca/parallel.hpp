// OpenMP is optional: without it the pragmas vanish and every loop runs serially,
// with the same bits, because no draw depends on which thread makes it.
#pragma once

#include <string>
#include <vector>

#ifdef _OPENMP
#include <omp.h>
#endif

// Hot loops are compiled three times, for AVX-512, AVX2 and the x86-64 baseline, and
// the CPU picks one at load time (GCC/Clang function multiversioning): a portable
// build that is fast where the wide units exist. Every clone computes the same bits
// (IEEE arithmetic, no contraction: -ffp-contract=off, no reassociation).
// -DGRAINCA_NATIVE builds everything for the host.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(GRAINCA_NATIVE_BUILD) && !defined(__AVX2__)
#define GRAINCA_KERNEL_CLONES "avx512f", "avx2", "default"
#define GRAINCA_KERNEL __attribute__((target_clones(GRAINCA_KERNEL_CLONES)))
#else
#define GRAINCA_KERNEL
#endif

namespace grainca {

// What `grainca --version` says of the kernels: the clones compiled, widest first
// (none in a build that compiles each loop once: GRAINCA_NATIVE, an AVX2 baseline,
// another CPU family), and the one this CPU runs: the widest it supports, as GCC's
// resolver picks (the last, "default", is the x86-64 baseline).
inline std::vector<std::string> kernel_clones() {
#ifdef GRAINCA_KERNEL_CLONES
    return {GRAINCA_KERNEL_CLONES};
#else
    return {};
#endif
}

// GRAINCA_KERNEL_CLONES's targets, in its order ("" without clones).
inline std::string kernel_clone_run() {
#ifdef GRAINCA_KERNEL_CLONES
    return __builtin_cpu_supports("avx512f") ? "avx512f" : __builtin_cpu_supports("avx2") ? "avx2" : "default";
#else
    return "";
#endif
}

// Lattices smaller than this run on one thread: waking the threads at every parallel
// loop costs more than sharing it saves (and far more when another program holds a core).
constexpr double parallel_min_cells = 1 << 16;

// The threads a pass over `cells` cells runs on when `requested` are asked for.
inline int threads_for(double cells, int requested) { return cells >= parallel_min_cells ? requested : 1; }

inline int default_threads() {
#ifdef _OPENMP
    return omp_get_max_threads();
#else
    return 1;
#endif
}

inline bool have_openmp() {
#ifdef _OPENMP
    return true;
#else
    return false;
#endif
}

// The OpenMP version the compiler implements ("" without OpenMP), from _OPENMP's date.
inline std::string openmp_version() {
#ifdef _OPENMP
    constexpr struct { long date; const char* version; } known[] = {
        {202111, "5.2"}, {202011, "5.1"}, {201811, "5.0"}, {201511, "4.5"}, {201307, "4.0"}, {201107, "3.1"}};
    for (const auto& k : known)
        if (_OPENMP >= k.date) return k.version;
    return std::to_string(_OPENMP);
#else
    return "";
#endif
}

}  // namespace grainca
