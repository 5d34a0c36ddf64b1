// The one path that takes a run to its end, for `run`, `resume` and each member of a
// `sweep`: the signals that stop it at a checkpoint, the run's options, its progress,
// the message after an interruption, and what is undone when the input turns out bad
// part-way through.
#pragma once

#include "command_line.hpp"
#include "exit_codes.hpp"
#include "progress_line.hpp"

#include <grainca/grainca.hpp>
#include <grainca/io/runner.hpp>
#ifdef GRAINCA_MPI
#include <grainca/mpi/distributed.hpp>
#endif

#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <optional>
#include <sstream>
#include <string>

namespace grainca::app {

// What the commands drive: with MPI, rank 0's view of a lattice split over the ranks,
// and of a [flow] scene's stations (docs/flow.md) split over them.
#ifdef GRAINCA_MPI
using Sim = grainca::mpi::Distributed;
using Chan = grainca::mpi::DistributedChannel;
#else
using Sim = grainca::Simulation;
using Chan = grainca::Channel;
#endif
using SimRun = grainca::io::BasicRun<Sim>;
using ChannelRun = grainca::io::BasicRun<Chan>;

inline volatile std::sig_atomic_t g_stop = 0;
extern "C" inline void on_signal(int) { g_stop = 1; }
inline volatile std::sig_atomic_t g_release = 0;
extern "C" inline void on_release(int) { g_release = 1; }

// SIGINT and SIGTERM only set a flag: the run checkpoints at its next step and ends
// with exit 3.
inline void install_signals() {
    struct sigaction sa {};
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = SA_RESTART;  // the handler only sets a flag; let I/O carry on
    sigaction(SIGINT, &sa, nullptr);
    sigaction(SIGTERM, &sa, nullptr);
}

// A run's progress line exists only once the run knows its end (after start or
// resume), but the run reports to it from its options, given before: this holds it.
struct Progress {
    std::optional<ProgressLine> line;
    template <class S>
    void operator()(const S& s) {
        if (line) (*line)(s);
    }
};

// The hold of a run (io::BasicRunOptions::hold_at_step), for tests and debugging:
//   GRAINCA_HOLD_AT_STEP=N   hold once at step N: SIGUSR1 carries on, SIGINT/SIGTERM
//                            checkpoint and stop (exit 3), kill -9 is a crash at step N
//   GRAINCA_HOLD_OUTPUT=NAME only the run whose output file is named NAME holds (one
//                            member of a sweep: m0001.h5)
//   GRAINCA_HOLD_NOTIFY=PATH when the hold begins, its JSON record is written to PATH
//                            (whole or not at all), for a front end that reads the
//                            executable's stderr itself (grainca.run, python -m grainca)
// Whoever starts the run knows then that it is in the middle, on any machine.
inline std::optional<std::int64_t> hold_at_step(const std::string& out) {
    const char* v = std::getenv("GRAINCA_HOLD_AT_STEP");
    if (!v || !*v) return std::nullopt;
    const char* only = std::getenv("GRAINCA_HOLD_OUTPUT");
    if (only && *only && grainca::io::base_name(out) != only) return std::nullopt;
    errno = 0;
    char* end = nullptr;
    const long long n = std::strtoll(v, &end, 10);
    if (*end != '\0' || errno == ERANGE || n < 0)
        throw Usage(std::string("GRAINCA_HOLD_AT_STEP needs a whole number of steps >= 0 (got \"") + v + "\")");
    struct sigaction sa {};
    sa.sa_handler = on_release;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = SA_RESTART;
    sigaction(SIGUSR1, &sa, nullptr);
    return n;
}

inline void notify_hold(const std::string& record) {
    const char* path = std::getenv("GRAINCA_HOLD_NOTIFY");
    if (!path || !*path) return;
    const std::string tmp = std::string(path) + ".tmp";
    {
        std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
        f << record;
        if (!f.flush()) throw grainca::io::IoError(std::string("cannot write GRAINCA_HOLD_NOTIFY ") + path);
    }
    if (std::rename(tmp.c_str(), path) != 0)
        throw grainca::io::IoError(std::string("cannot write GRAINCA_HOLD_NOTIFY ") + path);
}

// The options of the run of output `out` (S: Sim, or Chan for a [flow] scene).
template <class S = Sim>
grainca::io::BasicRunOptions<S> run_options(const Options& a, Progress& progress, const std::string& out) {
    grainca::io::BasicRunOptions<S> opt;
    opt.threads = a.threads;
    opt.stop = &g_stop;
    opt.checkpoint_seconds = a.checkpoint_seconds;
    opt.progress = [&progress](const S& s) { progress(s); };
    opt.warn = [](const std::string& w) { std::cerr << "grainca: warning: " << one_line(w) << std::endl; };
    opt.hold_at_step = hold_at_step(out);
    opt.release = &g_release;
    opt.event = [&progress, json = a.json_progress](const std::string& name, const S& s) {
        if (progress.line) progress.line->event(name, s);
        if (name != "hold") return;
        notify_hold(ProgressLine::event_record(name, s));
        if (!json)
            std::cerr << "grainca: holding at step " << s.steps()
                      << " (GRAINCA_HOLD_AT_STEP): SIGUSR1 carries on, SIGINT or SIGTERM checkpoints and stops"
                      << std::endl;
    };
    return opt;
}

struct RunToEnd {
    std::string what;           // who is interrupted in the message: "" or "member m0001 "
    std::string continue_with;  // the command that carries on after an interruption
    // The command made the run directory: a scene that turns out impossible
    // mid-run (segregation too fast for dt, say) or a bad file then removes it,
    // so that a refused command changes nothing. One it found stays as it was.
    bool created_run_dir = false;
    // One line on stderr when the run completes (a sweep says one for all its members).
    bool summary = true;
};

// "grainca: wrote OUT.h5: t = 5 after 10000 steps (4.2 s, 2.4e+07 cell-updates/s);
// 12 crushes, ...": what a batch job's log keeps of a run that went well. Said unless
// --quiet, or --progress-format json (a program reads the file instead).
template <class Run>
void say_done(const Run& run, std::int64_t first_step, double seconds) {
    const auto& sim = run.simulation();
    const double cells = static_cast<double>(grainca::io::record_rows(sim.scene())) * static_cast<double>(sim.scene().lattice.nx);
    const double steps = static_cast<double>(sim.steps() - first_step);
    std::ostringstream os;
    os << "grainca: wrote " << run.output() << ": t = " << grainca::show_number(sim.time()) << " after " << sim.steps()
       << " steps";
    if (run.cycles()) os << ", " << sim.cycles_done() << " cycles";
    char buf[64];
    std::snprintf(buf, sizeof buf, " (%.3g s", seconds);
    os << buf;
    if (seconds > 0 && steps > 0) {
        std::snprintf(buf, sizeof buf, ", %.3g cell-updates/s", steps * cells / seconds);
        os << buf;
    }
    os << ")";
    const auto& counters = grainca::rule_registry().counters();
    const auto& values = sim.counters();
    std::string events;
    for (std::size_t k = 0; k < counters.size(); ++k)
        if (!counters[k].spec.per_step && grainca::counter_in_file(counters[k], sim.scene())) events += (events.empty() ? "" : ", ") + std::to_string(values[k]) + " " + counters[k].spec.words;
    if (!events.empty()) os << "; " << events;
    std::cerr << os.str() << std::endl;
}

// Runs to the end (exit_done) or to an interruption, after which a checkpoint is
// written (exit_interrupted); anything else is thrown, for failure_of to judge.
template <class Run>
int run_to_end(Run& run, Progress& progress, const Options& a, const RunToEnd& how) {
    namespace io = grainca::io;
    progress.line.emplace(a.show_progress(), run.end_step(), run.cycles(), a.json_progress);
    ProgressLine& line = *progress.line;
    auto undo = [&] {
        line.end();
        if (!how.created_run_dir) return;
        try {
            io::remove_flat_dir(run.run_dir());
        } catch (const io::IoError&) {
        }
    };
    io::RunResult r = io::RunResult::complete;
    const auto started = std::chrono::steady_clock::now();
    const std::int64_t first_step = run.simulation().steps();
    try {
        r = run.run();
    } catch (const grainca::SceneError&) {
        undo();
        throw;
    } catch (const io::FileError&) {
        undo();
        throw;
    } catch (...) {
        line.end();  // the error's line starts a line of its own
        throw;
    }
    line(run.simulation(), true);
    line.end();
    if (r == io::RunResult::interrupted) {
        std::cerr << "grainca: interrupted " << how.what << "at step " << run.simulation().steps() << " (t = "
                  << grainca::show_number(run.simulation().time())
                  << "); checkpoint written; continue with: " << how.continue_with << std::endl;
        return exit_interrupted;
    }
    if (how.summary && !a.quiet && !a.json_progress)
        say_done(run, first_step, std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count());
    return exit_done;
}

}  // namespace grainca::app
