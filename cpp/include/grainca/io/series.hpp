// What a file holds in memory: the time series of records, and a whole run file
// (RunFile) but for its snapshots' data.
#pragma once

#include "../simulation.hpp"
#include "grading.hpp"

#include <cstdint>
#include <new>
#include <stdexcept>
#include <string>
#include <vector>

namespace grainca::io {

// The time series: one record per entry, appended in time order.
struct Series {
    std::vector<double> time;
    std::vector<std::int64_t> step, cycle;
    // Each counter of the registry (rule_registry().counters()), cumulative.
    std::vector<std::vector<std::uint64_t>> counters =
        std::vector<std::vector<std::uint64_t>>(rule_registry().counters().size());
    std::vector<double> mean_size;       // records x nz
    std::vector<std::int64_t> grading;   // records x nz x bins
    std::vector<double> edges;           // bins (upper edges)

    std::size_t size() const { return time.size(); }
    std::size_t bins() const { return edges.size(); }

    // The memory of one record of an nz-row lattice: its time, step, cycle, counters,
    // row means and grading (what the file holds of it, uncompressed).
    double record_bytes(Index nz) const {
        return 8.0 * (3.0 + static_cast<double>(counters.size())) +
               8.0 * static_cast<double>(nz) * (1.0 + static_cast<double>(bins()));
    }
    // Room for `records` records in all, so that the series never reallocates while it
    // grows (a reallocation holds the old and the new copy at once): only address space
    // until records fill it. Nothing is reserved if the address space is refused.
    void reserve(std::size_t records, Index nz) {
        try {
            time.reserve(records);
            step.reserve(records);
            cycle.reserve(records);
            for (auto& c : counters) c.reserve(records);
            mean_size.reserve(records * static_cast<std::size_t>(nz));
            grading.reserve(records * static_cast<std::size_t>(nz) * bins());
        } catch (const std::bad_alloc&) {
        } catch (const std::length_error&) {
        }
    }

    // A record of the simulation's state, at schedule step `at` (>= its steps()
    // when the state is absorbing and no longer changes).
    template <class Sim>
    void record(const Sim& sim, std::int64_t at) {
        const Index nz = sim.scene().lattice.nz;
        time.push_back(static_cast<double>(at) * sim.scene().time.dt);
        step.push_back(at);
        cycle.push_back(sim.cycles_done());
        const auto& c = sim.counters();  // split: a collective call, made once
        for (std::size_t k = 0; k < counters.size(); ++k) counters[k].push_back(c[k]);
        const std::vector<double> m = sim.row_mean();
        mean_size.insert(mean_size.end(), m.begin(), m.end());
        const std::size_t off = grading.size();
        grading.resize(off + static_cast<std::size_t>(nz) * bins());
        grading_of(sim, edges, grading.data() + off);
    }
};

// Everything a file holds apart from the snapshots' data.
struct RunFile {
    std::string scene_text;  // canonical TOML
    Scene scene;
    std::string status;      // "complete" or "checkpoint"
    std::string version;     // grainca version that wrote it
    Lattice lattice;
    Progress progress;
    std::int64_t record_every = 0;  // steps between records; 0: one record per cycle
    Series series;
    std::vector<double> snapshot_time;
    std::vector<std::int64_t> snapshot_step;
};

}  // namespace grainca::io
