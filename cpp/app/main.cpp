// grainca: run a scene file to an HDF5 output file, with checkpoints and exact
// restart, and no Python in the loop. See `grainca --help`, README.md and docs/output.md.
#include <grainca/grainca.hpp>
#include <grainca/io/runner.hpp>
#include <grainca/io/sweep_index.hpp>
#ifdef GRAINCA_MPI
#include <grainca/mpi/distributed.hpp>
#endif

#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdlib>
#include <iostream>
#include <new>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

namespace {

// What `run` and `resume` drive: with MPI, rank 0's view of a lattice split over the ranks.
#ifdef GRAINCA_MPI
using Sim = grainca::mpi::Distributed;
#else
using Sim = grainca::Simulation;
#endif
using SimRun = grainca::io::BasicRun<Sim>;

// Exit codes (documented in --help, README.md and docs/output.md).
constexpr int exit_done = 0;         // the run reached its end; the output is complete
constexpr int exit_failure = 1;      // failed while running (I/O error, out of memory); the last checkpoint stands
constexpr int exit_bad_input = 2;    // bad command line, scene or file; nothing was written or changed
constexpr int exit_interrupted = 3;  // stopped by SIGINT or SIGTERM; a checkpoint was written: resume it

#ifdef GRAINCA_MPI
constexpr bool mpi_build = true;
#else
constexpr bool mpi_build = false;
#endif

volatile std::sig_atomic_t g_stop = 0;
extern "C" void on_signal(int) { g_stop = 1; }

const char* usage_lines = R"(usage:
  grainca run SCENE.toml -o OUT.h5 [--threads N] [--progress | --quiet] [--progress-format FMT] [--force] [--checkpoint-interval SECONDS]
  grainca resume OUT.h5 [--end T] [--threads N] [--progress | --quiet] [--progress-format FMT] [--checkpoint-interval SECONDS]
  grainca info OUT.h5
  grainca check SCENE.toml
  grainca sweep SWEEP.toml -o DIR [--threads N] [--progress | --quiet] [--plan | --index-only]
  grainca COMMAND --help | grainca --help | --version
)";

const char* usage_body = R"(
Runs a grainca scene (TOML, schema v1) and writes an HDF5 file (docs/output.md).

commands:
  run      run SCENE.toml to its end and write OUT.h5. While it runs, its state is
           in the directory OUT.h5.run/ (checkpoints, snapshots); OUT.h5 appears,
           complete, only when the run ends.
  resume   continue the run of OUT.h5 from its last checkpoint (OUT.h5.run/), or a
           finished OUT.h5 to a later --end. The result is bit-identical to a run
           that was never interrupted.
  info     print the scene, the progress and what the file (or run) holds.
  check    validate SCENE.toml as `run` would and print its canonical form.
  sweep    run the members of a sweep of scenes (docs/sweeps.md) that are not
           complete, one after the other, each as run (or resume) would, to
           DIR/<name>.h5; then write DIR/index.h5 over all of them. A member that
           fails is reported and the others run.

options:
  -o, --output OUT.h5        the output file (run); the output directory DIR (sweep)
  -t, --threads N            OpenMP threads (default: all); results do not depend on it
  -p, --progress             a progress line on stderr (default: only on a terminal)
  -q, --quiet                no progress line, even on a terminal
  --progress-format FMT      line (default): one updating line for people; json: one
                             JSON object per line on stderr, for programs (implies --progress)
  -f, --force                replace OUT.h5 and discard an unfinished OUT.h5.run/
  --end T                    resume: run to model time T instead of the scene's time.end
  --checkpoint-interval S    also checkpoint every S seconds of wall time (default 600; 0: never)
  --plan                     sweep: write the member scenes, print one JSON line per member, run nothing
  --index-only               sweep: only rewrite DIR/index.h5 from what DIR holds
  -h, --help                 this text (after a command: that command's help)
  -V, --version              the version

checkpoints are written every [output] checkpoint_every of model time, every
--checkpoint-interval seconds, and on SIGINT or SIGTERM.

exit codes:
  0  done: the run reached its end and OUT.h5 is complete
  1  failed while running (I/O error, out of memory); the last checkpoint stands
  2  bad input (command line, scene, or file); nothing was written or changed
  3  interrupted by SIGINT or SIGTERM; a checkpoint was written: grainca resume OUT.h5
  sweep: 1 if a member failed while running, else 2 if a member's scene is invalid
  or a file is in its way (the other members ran); 3: rerun the sweep to continue
)";

