// Instructions per cell-update under callgrind, free of the Python interpreter's noise:
//   valgrind --tool=callgrind --collect-atstart=no --toggle-collect=grainca_counted_steps \
//       ./grainca_count_step "scene TOML" STEPS
// runs one step uncounted (warm-up: the first step allocates), then STEPS counted steps
// inside grainca_counted_steps; instructions / (N_z N_x STEPS) is the figure
// docs/performance.md quotes. Built by benchmarks/callgrind.py with the engine's flags.
#include "grainca/scene.hpp"
#include "grainca/simulation.hpp"

#include <chrono>
#include <cstdio>
#include <cstdlib>

extern "C" __attribute__((noinline)) void grainca_counted_steps(grainca::Simulation& sim, int steps) {
    for (int k = 0; k < steps; ++k) sim.step();
}

int main(int argc, char** argv) {
    if (argc != 3) {
        std::fprintf(stderr, "usage: %s SCENE_TOML STEPS\n", argv[0]);
        return 2;
    }
    grainca::Simulation sim(grainca::parse_scene_text(argv[1]), std::nullopt, 1);
    sim.step();
    const auto t0 = std::chrono::steady_clock::now();
    grainca_counted_steps(sim, std::atoi(argv[2]));
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    // steps done and the counted steps' wall time (for quick A/B timings outside callgrind)
    std::printf("%lld %.6f\n", static_cast<long long>(sim.steps()), s);
    return 0;
}
