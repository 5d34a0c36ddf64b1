// grainca run, resume, info and check.
#pragma once

#include "command_line.hpp"
#include "exit_codes.hpp"
#include "run_to_end.hpp"

#include <grainca/grainca.hpp>
#include <grainca/io/runner.hpp>

#include <iostream>
#include <optional>
#include <sstream>
#include <string>

namespace grainca::app {

inline int cmd_run(const Options& a) {
    namespace io = grainca::io;
    const std::string& out = a.output;
    const std::string dir = io::run_dir_of(out);
    const grainca::Scene scene = grainca::load_scene(a.file);
    if (!io::is_dir(io::parent_dir(out))) throw Usage("the directory of " + out + " does not exist");
    if (io::exists(out) && !a.force)
        throw Usage(out + " exists (use --force to replace it, or grainca resume " + out + " --end T to extend it)");
    if (io::exists(dir) && !a.force)
        throw Usage(dir + "/ holds an unfinished run (grainca resume " + out + " continues it; --force discards it)");
    if (io::exists(out) && io::is_dir(out)) throw Usage(out + " is a directory");

    if (a.force && io::is_dir(dir)) {
        // --force discards an unfinished run, never a live one: take its lock first
        // (refused, exit 2, while another grainca runs it) and hold it while removing.
        const io::DirLock held(dir);
        grainca::Simulation check(scene, std::nullopt, 1);  // a bad scene must not cost the old run
        io::remove_flat_dir(dir);
    }
    Progress progress;
    SimRun run = SimRun::start(scene, out, run_options(a, progress, out));
    return run_to_end(run, progress, a, {"", "grainca resume " + out, true});
}

inline int cmd_resume(const Options& a) {
    namespace io = grainca::io;
    const std::string& out = a.file;
    // A finished file resumed to a later --end gets a new run directory; if this
    // resume is then refused (exit 2), the directory goes and the finished file
    // stands as it was: a refused resume changes nothing.
    const bool from_finished = !io::is_dir(io::run_dir_of(out));
    Progress progress;
    SimRun run = SimRun::resume(out, a.end, run_options(a, progress, out));
    if (run.already_complete()) {
        std::cerr << "grainca: " << out << " is already complete (t = " << grainca::show_number(run.simulation().time())
                  << "); give --end T to run it further" << std::endl;
        return exit_done;
    }
    return run_to_end(run, progress, a, {"", "grainca resume " + out, from_finished});
}

inline void describe(std::ostream& os, const std::string& path, const grainca::io::RunFile& rf) {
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

inline int cmd_info(const Options& a) {
    namespace io = grainca::io;
    const std::string& p = a.file;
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

inline int cmd_check(const Options& a) {
    const grainca::Scene sc = grainca::load_scene(a.file);
    grainca::Simulation sim(sc, std::nullopt, 1);  // the checks that need the lattice
    std::cout << grainca::to_toml_text(sc);
    return exit_done;
}

}  // namespace grainca::app