// `grainca COMMAND --help`: the command's usage line, what it does, and the options
// it takes, cut from the texts above so that each fact is written once.
std::string command_help(const std::string& command) {
    static const std::vector<std::pair<std::string, std::vector<std::string>>> takes = {
        {"run", {"-o,", "-t,", "-p,", "-q,", "--progress-format", "-f,", "--checkpoint-interval", "-h,"}},
        {"resume", {"--end", "-t,", "-p,", "-q,", "--progress-format", "--checkpoint-interval", "-h,"}},
        {"info", {"-h,"}},
        {"check", {"-h,"}},
        {"sweep", {"-o,", "-t,", "-p,", "-q,", "--plan", "--index-only", "-h,"}},
    };
    const std::vector<std::string>* opts = nullptr;
    for (const auto& t : takes)
        if (t.first == command) opts = &t.second;
    if (!opts) return "";
    auto lines_of = [](const std::string& text) {
        std::vector<std::string> out;
        std::istringstream is(text);
        for (std::string l; std::getline(is, l);) out.push_back(l);
        return out;
    };
    const auto usage = lines_of(usage_lines), body = lines_of(usage_body);
    std::ostringstream os;
    for (const auto& l : usage)
        if (l.rfind("  grainca " + command + " ", 0) == 0) os << "usage:\n" << l << "\n";
    // The command's paragraph under "commands:": its first line and the indented ones after it.
    bool in = false;
    os << "\n";
    for (const auto& l : body) {
        if (l.rfind("  " + command + " ", 0) == 0) in = true;
        else if (in && (l.size() < 11 || l.compare(0, 11, std::string(11, ' ')) != 0)) break;
        if (in) os << l << "\n";
    }
    os << "\noptions:\n";
    // An option's line and its continuation lines (indented past the option column).
    bool keep = false;
    for (const auto& l : body) {
        const bool option = l.rfind("  -", 0) == 0;
        const bool continuation = !option && l.size() > 29 && l.compare(0, 29, std::string(29, ' ')) == 0;
        if (option) {
            keep = false;
            for (const auto& o : *opts)
                if (l.compare(2, o.size(), o) == 0 && (l.size() == 2 + o.size() || l[2 + o.size()] == ' ')) keep = true;
        } else if (!continuation) keep = false;
        if (keep && (option || continuation)) os << l << "\n";
    }
    if (command == "run" || command == "resume" || command == "sweep") {
        in = false;
        for (const auto& l : body) {
            if (l == "exit codes:") in = true;
            if (command != "sweep" && l.rfind("  sweep:", 0) == 0) break;  // the sweep's own codes come last
            if (in) os << (l == "exit codes:" ? "\n" : "") << l << "\n";
        }
    }
    return os.str();
}
// Exit with status 2 and one line.
struct Usage : std::runtime_error {
    using std::runtime_error::runtime_error;
};

std::string one_line(std::string s) {
    for (char& c : s)
        if (c == '\n' || c == '\r') c = ' ';
    return s;
}

int fail(int code, const std::string& msg) {
    std::cerr << "grainca: error: " << one_line(msg) << std::endl;
    return code;
}

struct Args {
    std::string command;
    std::vector<std::string> positional;
    std::string output;
    int threads = 0;
    bool progress = false, quiet = false, force = false;
    bool json_progress = false;  // --progress-format json
    std::optional<double> end;
    double checkpoint_seconds = 600;
};

double parse_number(const std::string& opt, const std::string& v) {
    errno = 0;
    char* endp = nullptr;
    const double x = std::strtod(v.c_str(), &endp);
    if (v.empty() || *endp != '\0' || errno == ERANGE || !std::isfinite(x))
        throw Usage(opt + " needs a finite number (got \"" + v + "\")");
    return x;
}

