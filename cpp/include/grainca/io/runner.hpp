// A run of a scene to an output file, with records, snapshots, checkpoints and
// exact continuation. While it runs, its state is in the run directory OUT.run/:
//   scene.toml          the run's canonical scene (what every checkpoint must match)
//   checkpoint.h5       the latest checkpoint, a run file with status "checkpoint"
//   checkpoint_prev.h5  the one before it (a hard link kept when the next is switched in)
//   snapshot_NNNNNN.h5  snapshot k, written before any checkpoint that counts it
//   *.tmp               being written; never read
// The run directory is created whole (as OUT.run.tmp.HOST.PID/, locked, then renamed
// unless OUT.run/ exists: of two runs started at once, one gets it). When the run
// ends, OUT.part is written from the series, the lattice and the snapshots, renamed
// to OUT, and the run directory is renamed to OUT.run.done/ and removed.
//
// Exactness: every random draw is a function of (seed, step, ...) and the records,
// snapshots and checkpoints are taken at step boundaries fixed by the scene, so a run
// resumed from any checkpoint repeats the uninterrupted run bit for bit.
#pragma once

#include "durable.hpp"
#include "output.hpp"

#include <chrono>
#include <csignal>
#include <cstdio>
#include <optional>
#include <set>
#include <thread>

namespace grainca::io {

// Sim: Simulation, mpi::Distributed (rank 0 of a lattice split across ranks), Channel
// (a [flow] scene's stations: docs/flow.md) or mpi::DistributedChannel (rank 0 of
// stations split across ranks).
template <class Sim>
struct BasicRunOptions {
    int threads = 0;
    // Set (by a signal handler) to ask the run to stop: it writes a checkpoint and returns.
    const volatile std::sig_atomic_t* stop = nullptr;
    // Wall-clock seconds between checkpoints on top of the scene's checkpoint_every (0: none).
    double checkpoint_seconds = 0;
    // Seconds between observer calls (signal checks, progress).
    double observe_seconds = 0.1;
    // Called at every observer call and once at the end.
    std::function<void(const Sim&)> progress;
    // Called with a one-line warning (a checkpoint fell back to the previous one).
    std::function<void(const std::string&)> warn;
    // start: an output that exists, or that another run writes meanwhile, is replaced
    // when this run ends (--force); otherwise such an output refuses the start.
    bool replace = false;
    // Called after each checkpoint ("checkpoint") and snapshot ("snapshot") is in place,
    // and when a hold begins ("hold"): the moments a program watching the run waits for.
    std::function<void(const std::string& event, const Sim&)> event;
    // Testing and debugging: hold the run once, at this step (with [cycles]: after the
    // cycle that reaches it), until `release` is set or a stop is requested (then it
    // checkpoints and returns, as ever). Wall-clock checkpoints go on during the hold.
    // A test can then act on a run that is certainly in the middle, on any machine.
    std::optional<std::int64_t> hold_at_step;
    const volatile std::sig_atomic_t* release = nullptr;
};
using RunOptions = BasicRunOptions<Simulation>;

enum class RunResult { complete, interrupted };

inline std::string run_dir_of(const std::string& out) { return out + ".run"; }

template <class Sim>
class BasicRun {
  public:
    // A new run of `scene` to `out`. Checks the scene completely (by building the
    // simulation) before it creates anything; then creates the run directory.
    static BasicRun start(const Scene& scene, const std::string& out, BasicRunOptions<Sim> opt) {
        BasicRun r(out, std::move(opt));
        r.begin(scene, nullptr);
        remove_flat_dir(r.dir_ + ".done");
        r.lock_ = create_dir_durably(r.dir_, [&](const std::string& d) { write_text_durably(d + "/scene.toml", r.state_.scene_text); });
        // Another run of this output may have finished (its OUT in place, its run
        // directory gone) between the caller's look and this run's directory.
        if (!r.opt_.replace && exists(out)) {
            r.lock_.release();
            remove_flat_dir(r.dir_);
            throw FileError(out + " was written meanwhile by another grainca process");
        }
        return r;
    }

