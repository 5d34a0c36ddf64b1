// grainca run, resume, info and check.
#pragma once

#include "command_line.hpp"
#include "exit_codes.hpp"
#include "interruptible.hpp"
#include "run_to_end.hpp"

#include <grainca/grainca.hpp>
#include <grainca/io/runner.hpp>

#include <iostream>
#include <optional>
#include <sstream>
#include <string>

namespace grainca::app {

// A [flow] scene runs as a channel of stations (docs/flow.md): with MPI, its stations
// split over the ranks.
inline bool is_flow(const grainca::Scene& sc) { return grainca::io::file_stations(sc) > 0; }
// The scene of the run of output `out`, to choose the kind of run to resume: its run
// directory's scene.toml, or the finished file's; nothing if neither reads (resume then
// says what is wrong, as for any run).
inline std::optional<grainca::Scene> stored_scene_of(const std::string& out) {
    namespace io = grainca::io;
    try {
        const std::string dir = io::run_dir_of(out);
        if (io::is_dir(dir)) return grainca::load_stored_scene(dir + "/scene.toml");
        const io::h5::Handle f = io::open_run_file(out);
        return grainca::parse_stored_scene_text(io::h5::read_attr_string(f, "scene", out), out);
    } catch (const std::exception&) {
        return std::nullopt;
    }
}

inline int cmd_run(const Options& a) {
    namespace io = grainca::io;
    const std::string& out = a.output;
    const std::string dir = io::run_dir_of(out);
    const std::string file = a.file;
    const grainca::Scene scene = interruptible(file, [file] { return grainca::load_scene(file); });
    if (!io::is_dir(io::parent_dir(out))) throw Usage("the directory of " + out + " does not exist");
    // A directory is never replaced, --force or not: -o names the file (as DIR/NAME.h5).
    if (io::is_dir(out))
        throw Usage(out + " is a directory; -o names the output file, such as " + out + (out.back() == '/' ? "" : "/") +
                    "run.h5");
    if (io::exists(out) && !a.force)
        throw Usage(out + " exists (use --force to replace it, or grainca resume " + out + " --end T to extend it)");
    if (io::is_dir(dir) && !a.force) {
        const io::DirLock live(dir);  // refused, exit 2, while another grainca runs it
        throw Usage(dir + "/ holds an unfinished run (grainca resume " + out + " continues it; --force discards it)");
    }
    if (io::exists(dir) && !a.force) throw Usage(dir + " exists and is not a run directory");

    if (a.force && io::is_dir(dir)) {
        // --force discards an unfinished run, never a live one: take its lock first
        // (refused, exit 2, while another grainca runs it) and hold it while removing.
        const io::DirLock held(dir);
        // A bad scene must not cost the old run.
        if (is_flow(scene)) grainca::Channel check(scene, std::nullopt, 1);
        else grainca::Simulation check(scene, std::nullopt, 1);
        io::remove_flat_dir(dir);
    }
    Progress progress;
    if (is_flow(scene)) {
        auto opt = run_options<Chan>(a, progress, out);
        opt.replace = a.force;
        ChannelRun run = ChannelRun::start(scene, out, std::move(opt));
        return run_to_end(run, progress, a, {"", "grainca resume " + out, true});
    }
    auto opt = run_options(a, progress, out);
    opt.replace = a.force;
    SimRun run = SimRun::start(scene, out, std::move(opt));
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
    auto go = [&](auto run) {
        if (run.already_complete()) {
            std::cerr << "grainca: " << out << " is already complete (t = " << grainca::show_number(run.simulation().time())
                      << "); give --end T to run it further" << std::endl;
            return exit_done;
        }
        return run_to_end(run, progress, a, {"", "grainca resume " + out, from_finished});
    };
    const std::optional<grainca::Scene> stored = stored_scene_of(out);
    if (stored && is_flow(*stored)) {
        return go(ChannelRun::resume(out, a.end, run_options<Chan>(a, progress, out)));
    }
    return go(SimRun::resume(out, a.end, run_options(a, progress, out)));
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
    bool first_counter = true;
    for (std::size_t k = 0; k < grainca::rule_registry().counters().size(); ++k) {
        const grainca::CounterRef& c = grainca::rule_registry().counters()[k];
        if (!grainca::counter_in_file(c, sc)) continue;
        os << (first_counter ? "" : ", ") << c.spec.words << " " << rf.progress.counters[k];
        first_counter = false;
        if (c.spec.per_step && grainca::rule_registry().rules()[c.rule].on(sc) && rf.progress.steps > 0)
            os << " (" << grainca::show_number(static_cast<double>(rf.progress.counters[k]) / static_cast<double>(rf.progress.steps))
               << " per step)";
    }
    os << "\n";
    os << "lattice: " << sc.lattice.nz << " x " << sc.lattice.nx << " (z x x), seed " << sc.lattice.seed << "\n";
    const grainca::Index stations = grainca::io::file_stations(sc);
    if (stations > 0) {
        const grainca::FlowParams& fp = *sc.params<grainca::Advection>();
        std::int64_t out_cells = 0;
        for (std::int64_t x : rf.outflow_now) out_cells += x;
        os << "flow: " << stations << " stations " << grainca::show_number(fp.dx) << " apart (channel length "
           << grainca::show_number(static_cast<double>(stations) * fp.dx) << "); " << out_cells
           << " cells have left the last station; data have a station dimension before z, and "
              "outflow_grading(time, z, size), inflow_grading(time, z, size) count what left and entered\n";
    }
    os << "time series: " << se.size() << " records";
    if (se.size()) os << " from t = " << grainca::show_number(se.time.front()) << " to " << grainca::show_number(se.time.back());
    if (rf.record_every > 0) os << ", every " << rf.record_every << " steps";
    else os << ", one per cycle";
    os << (stations > 0 ? "; mean_size(time, station, z), grading(time, station, z, size) on "
                        : "; mean_size(time, z), grading(time, z, size) on ")
       << se.bins() << " size bins up to "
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

// info reads every byte of data the file holds (and, for an unfinished run, its
// snapshot files), each checked as a resume would check it: it exits 0 only on a file
// that resume and grainca.open would take whole. A damaged latest checkpoint is shown
// as resume would use it: the previous one, with resume's warning.
inline int cmd_info(const Options& a) {
    namespace io = grainca::io;
    const std::string& p = a.file;
    const std::string dir = io::run_dir_of(p);
    std::ostringstream os;
    if (io::is_dir(dir)) {
        os << "run: " << dir << "/ holds an unfinished run; grainca resume " << p << " continues it\n";
        const std::optional<io::LatestCheckpoint> ck = io::read_latest_checkpoint(dir, false);
        if (ck) {
            if (ck->warning) {
                std::cerr << "grainca: warning: " << one_line(*ck->warning) << std::endl;
                os << "(" << dir << "/checkpoint.h5 cannot be read; showing the previous checkpoint)\n";
            }
            io::check_snapshots(ck->path, ck->file);
            describe(os, ck->path, ck->file);
        } else {
            os << "no checkpoint yet: resume starts again from step 0\n";
        }
        if (io::exists(p)) os << "(" << p << " exists too, from an earlier run; the unfinished run will replace it)\n";
    } else if (io::is_continuum_file(io::open_run_file(p), p)) {
        const io::ContinuumHead h = io::read_continuum_head(p);
        os << "file: " << p << " (grainca output format " << grainca::io::format_version << ", written by grainca "
           << h.version << ")\n";
        os << "model: continuum (grainca.continuum.solve" << (h.form.empty() ? "" : ", form = " + h.form)
           << "; docs/continuum.md section 11): no cells, so no lattice, snapshots or events\n";
        os << "time series: " << h.time.size() << " records";
        if (!h.time.empty())
            os << " from t = " << grainca::show_number(h.time.front()) << " to " << grainca::show_number(h.time.back());
        if (h.stations > 0)
            os << "; mean_size(time, station, z) on " << h.stations << " stations of " << h.nz
               << " rows, grading(time, station, z, size), outflow_grading(time, z, size) and inflow_grading(time, z, "
                  "size) in expected cells on "
               << h.edges.size() << " size bins";
        else
            os << "; mean_size(time, z) on " << h.nz << " rows, grading(time, z, size) in expected cells on "
               << h.edges.size() << " size bins";
        if (!h.edges.empty()) os << " up to " << grainca::show_number(h.edges.back());
        os << "\nscene:\n" << h.scene_text;
        if (!h.scene_text.empty() && h.scene_text.back() != '\n') os << "\n";
    } else {
        const io::RunFile rf = io::read_run_file(p, false);
        io::check_snapshots(p, rf);
        describe(os, p, rf);
    }
    std::cout << os.str() << std::flush;
    return exit_done;
}

inline int cmd_check(const Options& a) {
    const std::string file = a.file;
    const grainca::Scene sc = interruptible(file, [file] { return grainca::load_scene(file); });
    // The checks that need the lattice (a [flow] scene's: every station's).
    if (is_flow(sc)) grainca::Channel ch(sc, std::nullopt, 1);
    else grainca::Simulation sim(sc, std::nullopt, 1);
    for (const std::string& note : grainca::schedule_notes(sc)) std::cerr << "grainca: note: " << note << "\n";
    std::cout << grainca::to_toml_text(sc);
    return exit_done;
}

}  // namespace grainca::app