Args parse_args(int argc, char** argv) {
    Args a;
    std::vector<std::string> v(argv + 1, argv + argc);
    for (std::size_t k = 0; k < v.size(); ++k) {
        const std::string& s = v[k];
        auto value = [&](const std::string& opt) -> std::string {
            if (k + 1 >= v.size()) throw Usage(opt + " needs a value");
            return v[++k];
        };
        if (s == "-o" || s == "--output") a.output = value(s);
        else if (s == "-t" || s == "--threads") {
            const std::string x = value(s);
            char* endp = nullptr;
            errno = 0;
            const long n = std::strtol(x.c_str(), &endp, 10);
            if (x.empty() || *endp != '\0' || errno == ERANGE || n < 1 || n > 4096)
                throw Usage("--threads needs a whole number from 1 to 4096 (got \"" + x + "\")");
            a.threads = static_cast<int>(n);
        } else if (s == "-p" || s == "--progress") a.progress = true;
        else if (s == "-q" || s == "--quiet") a.quiet = true;
        else if (s == "--progress-format" || s.rfind("--progress-format=", 0) == 0) {
            const std::string f = s == "--progress-format" ? value(s) : s.substr(std::string("--progress-format=").size());
            if (f != "line" && f != "json") throw Usage("--progress-format is line or json (got \"" + f + "\")");
            a.json_progress = f == "json";
        }
        else if (s == "-f" || s == "--force") a.force = true;
        else if (s == "--end") a.end = parse_number(s, value(s));
        else if (s == "--checkpoint-interval") {
            a.checkpoint_seconds = parse_number(s, value(s));
            if (a.checkpoint_seconds < 0) throw Usage("--checkpoint-interval must be >= 0 seconds");
        } else if (s == "--") {
            for (++k; k < v.size(); ++k) a.positional.push_back(v[k]);
        } else if (s.size() > 1 && s[0] == '-') throw Usage("unknown option " + s + " (see grainca --help)");
        else if (a.command.empty()) a.command = s;
        else a.positional.push_back(s);
    }
    return a;
}

// One updating line on stderr: step, model time, cell-updates per second, ETA.
// With --progress-format json, instead one JSON object per line at the same moments,
// for a program that draws its own progress (grainca.run in Python):
//   {"step": 120, "end_step": 1000, "time": 0.06, "cycles_done": 0, "cycles": null, "cells": 1000,
//    "segregation_substeps": 240}   (cumulative, docs/model.md "Sub-steps")
// end_step is null with [cycles]; cycles (the scene's count) is null without.
class ProgressLine {
  public:
    ProgressLine(bool on, std::int64_t end_step, bool cycles, bool json = false)
        : on_(on), end_(end_step), cycles_(cycles), json_(json) {}
    template <class S>
    void operator()(const S& sim, bool last = false) {
        if (!on_) return;
        const auto now = Clock::now();
        if (!started_) {
            started_ = true;
            t0_ = now;
            s0_ = sim.steps();
            sub0_ = sim.segregation_substeps();
        }
        if (!last && now < next_) return;
        next_ = now + std::chrono::milliseconds(500);
        const double el = std::chrono::duration<double>(now - t0_).count();
        const double steps = static_cast<double>(sim.steps() - s0_);
        const double cells = static_cast<double>(sim.scene().lattice.nz) * static_cast<double>(sim.scene().lattice.nx);
        if (json_) {
            std::ostringstream js;
            js.precision(17);
            js << "{\"step\": " << sim.steps() << ", \"end_step\": ";
            if (!cycles_ && end_ < INT64_MAX) js << end_;
            else js << "null";
            js << ", \"time\": " << sim.time() << ", \"cycles_done\": " << sim.cycles_done() << ", \"cycles\": ";
            if (cycles_) js << sim.scene().cycles->count;
            else js << "null";
            js << ", \"cells\": " << static_cast<long long>(cells)
               << ", \"segregation_substeps\": " << sim.segregation_substeps() << "}\n";
            std::cerr << js.str() << std::flush;
            return;
        }
        std::ostringstream os;
        os << "\rgrainca: step " << sim.steps();
        if (!cycles_ && end_ < INT64_MAX) os << "/" << end_;
        os << "  t " << grainca::show_number(sim.time());
        if (cycles_) os << "  cycle " << sim.cycles_done() << "/" << sim.scene().cycles->count;
        if (steps > 0 && sim.scene().template on<grainca::Segregation>()) {
            // Segregation sub-steps per step since the line started (1: no step was split).
            char sub[32];
            std::snprintf(sub, sizeof sub, "%.3g", static_cast<double>(sim.segregation_substeps() - sub0_) / steps);
            os << "  seg sub-steps " << sub << "/step";
        }
        if (el > 0 && steps > 0) {
            char rate[32];
            std::snprintf(rate, sizeof rate, "%.3g", steps * cells / el);
            os << "  " << rate << " cell-updates/s";
            if (!cycles_ && end_ < INT64_MAX) {
                const double eta = static_cast<double>(end_ - sim.steps()) * el / steps;
                const long e = static_cast<long>(eta + 0.5);
                char buf[32];
                std::snprintf(buf, sizeof buf, "%ld:%02ld:%02ld", e / 3600, (e / 60) % 60, e % 60);
                os << "  ETA " << buf;
            }
        }
        std::string line = os.str();
        if (line.size() < width_) line += std::string(width_ - line.size(), ' ');
        width_ = std::max(width_, line.size());
        std::cerr << line << std::flush;
        shown_ = true;
    }
    void end() {
        if (shown_) std::cerr << "\n" << std::flush;
        shown_ = false;
    }

