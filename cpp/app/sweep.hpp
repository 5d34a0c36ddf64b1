// grainca sweep (docs/sweeps.md): the members that are not complete, one after the
// other, each as `run` (or `resume`, for an unfinished one) would; then the index.
#pragma once

#include "command_line.hpp"
#include "commands.hpp"
#include "exit_codes.hpp"
#include "interruptible.hpp"
#include "run_to_end.hpp"

#include <grainca/grainca.hpp>
#include <grainca/io/runner.hpp>
#include <grainca/io/sweep_index.hpp>

#include <sys/stat.h>

#include <cerrno>
#include <exception>
#include <iostream>
#include <optional>
#include <string>

namespace grainca::app {

// A failing member is reported and the others run; the sweep's code sums them up.
inline int cmd_sweep(const Options& a) {
    namespace io = grainca::io;
    const std::string& file = a.file;
    std::string dir = a.output;
    while (dir.size() > 1 && dir.back() == '/') dir.pop_back();
    const grainca::Sweep sw = interruptible(file, [file] { return grainca::load_sweep(file); });
    io::check_member_stations(sw);  // one index holds them all: one station count
    if (a.index_only) {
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
    if (!a.plan) lock.emplace(dir);  // one sweep at a time in DIR, before it changes anything there
    for (const auto& m : sw.members) io::write_member_scene(dir, m);
    if (a.plan) {
        for (const auto& m : sw.members) std::cout << io::plan_line(dir, sw, m, io::member_status(dir, m)) << "\n";
        std::cout << std::flush;
        return exit_done;
    }

    const bool talk = a.show_progress();
    const std::string again = "grainca sweep " + file + " -o " + a.output;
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
            std::cerr << "grainca: interrupted before member " << m.name << "; continue with: " << again << std::endl;
            return exit_interrupted;
        }
        const std::string out = io::member_output_path(dir, m);
        const bool resuming = st.state == io::MemberState::to_resume;
        try {
            io::clear_member_error(dir, m);  // tried again now: an earlier failure no longer holds
            Progress progress;
            // A [flow] member runs as a channel of stations, as `grainca run` runs it.
            auto go = [&](auto&& run) {
                if (talk) {
                    std::cerr << "grainca: member " << m.name << " (" << sw.describe(m) << "): ";
                    if (resuming)
                        std::cerr << "resuming at step " << run.simulation().steps() << " (t = "
                                  << grainca::show_number(run.simulation().time()) << ")";
                    else std::cerr << "running";
                    std::cerr << std::endl;
                }
                return run_to_end(run, progress, a, {"member " + m.name + " ", again, !resuming, false});
            };
            int code;
            if (is_flow(*m.scene)) {
                code = resuming ? go(ChannelRun::resume(out, std::nullopt, run_options<Chan>(a, progress, out)))
                                : go(ChannelRun::start(*m.scene, out, run_options<Chan>(a, progress, out)));
            } else {
                code = resuming ? go(SimRun::resume(out, std::nullopt, run_options(a, progress, out)))
                                : go(SimRun::start(*m.scene, out, run_options(a, progress, out)));
            }
            if (code == exit_interrupted) return exit_interrupted;
            ++complete;
        } catch (...) {
            // Bad input (a scene impossible mid-run, a bad checkpoint, a run another
            // process holds) or the environment (I/O, memory), as for a run.
            const Failure f = failure_of(std::current_exception());
            report(m, f.message);
            io::record_member_error(dir, m, f.message);
            (f.bad_input() ? bad : failed) = true;
        }
    }
    io::write_sweep_index(dir, sw);
    if (!a.quiet)  // also when stderr is no terminal: a batch job's log keeps it
        std::cerr << "grainca: " << complete << " of " << sw.members.size() << " members complete; index "
                  << io::sweep_index_path(dir) << std::endl;
    return failed ? exit_failure : bad ? exit_bad_input : exit_done;
}

}  // namespace grainca::app