    // Continues the run of `out`: from its run directory if there is one, else from a
    // finished file (which needs a later `end`). Reads and checks everything before
    // it changes anything.
    static BasicRun resume(const std::string& out, std::optional<double> end, BasicRunOptions<Sim> opt) {
        BasicRun r(out, std::move(opt));
        if (is_dir(r.dir_)) r.resume_dir(end);
        else r.resume_finished(end);
        return r;
    }

    const Sim& simulation() const { return *sim_; }
    std::int64_t end_step() const { return end_step_; }
    bool cycles() const { return state_.scene.cycles.has_value(); }
    const std::string& output() const { return out_; }
    const std::string& run_dir() const { return dir_; }
    bool already_complete() const { return already_complete_; }

    // Runs to the end (then writes the output and removes the run directory) or
    // until a stop is requested (then writes a checkpoint).
    RunResult run() {
        if (already_complete_) return RunResult::complete;
        Sim& sim = *sim_;
        wall_next_ = wall_next();
        if (state_.series.size() == 0) take_events(0);
        const bool done = cycles() ? run_cycles_mode(sim) : run_steps_mode(sim);
        if (opt_.progress) opt_.progress(sim);
        if (!done) {
            checkpoint(sim);
            return RunResult::interrupted;
        }
        finish();
        return RunResult::complete;
    }

    // Writes a checkpoint of the current state (write aside, then switch).
    void checkpoint(const Sim& sim) {
        const std::string ck = dir_ + "/checkpoint.h5", prev = dir_ + "/checkpoint_prev.h5", tmp = ck + ".tmp";
        RunFile& st = state_;
        st.status = "checkpoint";
        take_state(st, sim);
        try {
            write_run_file(tmp, st, rows_of(sim));
            // Read back and checked (checksums, attributes against the data, every value
            // against what was meant) before it may replace the previous checkpoint.
            check_written_run_file(tmp, st);
            fsync_path(tmp, false);
        } catch (const FileError& e) {
            std::remove(tmp.c_str());
            throw IoError(std::string("the checkpoint just written does not read back: ") + e.what());
        } catch (...) {
            std::remove(tmp.c_str());  // frees the space; the previous checkpoint stands
            throw;
        }
        if (exists(ck)) {
            remove_if_exists(prev);
            if (::link(ck.c_str(), prev.c_str()) != 0 && std::rename(ck.c_str(), prev.c_str()) != 0)
                throw IoError("cannot keep the previous checkpoint as " + prev + ": " + errno_text());
        }
        if (std::rename(tmp.c_str(), ck.c_str()) != 0)
            throw IoError("cannot rename " + tmp + " to " + ck + ": " + errno_text());
        fsync_path(dir_, true);
        last_checkpoint_step_ = sim.steps();
        ++checkpoints_written_;
        if (opt_.event) opt_.event("checkpoint", sim);
    }

    int checkpoints_written() const { return checkpoints_written_; }

  private:
    using Clock = std::chrono::steady_clock;
    // A Simulation (and a Channel) holds the whole lattice; a split one
    // (mpi::Distributed, mpi::DistributedChannel) reads and writes it a block at a time
    // and never holds it whole.
    static constexpr bool whole_lattice = std::is_same_v<Sim, Simulation> || std::is_same_v<Sim, Channel>;

    BasicRun(std::string out, BasicRunOptions<Sim> opt) : out_(std::move(out)), dir_(run_dir_of(out_)), opt_(std::move(opt)) {}

  public:
    BasicRun(BasicRun&&) = default;
    BasicRun& operator=(BasicRun&&) = default;

  private:

    // The next wall-clock checkpoint (never, without --checkpoint-interval).
    Clock::time_point wall_next() const {
        if (!(opt_.checkpoint_seconds > 0)) return Clock::time_point::max();
        const double s = std::min(opt_.checkpoint_seconds, 1e9);
        return Clock::now() + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
    }
    bool stop_requested() const { return opt_.stop && *opt_.stop; }