  private:
    using Clock = std::chrono::steady_clock;
    bool on_;
    std::int64_t end_;
    bool cycles_, json_;
    bool started_ = false, shown_ = false;
    Clock::time_point t0_, next_;
    std::int64_t s0_ = 0;
    std::uint64_t sub0_ = 0;
    std::size_t width_ = 0;
};

void install_signals() {
    struct sigaction sa {};
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = SA_RESTART;  // the handler only sets a flag; let I/O carry on
    sigaction(SIGINT, &sa, nullptr);
    sigaction(SIGTERM, &sa, nullptr);
}

bool show_progress(const Args& a) { return !a.quiet && (a.progress || a.json_progress || ::isatty(2)); }

int drive(SimRun& run, const Args& a, ProgressLine& line, const std::string& out) {
    using grainca::io::RunResult;
    const RunResult r = run.run();
    line(run.simulation(), true);
    line.end();
    if (r == RunResult::interrupted) {
        std::cerr << "grainca: interrupted at step " << run.simulation().steps() << " (t = "
                  << grainca::show_number(run.simulation().time()) << "); checkpoint written; continue with: grainca resume "
                  << out << std::endl;
        return exit_interrupted;
    }
    (void)a;
    return exit_done;
}

grainca::io::BasicRunOptions<Sim> options(const Args& a, ProgressLine*& line_slot) {
    grainca::io::BasicRunOptions<Sim> opt;
    opt.threads = a.threads;
    opt.stop = &g_stop;
    opt.checkpoint_seconds = a.checkpoint_seconds;
    opt.progress = [&line_slot](const Sim& s) {
        if (line_slot) (*line_slot)(s);
    };
    opt.warn = [](const std::string& w) { std::cerr << "grainca: warning: " << one_line(w) << std::endl; };
    return opt;
}

std::string dirname_of(const std::string& p) { return grainca::io::parent_dir(p); }

int cmd_run(const Args& a) {
    namespace io = grainca::io;
    if (a.positional.size() != 1) throw Usage("run needs one scene file: grainca run SCENE.toml -o OUT.h5");
    if (a.output.empty()) throw Usage("run needs an output file: -o OUT.h5");
    if (a.end) throw Usage("--end is for resume; a new run goes to the scene's time.end");
    const std::string& out = a.output;
    const std::string dir = io::run_dir_of(out);
    const grainca::Scene scene = grainca::load_scene(a.positional[0]);
    if (!io::is_dir(dirname_of(out))) throw Usage("the directory of " + out + " does not exist");
    if (io::exists(out) && !a.force)
        throw Usage(out + " exists (use --force to replace it, or grainca resume " + out + " --end T to extend it)");
    if (io::exists(dir) && !a.force)
        throw Usage(dir + "/ holds an unfinished run (grainca resume " + out + " continues it; --force discards it)");
    if (io::exists(out) && io::is_dir(out)) throw Usage(out + " is a directory");

    ProgressLine* slot = nullptr;
    std::optional<SimRun> run;
    if (a.force && io::is_dir(dir)) {
        // --force discards an unfinished run, never a live one: take its lock first
        // (refused, exit 2, while another grainca runs it) and hold it while removing.
        const io::DirLock held(dir);
        grainca::Simulation check(scene, std::nullopt, 1);  // a bad scene must not cost the old run
        io::remove_flat_dir(dir);
    }
    run.emplace(SimRun::start(scene, out, options(a, slot)));
    ProgressLine line(show_progress(a), run->end_step(), run->cycles(), a.json_progress);
    slot = &line;
    try {
        return drive(*run, a, line, out);
    } catch (const grainca::SceneError&) {
        // The scene turned out impossible mid-run (e.g. segregation too fast for dt):
        // nothing of this run is worth resuming.
        line.end();
        try {
            io::remove_flat_dir(dir);
        } catch (const io::IoError&) {
        }
        throw;
    }
}

