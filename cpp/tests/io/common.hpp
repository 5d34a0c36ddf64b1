// What the io tests (cpp/tests/io/) share: a temporary directory that goes with the
// test (../temp_dir.hpp), run options that stop a run at a given step, the check that
// two finished files hold the same bits, and the scene most of them run.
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
// subprocess. S: Simulation, or Channel for a [flow] scene's run.
template <class S = Simulation>
io::BasicRunOptions<S> opts(volatile std::sig_atomic_t* stop, std::int64_t stop_at, int threads = 1) {
    io::BasicRunOptions<S> o;
    o.threads = threads;
    o.stop = stop;
    o.observe_seconds = 0;  // observe after every step, so the stop lands where the test says
    if (stop)
        o.progress = [stop, stop_at](const S& s) {
            if (s.steps() >= stop_at) *stop = 1;
        };
    return o;
}

// Snapshot k of a finished file, every station of a channel's.
inline Lattice snapshot_of(const std::string& path, const Scene& sc, std::size_t k) {
    Lattice l;
    io::finished_snapshot(path, k, io::lattice_shape(sc)).read_all(l);
    return l;
}

// Two finished files hold the same bits: progress, series (a channel's tallies too:
// empty for a closed column), lattice and snapshots.
inline void same_files(const std::string& a, const std::string& b) {
    const io::RunFile x = io::read_run_file(a), y = io::read_run_file(b);
    CHECK(x.status == "complete");
    CHECK(y.status == "complete");
    CHECK(x.scene_text == y.scene_text);
    CHECK(x.progress.steps == y.progress.steps);
    CHECK(x.progress.cycles_done == y.progress.cycles_done);
    CHECK(x.progress.counters == y.progress.counters);
    CHECK(x.series.counters == y.series.counters);
    CHECK(x.series.time == y.series.time);
    CHECK(x.series.step == y.series.step);
    CHECK(x.series.mean_size == y.series.mean_size);
    CHECK(x.series.grading == y.series.grading);
    CHECK(x.series.outflow_grading == y.series.outflow_grading);
    CHECK(x.series.inflow_grading == y.series.inflow_grading);
    CHECK(x.outflow_now == y.outflow_now);
    CHECK(x.inflow_now == y.inflow_now);
    REQUIRE(x.lattice.rows() == y.lattice.rows());
    CHECK((x.lattice == y.lattice).all());
    REQUIRE(x.snapshot_time == y.snapshot_time);
    for (std::size_t k = 0; k < x.snapshot_time.size(); ++k)
        CHECK((snapshot_of(a, x.scene, k) == snapshot_of(b, y.scene, k)).all());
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