    bool hold_due(std::int64_t step) const { return !held_ && opt_.hold_at_step && step >= *opt_.hold_at_step; }
    // The hold (BasicRunOptions::hold_at_step). Returns false when a stop ends it.
    bool hold(const Sim& sim) {
        held_ = true;
        if (opt_.event) opt_.event("hold", sim);
        const auto observe = observer();
        while (!(opt_.release && *opt_.release)) {
            if (!observe(sim)) return false;
            std::this_thread::sleep_for(std::chrono::milliseconds(10));  // a signal cuts it short
        }
        return true;
    }

    // Sets up the simulation and the schedule for `scene` (time.end already final).
    // With a checkpoint, restores its state and carries on its series (moved from it).
    void begin(const Scene& scene, RunFile* from) {
        state_.scene = scene;
        state_.scene_text = to_toml_text(scene);
        snapshot_scene_ = snapshot_scene(scene);
        snapshot_scene_text_ = to_toml_text(snapshot_scene_);
        if (from && scene.initial.kind == InitialKind::array) {
            Lattice l = from->lattice;  // a split run read the file without it
            if (l.size() == 0) run_lattice(from_path_, scene.lattice.nz, scene.lattice.nx).read_all(l);
            sim_.emplace(scene, std::move(l), opt_.threads);
        } else {
            sim_.emplace(scene, std::nullopt, opt_.threads);
        }
        const Sim& sim = *sim_;
        end_step_ = scene.time.end ? sim.step_at(*scene.time.end) : INT64_MAX;
        if (from) {
            restore_from(*sim_, *from, from_path_);
            state_.series = std::move(from->series);
            state_.record_every = from->record_every;
            state_.snapshot_time = std::move(from->snapshot_time);
            state_.snapshot_step = std::move(from->snapshot_step);
            if (!cycles() && state_.record_every < 1) throw FileError(from_path_ + ": record_every_steps must be >= 1");
        } else {
            double top = max_size(sim);
            if constexpr (is_channel_v<Sim>) top = std::max(top, inflow_largest(*scene.template params<Advection>(), scene));
            state_.series.edges = grading_edges(top);
            if constexpr (is_channel_v<Sim>) sim_->tally(state_.series.edges);
            if (cycles()) state_.record_every = 0;
            else if (scene.output.every) state_.record_every = std::max<std::int64_t>(1, sim.step_at(*scene.output.every));
            else state_.record_every = std::max<std::int64_t>(1, end_step_ / 100);
        }
        warn_series_size();
        state_.series.reserve(static_cast<std::size_t>(std::min(expected_records(), 0x1p40)), record_rows(scene),
                              file_stations(scene) > 0 ? scene.lattice.nz : 0);
        std::set<std::int64_t> snaps;
        for (double t : scene.output.snapshots) {
            const std::int64_t n = sim.step_at(t);
            if (n <= end_step_) snaps.insert(n);
        }
        snapshot_schedule_.assign(snaps.begin(), snaps.end());
        if (scene.output.checkpoint_every)
            checkpoint_every_ = std::max<std::int64_t>(1, sim.step_at(*scene.output.checkpoint_every));
        last_checkpoint_step_ = sim.steps();
    }

    // The records the run will hold at its end (one more after each resume --end).
    double expected_records() const {
        const Scene& sc = state_.scene;
        const double scheduled = cycles() ? static_cast<double>(sc.cycles->count) + 2
                                          : static_cast<double>(end_step_) / static_cast<double>(state_.record_every) + 2;
        return std::max(scheduled, static_cast<double>(state_.series.size()) + 2);
    }
    // The series is kept in memory until the run ends (and then written whole), at
    // Series::record_bytes a record: a schedule of records that needs more than 1 GiB
    // is most likely a mistake ([output] every = dt on a long run), so it is said
    // before the run starts.
    void warn_series_size() const {
        const double records = expected_records();
        const Scene& sc = state_.scene;
        const double bytes = records * state_.series.record_bytes(record_rows(sc), file_stations(sc) > 0 ? sc.lattice.nz : 0);
        if (bytes > 0x1p30 && opt_.warn) {
            char buf[160];
            std::snprintf(buf, sizeof buf, "%.0f records of %.3g MB each: the series will take %.3g GB of memory (and of the output)",
                          records, bytes / records / 1e6, bytes / 1e9);
            opt_.warn(std::string(cycles() ? "[cycles] count" : "[output] every") + " gives " + buf);
        }
    }

