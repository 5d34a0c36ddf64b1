// OpenMP is optional: without it the pragmas vanish and every loop runs serially,
// with the same bits, because no draw depends on which thread makes it.
#pragma once

#ifdef _OPENMP
#include <omp.h>
#endif

namespace grainca {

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
