// What the io tests (cpp/tests/io/) share: a temporary directory that goes with the
// test (../temp_dir.hpp), run options that stop a run at a given step, and the scene
// most of them run.
#pragma once

#include "../temp_dir.hpp"

#include <catch2/catch.hpp>

#include <grainca/grainca.hpp>
#include <grainca/io/runner.hpp>

#include <csignal>
#include <cstdint>
#include <string>

namespace grainca::test {

// One thread by default (the machine is shared); the restart tests resume on two,
// which must not change a bit. With `stop`, the progress callback sets it once the
// run has reached `stop_at` steps: the stop request a signal would set, with no
// subprocess.
inline io::RunOptions opts(volatile std::sig_atomic_t* stop, std::int64_t stop_at, int threads = 1) {
    io::RunOptions o;
    o.threads = threads;
    o.stop = stop;
    o.observe_seconds = 0;  // observe after every step, so the stop lands where the test says
    if (stop)
        o.progress = [stop, stop_at](const Simulation& s) {
            if (s.steps() >= stop_at) *stop = 1;
        };
    return o;
}

// A run from the scene to its end, a run stopped (as by a signal) once it has reached
// stop_at steps, and an interrupted run resumed to its end: the restart tests' steps.
inline void run_complete(const Scene& sc, const std::string& out) {
    REQUIRE(io::Run::start(sc, out, opts(nullptr, 0)).run() == io::RunResult::complete);
}
inline void run_interrupted_at(const Scene& sc, const std::string& out, std::int64_t stop_at) {
    volatile std::sig_atomic_t stop = 0;
    REQUIRE(io::Run::start(sc, out, opts(&stop, stop_at)).run() == io::RunResult::interrupted);
}
inline void resume_complete(const std::string& out, int threads = 1) {
    REQUIRE(io::Run::resume(out, std::nullopt, opts(nullptr, 0, threads)).run() == io::RunResult::complete);
}

// All three shipped rules, records, checkpoints and snapshots: 150 steps.
inline const char* const mixed_scene = R"(
[lattice]
nz = 12
nx = 40
seed = 7
[time]
dt = 0.02
end = 3.0
[initial]
kind = "powerlaw"
alpha = -2
[comminution]
k_b = 1
beta = 0.3
[segregation]
k_s = 0.5
[mixing]
D = 0.002
[output]
every = 0.1
checkpoint_every = 0.5
snapshots = [0.0, 1.0, 2.5]
)";

}  // namespace grainca::test