int cmd_resume(const Args& a) {
    namespace io = grainca::io;
    if (a.positional.size() != 1) throw Usage("resume needs one output file: grainca resume OUT.h5");
    if (!a.output.empty()) throw Usage("resume writes to the file it resumes; -o is for run");
    const std::string& out = a.positional[0];
    ProgressLine* slot = nullptr;
    // A finished file resumed to a later --end gets a new run directory; if this
    // resume is then refused (exit 2), the directory goes and the finished file
    // stands as it was: a refused resume changes nothing.
    const bool from_finished = !io::is_dir(io::run_dir_of(out));
    SimRun run = SimRun::resume(out, a.end, options(a, slot));
    if (run.already_complete()) {
        std::cerr << "grainca: " << out << " is already complete (t = " << grainca::show_number(run.simulation().time())
                  << "); give --end T to run it further" << std::endl;
        return exit_done;
    }
    ProgressLine line(show_progress(a), run.end_step(), run.cycles(), a.json_progress);
    slot = &line;
    auto roll_back = [&] {
        line.end();
        if (!from_finished) return;
        try {
            io::remove_flat_dir(run.run_dir());
        } catch (const io::IoError&) {
        }
    };
    try {
        return drive(run, a, line, out);
    } catch (const grainca::SceneError&) {
        roll_back();
        throw;
    } catch (const io::FileError&) {
        roll_back();
        throw;
    }
}

void describe(std::ostream& os, const std::string& path, const grainca::io::RunFile& rf) {
    const grainca::Scene& sc = rf.scene;
    const auto& se = rf.series;
    os << "file: " << path << " (grainca output format " << grainca::io::format_version << ", written by grainca "
       << rf.version << ")\n";
    os << "status: " << (rf.status == "complete" ? "complete" : "checkpoint (the run is not finished)") << "\n";
    os << "progress: step " << rf.progress.steps << ", t = " << grainca::show_number(rf.progress.steps * sc.time.dt);
    if (sc.time.end) os << " of time.end = " << grainca::show_number(*sc.time.end);
    if (sc.cycles) os << ", cycles " << rf.progress.cycles_done << " of " << sc.cycles->count;
    os << "\ncounters: ";
    for (std::size_t k = 0; k < grainca::rule_registry().counters().size(); ++k) {
        const grainca::CounterRef& c = grainca::rule_registry().counters()[k];
        os << (k ? ", " : "") << c.spec.words << " " << rf.progress.counters[k];
        if (c.spec.per_step && grainca::rule_registry().rules()[c.rule].on(sc) && rf.progress.steps > 0)
            os << " (" << grainca::show_number(static_cast<double>(rf.progress.counters[k]) / static_cast<double>(rf.progress.steps))
               << " per step)";
    }
    os << "\n";
    os << "lattice: " << sc.lattice.nz << " x " << sc.lattice.nx << " (z x x), seed " << sc.lattice.seed << "\n";
    os << "time series: " << se.size() << " records";
    if (se.size()) os << " from t = " << grainca::show_number(se.time.front()) << " to " << grainca::show_number(se.time.back());
    if (rf.record_every > 0) os << ", every " << rf.record_every << " steps";
    else os << ", one per cycle";
    os << "; mean_size(time, z), grading(time, z, size) on " << se.bins() << " size bins up to "
       << grainca::show_number(se.edges.back()) << "\n";
    os << "snapshots: " << rf.snapshot_time.size();
    if (!rf.snapshot_time.empty()) {
        os << " at t =";
        for (double t : rf.snapshot_time) os << " " << grainca::show_number(t);
    }
    if (rf.status != "complete" && !rf.snapshot_time.empty()) os << " (data in the run directory until the run ends)";
    os << "\nscene:\n" << rf.scene_text;
    if (!rf.scene_text.empty() && rf.scene_text.back() != '\n') os << "\n";
}

