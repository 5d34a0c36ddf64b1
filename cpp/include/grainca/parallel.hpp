// OpenMP is optional: without it the pragmas vanish and every loop runs serially,
// with the same bits, because no draw depends on which thread makes it.
#pragma once

#include <algorithm>
#include <array>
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

// libgomp's threads spin at every barrier before they sleep: GOMP_SPINCOUNT turns of
// a busy loop, 300000 by default (about 0.1 to 1 ms here). With the cores free that
// keeps the wake-up fast; while another program holds a core, a spinning thread takes
// the core from the thread that still has work, and a step costs several times a step
// on one thread (issue 22). A shorter spin costs little with the cores free and removes
// most of that (docs/performance.md, "Threads"), so grainca sets GOMP_SPINCOUNT to this
// unless the user chose a wait policy (OMP_WAIT_POLICY or GOMP_SPINCOUNT set). libgomp
// reads both once, when it is loaded: the executable sets it and executes itself again
// (cpp/app/wait_policy.hpp), Python sets it before it loads grainca._core.
constexpr const char* wait_spin_count = "10000";

// Did the user choose libgomp's wait policy (in the environment `env` reads)?
template <class Getenv>
bool wait_policy_chosen(Getenv env) {
    const char* policy = env("OMP_WAIT_POLICY");
    const char* spin = env("GOMP_SPINCOUNT");
    return (policy && *policy) || (spin && *spin);
}

inline int default_threads() {
#ifdef _OPENMP
    return omp_get_max_threads();
#else
    return 1;
#endif
}

// The threads of a run that was not told how many (--threads not given): all it may
// use while that is faster, one while other programs hold the cores. Nothing drawn
// depends on the thread count, so the choice may change at any step; it is made by
// measuring, because no reading of the machine's load says what a barrier will cost.
// The steps run in windows of about `window` seconds of wall time. After a short
// window (a quarter of one) on each candidate the faster runs; the other is measured
// again for a short window after 1, 2, 4, ... up to 32 windows (at once if the one
// running slows by a quarter), and it takes over only if it is faster by 3 %. With a
// core taken by another program all threads run 2.7 times slower than one here
// (docs/performance.md, "Threads"): a trial as long as a window cost a run of a few
// seconds 10-15 %, a quarter window costs it 3 %, and the candidates still differ by
// far more than a quarter window's noise. A change of load is seen within a second.
class ThreadChoice {
  public:
    ThreadChoice() = default;
    explicit ThreadChoice(int most, double window = 0.05) : threads_{std::max(most, 1), 1}, window_(window) {}

    bool choosing() const { return threads_[0] > 1; }
    // The threads the next step runs on.
    int threads() const { return threads_[trying_]; }
    // How many windows ran on each candidate (all threads, one thread), and the
    // candidate running now: what a benchmark reports of the choice.
    std::array<long, 2> windows() const { return windows_; }

    // After a step on threads(), with its wall time.
    void took(double seconds) {
        if (!choosing()) return;
        seconds_ += seconds;
        ++steps_;
        const bool trial = trying_ != running_ || cost_[running_] == 0;
        if (seconds_ < (trial ? 0.25 * window_ : window_)) return;
        const double per_step = seconds_ / static_cast<double>(steps_);
        seconds_ = 0;
        steps_ = 0;
        ++windows_[trying_];
        if (trying_ != running_) {  // a trial of the other candidate ends
            const bool better = per_step < cost_[running_] * 0.97;
            cost_[trying_] = per_step;
            if (better) {
                running_ = trying_;
                period_ = 1;
            } else {
                period_ = std::min(2 * period_, 32);
            }
            wait_ = period_;
            chosen_cost_ = cost_[running_];
            trying_ = running_;
            return;
        }
        cost_[running_] = per_step;
        if (chosen_cost_ == 0) chosen_cost_ = per_step;
        if (per_step > 1.25 * chosen_cost_) wait_ = 0;  // the load changed: look again now
        if (wait_ > 0) --wait_;
        if (wait_ == 0) trying_ = 1 - running_;
    }

  private:
    std::array<int, 2> threads_{1, 1};
    double window_ = 0.05;
    int running_ = 0, trying_ = 0;
    int period_ = 1, wait_ = 1;
    std::array<double, 2> cost_{0, 0};
    double chosen_cost_ = 0;
    double seconds_ = 0;
    long steps_ = 0;
    std::array<long, 2> windows_{0, 0};
};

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
