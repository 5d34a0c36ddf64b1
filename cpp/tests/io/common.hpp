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