int cmd_info(const Args& a) {
    namespace io = grainca::io;
    if (a.positional.size() != 1) throw Usage("info needs one file: grainca info OUT.h5");
    const std::string& p = a.positional[0];
    const std::string dir = io::run_dir_of(p);
    std::ostringstream os;
    if (io::is_dir(dir)) {
        os << "run: " << dir << "/ holds an unfinished run; grainca resume " << p << " continues it\n";
        const std::string ck = dir + "/checkpoint.h5", prev = dir + "/checkpoint_prev.h5";
        if (io::exists(ck) || io::exists(prev)) {
            std::string which = ck;
            io::RunFile rf;
            try {
                rf = io::read_run_file(ck);
            } catch (const io::FileError& e) {
                if (!io::exists(prev)) throw;
                which = prev;
                try {
                    rf = io::read_run_file(prev);
                } catch (const io::FileError&) {
                    throw e;
                }
                os << "(" << ck << " cannot be read; showing the previous checkpoint)\n";
            }
            describe(os, which, rf);
        } else {
            os << "no checkpoint yet: resume starts again from step 0\n";
        }
        if (io::exists(p)) os << "(" << p << " exists too, from an earlier run; the unfinished run will replace it)\n";
    } else {
        describe(os, p, io::read_run_file(p));
    }
    std::cout << os.str() << std::flush;
    return exit_done;
}

int cmd_check(const Args& a) {
    if (a.positional.size() != 1) throw Usage("check needs one scene file: grainca check SCENE.toml");
    const grainca::Scene sc = grainca::load_scene(a.positional[0]);
    grainca::Simulation sim(sc, std::nullopt, 1);  // the checks that need the lattice
    std::cout << grainca::to_toml_text(sc);
    return exit_done;
}

// ---- grainca sweep (docs/sweeps.md) --------------------------------------------

struct SweepArgs {
    Args args;
    bool plan = false, index_only = false;
};

// The sweep command's own options (--plan, --index-only) taken out, the rest parsed
// as for every command; nullopt if the command is not sweep.
std::optional<SweepArgs> sweep_args(int argc, char** argv) {
    SweepArgs s;
    std::vector<char*> rest;
    for (int k = 0; k < argc; ++k) {
        const std::string v = argv[k];
        if (v == "--") {
            rest.insert(rest.end(), argv + k, argv + argc);
            break;
        }
        if (k > 0 && v == "--plan") s.plan = true;
        else if (k > 0 && v == "--index-only") s.index_only = true;
        else rest.push_back(argv[k]);
    }
    try {
        s.args = parse_args(static_cast<int>(rest.size()), rest.data());
    } catch (const Usage&) {
        return std::nullopt;  // main's own parse reports it
    }
    if (s.args.command != "sweep") return std::nullopt;
    return s;
}

