// OpenMP is optional: without it the pragmas vanish and every loop runs serially,
// with the same bits, because no draw depends on which thread makes it.
#pragma once

#ifdef _OPENMP
#include <omp.h>
#endif

// Hot loops are compiled three times, for AVX-512, AVX2 and the x86-64 baseline, and
// the CPU picks one at load time (GCC/Clang function multiversioning): a portable
// build that is fast where the wide units exist. Every clone computes the same bits
// (IEEE arithmetic, no contraction: -ffp-contract=off, no reassociation).
// -DGRAINCA_NATIVE builds everything for the host.
#if defined(__x86_64__) && defined(__GNUC__) && !defined(GRAINCA_NATIVE_BUILD) && !defined(__AVX2__)
#define GRAINCA_KERNEL __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define GRAINCA_KERNEL
#endif

namespace grainca {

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

}  // namespace grainca