    // Reads a checkpoint, falling back to the previous one (with a warning) whatever
    // is wrong with the latest; nullopt when the run directory holds none (the run was
    // stopped before its first).
    std::optional<RunFile> read_checkpoint() {
        std::optional<LatestCheckpoint> ck = read_latest_checkpoint(dir_, whole_lattice);
        if (!ck) return std::nullopt;
        if (ck->warning && opt_.warn) opt_.warn(*ck->warning);
        latest_damaged_ = ck->warning.has_value();
        from_path_ = ck->path;
        return std::move(ck->file);
    }

    void resume_dir(std::optional<double> end) {
        lock_ = DirLock(dir_);
        const std::string scene_path = dir_ + "/scene.toml";
        if (!exists(scene_path)) throw FileError(dir_ + ": not a grainca run directory (no scene.toml)");
        Scene run_scene;
        try {
            run_scene = load_stored_scene(scene_path);
        } catch (const SceneError& e) {
            throw FileError(scene_path + ": " + e.what());
        }
        std::optional<RunFile> ck = read_checkpoint();
        if (ck) {
            const std::string diff = scene_difference(run_scene, ck->scene);
            if (!diff.empty())
                throw FileError(from_path_ + " is from another scene than " + scene_path + " (" + diff + " differs)");
        }
        Scene sc = with_end(run_scene, end);
        begin(sc, ck ? &*ck : nullptr);
        check_end(end);
        // Snapshots the checkpoint counts must be there and of this run; later ones are redone.
        const std::size_t keep = state_.snapshot_time.size();
        for (std::size_t k = 0; k < keep; ++k)
            open_snapshot_file(snapshot_path(k), snapshot_scene_, state_.snapshot_step[k]).check_all();
        // Everything is read and checked: from here on the run directory changes. A
        // damaged latest checkpoint goes, so that the next checkpoint never keeps it
        // as the previous one.
        if (latest_damaged_) remove_if_exists(dir_ + "/checkpoint.h5");
        for (const std::string& n : list_dir(dir_)) {
            const std::optional<std::size_t> snap = snapshot_file_index(n);
            const bool stale_snapshot = snap && *snap >= keep;
            const bool tmp = n.size() > 4 && n.compare(n.size() - 4, 4, ".tmp") == 0;
            if (stale_snapshot || tmp) remove_if_exists(dir_ + "/" + n);
        }
        if (end) write_text_durably(scene_path, state_.scene_text);
    }

    void resume_finished(std::optional<double> end) {
        if (!exists(out_)) throw FileError("nothing to resume: neither " + out_ + " nor " + dir_ + "/ exists");
        RunFile rf = read_run_file(out_, whole_lattice);
        from_path_ = out_;
        if (rf.status != "complete")
            throw FileError(out_ + " is a checkpoint; resume the output path of its run (the name before .run/)");
        Scene sc = with_end(rf.scene, end);
        begin(sc, &rf);
        check_end(end);
        if (!end || finished_now()) {
            already_complete_ = true;
            return;
        }
        // Carry the finished file's snapshots into a new run directory, then run on.
        remove_flat_dir(dir_ + ".done");
        lock_ = create_dir_durably(dir_, [&](const std::string& d) {
            write_text_durably(d + "/scene.toml", state_.scene_text);
            for (std::size_t k = 0; k < state_.snapshot_time.size(); ++k) {
                const LatticeReader snap = finished_snapshot(out_, k, lattice_shape(sc));
                const std::string p = d + "/" + snapshot_file_name(k);
                write_snapshot_file(p + ".tmp", snapshot_scene_text_, state_.snapshot_step[k], state_.snapshot_time[k],
                                    lattice_shape(sc), snap.rows());
                publish(p + ".tmp", p);
            }
        });
    }

    bool finished_now() {
        if (cycles()) return sim_->finished();
        return !state_.series.step.empty() && state_.series.step.back() >= end_step_;
    }