// Runs the members that are not complete, one after the other, each exactly as
// `grainca run DIR/<name>.toml -o DIR/<name>.h5` (or `resume`, for an unfinished one)
// would; reports a failing member and goes on; then writes the index.
int cmd_sweep(const SweepArgs& s) {
    namespace io = grainca::io;
    const Args& a = s.args;
    if (a.positional.size() != 1) throw Usage("sweep needs one sweep file: grainca sweep SWEEP.toml -o DIR");
    if (a.output.empty()) throw Usage("sweep needs an output directory: -o DIR");
    if (a.end) throw Usage("--end is for resume; a sweep runs each member to its scene's time.end");
    if (a.force) throw Usage("a sweep never replaces a member's output (--force is for run); move the file away");
    if (s.plan && s.index_only) throw Usage("--plan and --index-only exclude each other");
    if (a.json_progress) throw Usage("--progress-format is for run and resume; a sweep shows its own progress line");
    install_signals();
    const std::string& file = a.positional[0];
    std::string dir = a.output;
    while (dir.size() > 1 && dir.back() == '/') dir.pop_back();
    const grainca::Sweep sw = grainca::load_sweep(file);
    if (s.index_only) {
        if (!io::is_dir(dir)) throw Usage(dir + " is not a directory: there is nothing to index");
        io::write_sweep_index(dir, sw);
        return exit_done;
    }
    if (!io::is_dir(dir)) {
        if (io::exists(dir)) throw Usage(dir + " exists and is not a directory");
        if (!io::is_dir(io::parent_dir(dir))) throw Usage("the directory of " + dir + " does not exist");
        if (::mkdir(dir.c_str(), 0777) != 0 && errno != EEXIST)
            throw io::IoError("cannot create " + dir + ": " + io::errno_text());
    }
    std::optional<io::DirLock> lock;
    if (!s.plan) lock.emplace(dir);  // one sweep at a time in DIR, before it changes anything there
    for (const auto& m : sw.members) io::write_member_scene(dir, m);
    if (s.plan) {
        for (const auto& m : sw.members) std::cout << io::plan_line(dir, sw, m, io::member_status(dir, m)) << "\n";
        std::cout << std::flush;
        return exit_done;
    }

    const bool talk = show_progress(a);
    bool failed = false, bad = false;
    std::size_t complete = 0;
    auto report = [&](const grainca::SweepMember& m, const std::string& msg) {
        std::cerr << "grainca: member " << m.name << " (" << sw.describe(m) << "): " << one_line(msg) << std::endl;
    };
    for (const auto& m : sw.members) {
        const io::MemberStatus st = io::member_status(dir, m);
        if (st.state == io::MemberState::complete) {
            ++complete;
            continue;
        }
        if (st.state == io::MemberState::invalid || st.state == io::MemberState::blocked) {
            report(m, st.error);
            bad = true;
            continue;
        }
        if (g_stop) {
            std::cerr << "grainca: interrupted before member " << m.name << "; continue with: grainca sweep " << file
                      << " -o " << a.output << std::endl;
            return exit_interrupted;
        }
        const std::string out = io::member_output_path(dir, m);
        const bool resuming = st.state == io::MemberState::to_resume;
        // Failures of this member: 2 for bad input (a scene impossible mid-run, a bad
        // checkpoint, a run another process holds), 1 for the environment (I/O, memory).
        auto fail_member = [&](const std::string& msg, bool input) {
            report(m, msg);
            io::record_member_error(dir, m, msg);
            (input ? bad : failed) = true;
        };
        try {
            io::clear_member_error(dir, m);  // tried again now: an earlier failure no longer holds
            ProgressLine* slot = nullptr;
            std::optional<SimRun> run;
            if (resuming) run.emplace(SimRun::resume(out, std::nullopt, options(a, slot)));
            else run.emplace(SimRun::start(*m.scene, out, options(a, slot)));
            if (talk) {
                std::cerr << "grainca: member " << m.name << " (" << sw.describe(m) << "): ";
                if (resuming)
                    std::cerr << "resuming at step " << run->simulation().steps() << " (t = "
                              << grainca::show_number(run->simulation().time()) << ")";
                else std::cerr << "running";
                std::cerr << std::endl;
            }
            ProgressLine line(talk, run->end_step(), run->cycles());
            slot = &line;
            io::RunResult r = io::RunResult::complete;
            try {
                r = run->run();
            } catch (const grainca::SceneError&) {
                line.end();  // impossible mid-run, as in run: nothing of it is worth resuming
                try {
                    io::remove_flat_dir(run->run_dir());
                } catch (const io::IoError&) {
                }
                throw;
            }
            line(run->simulation(), true);
            line.end();
            if (r == io::RunResult::interrupted) {
                std::cerr << "grainca: interrupted member " << m.name << " at step " << run->simulation().steps()
                          << " (t = " << grainca::show_number(run->simulation().time())
                          << "); checkpoint written; continue with: grainca sweep " << file << " -o " << a.output
                          << std::endl;
                return exit_interrupted;
            }
            ++complete;
        } catch (const grainca::SceneError& e) {
            fail_member(e.what(), true);
        } catch (const io::FileError& e) {
            fail_member(e.what(), true);
        } catch (const io::IoError& e) {
            fail_member(e.what(), false);
        } catch (const std::bad_alloc&) {
            fail_member("out of memory", false);
        } catch (const std::exception& e) {
            fail_member(e.what(), false);
        }
    }
    io::write_sweep_index(dir, sw);
    if (talk)
        std::cerr << "grainca: " << complete << " of " << sw.members.size() << " members complete; index "
                  << io::sweep_index_path(dir) << std::endl;
    return failed ? exit_failure : bad ? exit_bad_input : exit_done;
}

}  // namespace

