// The checks of a run file's content against itself (attributes, series, lattice).
// No HDF5: grainca._core exposes check_consistency to grainca.io, so the executable
// and Python check a file alike, with one implementation.
#pragma once

#include "../flow/advection.hpp"
#include "../rules.hpp"
#include "../scene.hpp"
#include "errors.hpp"
#include "series.hpp"

#include <algorithm>
#include <string>
#include <vector>

namespace grainca::io {

// A channel's tallies (docs/flow.md): at each record, the outflow and the inflow have
// each moved exactly C_i(n) cells of row i (the flow schedule, a function of the step),
// they never decrease, the state's (lattice_*_grading) are between the last record's and
// the schedule's at the lattice's step; and without comminution (sizes never change)
// volume balances bin by bin: the cells of every station plus the outflow are the
// first record's plus the inflow.
inline void check_flow_tallies(const RunFile& rf, const std::string& path) {
    const Series& se = rf.series;
    const Scene& sc = rf.scene;
    const std::size_t nt = se.size(), nz = static_cast<std::size_t>(sc.lattice.nz), nb = se.bins();
    const std::size_t rows = static_cast<std::size_t>(record_rows(sc));
    auto bad = [&](const std::string& what) { throw FileError(path + ": " + what + " (the file is damaged or was edited)"); };
    const std::size_t per = nz * nb;
    if (se.outflow_grading.size() != nt * per || se.inflow_grading.size() != nt * per || rf.outflow_now.size() != per ||
        rf.inflow_now.size() != per)
        bad("the outflow and inflow tallies do not fit the series");
    const FlowParams& fp = *sc.params<Advection>();
    const std::vector<FlowSchedule> schedule = flow_schedule(fp, sc);
    auto check_counts = [&](const std::int64_t* t, std::int64_t step, const std::string& what) {
        for (std::size_t i = 0; i < nz; ++i) {
            std::int64_t cells = 0;
            for (std::size_t b = 0; b < nb; ++b) cells += t[i * nb + b];
            if (cells != schedule[i].crossed_by(static_cast<std::uint64_t>(step)))
                bad(what + " does not count the cells the flow moves by its step in row " + std::to_string(i));
        }
    };
    bool comminution = false;
    for (const RuleEntry& e : rule_registry().rules())
        if (std::string(e.table) == "comminution" && sc.has(e.table) && e.on(sc)) comminution = true;
    for (std::size_t k = 0; k < nt; ++k) {
        const std::int64_t* out = se.outflow_grading.data() + k * per;
        const std::int64_t* in = se.inflow_grading.data() + k * per;
        check_counts(out, se.step[k], "/outflow_grading of record " + std::to_string(k));
        check_counts(in, se.step[k], "/inflow_grading of record " + std::to_string(k));
        for (std::size_t x = 0; k > 0 && x < per; ++x)
            if (out[x] < out[x - per] || in[x] < in[x - per]) bad("a tally of the outflow or inflow decreases at record " + std::to_string(k));
        if (comminution) continue;
        for (std::size_t b = 0; b < nb; ++b) {
            std::int64_t now = 0, before = 0;
            for (std::size_t i = 0; i < rows; ++i) {
                now += se.grading[(k * rows + i) * nb + b];
                before += se.grading[i * nb + b];
            }
            for (std::size_t i = 0; i < nz; ++i) {
                now += out[i * nb + b] - se.outflow_grading[i * nb + b];
                before += in[i * nb + b] - se.inflow_grading[i * nb + b];
            }
            if (now != before) bad("volume does not balance in size bin " + std::to_string(b) + " at record " + std::to_string(k));
        }
    }
    check_counts(rf.outflow_now.data(), rf.progress.steps, "/lattice_outflow_grading");
    check_counts(rf.inflow_now.data(), rf.progress.steps, "/lattice_inflow_grading");
}

// The attributes against the data, and the series against itself: what a damaged
// or edited file cannot keep true. `mean` and `grad` are the row means and grading
// of /lattice. Every record's grading counts nx cells per row; a record's time is
// its step * dt; counters never decrease; the lattice's progress (steps, counters)
// is the last record's when that record is at or after it (a state that no longer
// changes), else it lies between the last record and the next one due.
inline void check_consistency(const RunFile& rf, const std::vector<double>& mean, const std::vector<std::int64_t>& grad,
                              const std::string& path) {
    const Series& se = rf.series;
    const Scene& sc = rf.scene;
    const std::size_t nt = se.size(), nz = static_cast<std::size_t>(record_rows(sc)), nb = se.bins();
    auto bad = [&](const std::string& what) { throw FileError(path + ": " + what + " (the file is damaged or was edited)"); };
    if (nt < 1) bad("the time series is empty");
    for (std::size_t k = 0; k < nt; ++k) {
        if (k > 0 && se.step[k] < se.step[k - 1]) bad("/step decreases at record " + std::to_string(k));
        if (se.time[k] != static_cast<double>(se.step[k]) * sc.time.dt) bad("/time is not /step * dt at record " + std::to_string(k));
        bool decreases = k > 0 && se.cycle[k] < se.cycle[k - 1];
        for (const auto& x : se.counters) decreases = decreases || (k > 0 && x[k] < x[k - 1]);
        if (decreases) bad("a counter of the series decreases at record " + std::to_string(k));
        for (std::size_t i = 0; i < nz; ++i) {
            std::int64_t cells = 0;
            for (std::size_t b = 0; b < nb; ++b) cells += se.grading[(k * nz + i) * nb + b];
            if (cells != sc.lattice.nx) bad("/grading of record " + std::to_string(k) + " does not count lattice.nx cells in row " + std::to_string(i));
        }
    }
    if (file_stations(sc) > 0) check_flow_tallies(rf, path);
    for (std::size_t k = 0; k < rf.snapshot_time.size(); ++k)
        if (rf.snapshot_time[k] != static_cast<double>(rf.snapshot_step[k]) * sc.time.dt ||
            (k > 0 && rf.snapshot_step[k] < rf.snapshot_step[k - 1]))
            bad("/snapshot_time is not /snapshot_step * dt, or decreases, at snapshot " + std::to_string(k));
    const Progress& p = rf.progress;
    const std::size_t last = nt - 1;
    const Counters& c = p.counters;
    // A cycle that found nothing to break ends without a step, so a checkpoint taken
    // then is one cycle ahead of the last record at the same step.
    const bool cycle_ok = rf.status == "checkpoint"
                              ? se.cycle[last] <= p.cycles_done && p.cycles_done <= se.cycle[last] + 1
                              : se.cycle[last] == p.cycles_done || se.step[last] < p.steps;
    if (!cycle_ok) bad("attribute cycles_done does not match the last record of /cycle");
    if (se.step[last] >= p.steps) {
        for (std::size_t k = 0; k < c.size(); ++k)
            if (se.counters[k][last] != c[k]) bad("the attributes steps and the counters do not match the last record");
        if (!std::equal(mean.begin(), mean.end(), se.mean_size.begin() + static_cast<std::ptrdiff_t>(last * nz)))
            bad("/lattice does not have the row means of the last record of /mean_size");
        if (!std::equal(grad.begin(), grad.end(), se.grading.begin() + static_cast<std::ptrdiff_t>(last * nz * nb)))
            bad("/lattice does not have the grading of the last record of /grading");
    } else {
        if (rf.status != "checkpoint") bad("attribute steps is after the last record of a complete file");
        for (std::size_t k = 0; k < c.size(); ++k)
            if (se.counters[k][last] > c[k]) bad("the counter attributes are behind the last record");
        // (A checkpoint between steps may land on the next record's step before that
        // record is taken.)
        if (!sc.cycles && rf.record_every > 0 && p.steps > (se.step[last] / rf.record_every + 1) * rf.record_every)
            bad("attribute steps is past the record due after the last one");
    }
}

}  // namespace grainca::io