    // The scene with a new time.end, checked by the scene parser like any other; the
    // new end must be a whole number of steps (the rest is the stored scene's, which
    // keeps the rules of the version that wrote it).
    static Scene with_end(const Scene& sc, std::optional<double> end) {
        if (!end) return sc;
        Scene out = sc;
        out.time.end = *end;
        try {
            out = parse_stored_scene_text(to_toml_text(out), "--end");
            Scene only_end;
            only_end.time = out.time;
            check_whole_steps(only_end);
            return out;
        } catch (const SceneError& e) {
            throw SceneError(std::string("--end: ") + e.what());
        }
    }
    void check_end(std::optional<double> end) const {
        const Sim& sim = *sim_;
        const std::int64_t last = state_.series.size() ? state_.series.step.back() : 0;
        if (end && end_step_ < std::max(sim.steps(), last))
            throw SceneError("--end " + show_number(*end) + " is before the state to resume from (t = " +
                             show_number(static_cast<double>(std::max(sim.steps(), last)) * sim.scene().time.dt) + ")");
    }

    std::string snapshot_path(std::size_t k) const { return dir_ + "/" + snapshot_file_name(k); }

    // The next record after the last one (step 0 first): every record_every steps, and the end.
    std::int64_t next_record_step() const {
        const Series& se = state_.series;
        if (se.size() == 0) return 0;
        const std::int64_t last = se.step.back();
        const std::int64_t e = state_.record_every;
        const std::int64_t next = (last / e + 1) * e;
        return std::min(next, end_step_);
    }
    std::int64_t next_snapshot_step() const {
        const std::int64_t last = state_.snapshot_step.empty() ? -1 : state_.snapshot_step.back();
        auto it = std::upper_bound(snapshot_schedule_.begin(), snapshot_schedule_.end(), last);
        return it == snapshot_schedule_.end() ? INT64_MAX : *it;
    }

    // Records and snapshots due at schedule step `at`.
    void take_events(std::int64_t at) {
        const Sim& sim = *sim_;
        if (cycles() ? (state_.series.size() == 0 || state_.series.step.back() != at || state_.series.cycle.back() != sim.cycles_done())
                     : next_record_step() == at && (state_.series.size() == 0 || state_.series.step.back() < at))
            state_.series.record(sim, at);
        if (next_snapshot_step() <= at) take_snapshot(sim, at);
    }

    void take_snapshot(const Sim& sim, std::int64_t at) {
        const std::size_t k = state_.snapshot_time.size();
        const double t = static_cast<double>(at) * sim.scene().time.dt;
        const std::string p = snapshot_path(k);
        try {
            write_snapshot_file(p + ".tmp", snapshot_scene_text_, at, t, lattice_shape(sim.scene()), rows_of(sim));
            open_snapshot_file(p + ".tmp", snapshot_scene_, at).check_all();
            publish(p + ".tmp", p);
        } catch (const FileError& e) {
            std::remove((p + ".tmp").c_str());
            throw IoError(std::string("the snapshot just written does not read back: ") + e.what());
        } catch (...) {
            std::remove((p + ".tmp").c_str());
            throw;
        }
        state_.snapshot_time.push_back(t);
        state_.snapshot_step.push_back(at);
        if (opt_.event) opt_.event("snapshot", sim);
    }

    typename Sim::Observer observer() {
        return [this](const Sim& sim) {
            if (opt_.progress) opt_.progress(sim);
            if (stop_requested()) return false;
            const auto now = Clock::now();
            const bool wall = now >= wall_next_;
            const bool model = cycles() && checkpoint_every_ > 0 && sim.steps() >= last_checkpoint_step_ + checkpoint_every_;
            if ((wall || model) && sim.steps() != last_checkpoint_step_) {
                checkpoint(sim);
                wall_next_ = wall_next();
            }
            return true;
        };
    }