int run_main(int argc, char** argv) {
    std::ios::sync_with_stdio(true);
    grainca::io::h5::quiet();
    try {
        for (int k = 1; k < argc; ++k) {
            const std::string s = argv[k];
            if (s == "--") break;
            if (s == "-h" || s == "--help" || (k == 1 && s == "help")) {
                const std::string command = k > 1 && argv[1][0] != '-' ? argv[1] : "";
                const std::string help = command_help(command);
                if (!command.empty() && help.empty()) throw Usage("unknown command \"" + command + "\" (see grainca --help)");
                std::cout << (help.empty() ? std::string(usage_lines) + usage_body : help);
                return exit_done;
            }
            if (s == "-V" || s == "--version") {
                std::cout << "grainca " << grainca::version() << " (scene schema v" << grainca::scene_schema_version
                          << ", output format " << grainca::io::format_version << ", "
                          << (grainca::have_openmp() ? "OpenMP" : "serial") << (mpi_build ? ", MPI" : "") << ", HDF5 " << H5_VERS_MAJOR << "."
                          << H5_VERS_MINOR << "." << H5_VERS_RELEASE << ")\n";
                return exit_done;
            }
        }
        if (const auto sweep = sweep_args(argc, argv)) return cmd_sweep(*sweep);
        const Args a = parse_args(argc, argv);
        if (a.command.empty()) throw Usage("no command (see grainca --help)");
        if (a.command == "run") return cmd_run(a);
        if (a.command == "resume") return cmd_resume(a);
        if (a.command == "info") return cmd_info(a);
        if (a.command == "check") return cmd_check(a);
        throw Usage("unknown command \"" + a.command + "\" (see grainca --help)");
    } catch (const Usage& e) {
        return fail(exit_bad_input, e.what());
    } catch (const grainca::SceneError& e) {
        return fail(exit_bad_input, e.what());
    } catch (const grainca::io::FileError& e) {
        return fail(exit_bad_input, e.what());
    } catch (const grainca::io::IoError& e) {
        return fail(exit_failure, e.what());
    } catch (const std::bad_alloc&) {
        return fail(exit_failure, "out of memory");
    } catch (const std::exception& e) {
        return fail(exit_failure, e.what());
    } catch (...) {
        return fail(exit_failure, "unknown failure");
    }
}

// With MPI, rank 0 is the program and the other ranks serve it (mpi/distributed.hpp).
// They ignore SIGINT and SIGTERM: rank 0 takes the signal, gathers a checkpoint from
// them, and then tells them to quit.
int main(int argc, char** argv) {
    install_signals();  // first: a SIGTERM from here on is a checkpoint and exit 3, never death
    // No HDF5 clean-up at exit: every file grainca writes is flushed and closed (or
    // abandoned, io/hdf5.hpp's WriteFile) before, and the library's own clean-up
    // crashes on a file whose write failed.
    H5dont_atexit();
#ifdef GRAINCA_MPI
    int provided = 0;
    MPI_Init_thread(&argc, &argv, MPI_THREAD_FUNNELED, &provided);
    int rank = 0;
    MPI_Comm_rank(MPI_COMM_WORLD, &rank);
    if (rank != 0) {
        std::signal(SIGINT, SIG_IGN);
        std::signal(SIGTERM, SIG_IGN);
        grainca::mpi::serve();
        MPI_Finalize();
        return exit_done;
    }
    const int code = run_main(argc, argv);
    // A failure while running may have left the others inside a collective call (rank
    // 0 ran out of memory gathering the lattice, say): abort them rather than risk a
    // hang. The error is printed and the last checkpoint stands, as without MPI.
    if (code == exit_failure) MPI_Abort(MPI_COMM_WORLD, exit_failure);
    grainca::mpi::send_quit();
    MPI_Finalize();
    return code;
#else
    return run_main(argc, argv);
#endif
}