    // Time-driven scenes: step to each event (record, snapshot, checkpoint, end) in turn.
    // Returns true at the end, false when stopped.
    bool run_steps_mode(Sim& sim) {
        const auto observe = observer();
        bool frozen = false;  // absorbing: the state no longer changes; the schedule goes on
        while (true) {
            if (stop_requested()) return false;
            std::int64_t target = std::min({next_record_step(), next_snapshot_step(), end_step_});
            if (!frozen && checkpoint_every_ > 0)
                target = std::min(target, (sim.steps() / checkpoint_every_ + 1) * checkpoint_every_);
            if (!held_ && opt_.hold_at_step && *opt_.hold_at_step >= sim.steps()) target = std::min(target, *opt_.hold_at_step);
            if (!frozen && sim.steps() < target) {
                sim.run_to_step(target, observe, opt_.observe_seconds);
                if (stop_requested()) return false;
                if (sim.steps() < target) frozen = true;
            }
            const std::int64_t at = frozen ? target : sim.steps();
            if (at != target) continue;
            take_events(at);
            if (at >= end_step_) return true;
            if (!frozen && checkpoint_every_ > 0 && at % checkpoint_every_ == 0 && at != last_checkpoint_step_)
                checkpoint(sim);
            if (hold_due(at) && !hold(sim)) return false;
        }
    }

    // Cycles of crushing: one record after every cycle; snapshots at the first record
    // at or after their time. Returns true at the end, false when stopped.
    bool run_cycles_mode(Sim& sim) {
        const auto observe = observer();
        while (true) {
            if (stop_requested()) return false;
            // A checkpoint may have been taken just after a cycle ended, before its record.
            if (state_.series.cycle.back() < sim.cycles_done()) take_events(sim.steps());
            if (sim.finished()) break;
            const std::int64_t before = sim.cycles_done();
            sim.run_cycles(1, observe);
            if (stop_requested()) return false;
            if (sim.cycles_done() > before) take_events(sim.steps());
            else break;  // time.end reached inside a cycle
            if (hold_due(sim.steps()) && !hold(sim)) return false;
        }
        const Series& se = state_.series;
        if (se.step.back() != sim.steps() || se.cycle.back() != sim.cycles_done()) take_events(sim.steps());
        return true;
    }

    void finish() {
        const Sim& sim = *sim_;
        RunFile& st = state_;
        st.status = "complete";
        take_state(st, sim);
        const std::string part = out_ + ".part";
        try {
            write_run_file(part, st, rows_of(sim), [&](std::size_t k) {
                return open_snapshot_file(snapshot_path(k), snapshot_scene_, st.snapshot_step[k]);
            });
            try {
                check_written_run_file(part, st);
                check_snapshots(part, st);
            } catch (const FileError& e) {
                throw IoError(std::string("the output just written does not read back: ") + e.what());
            }
            publish(part, out_);
        } catch (...) {
            std::remove(part.c_str());  // never leave a partial output; the run directory stays
            throw;
        }
        // OUT is whole; retire the run directory in one rename, so that a crash from
        // here on leaves either the whole run directory or none (OUT.run.done is junk
        // that the next run or resume removes).
        const std::string done = dir_ + ".done";
        lock_.release();
        remove_flat_dir(done);
        if (std::rename(dir_.c_str(), done.c_str()) != 0)
            throw IoError("cannot rename " + dir_ + " to " + done + ": " + errno_text());
        fsync_path(parent_dir(out_), true);
        remove_flat_dir(done);
    }

    std::string out_, dir_;
    DirLock lock_;
    BasicRunOptions<Sim> opt_;
    RunFile state_;
    Scene snapshot_scene_;             // what each snapshot file is checked against
    std::string snapshot_scene_text_;  // and carries
    bool latest_damaged_ = false;      // resumed from checkpoint_prev.h5: checkpoint.h5 is bad
    std::optional<Sim> sim_;
    std::int64_t end_step_ = 0;
    std::vector<std::int64_t> snapshot_schedule_;
    std::int64_t checkpoint_every_ = 0;
    std::int64_t last_checkpoint_step_ = 0;
    int checkpoints_written_ = 0;
    Clock::time_point wall_next_;
    bool already_complete_ = false;
    bool held_ = false;
    std::string from_path_;
};

using Run = BasicRun<Simulation>;

}  // namespace grainca::io
