// What a file holds in memory: the time series of records, and a whole run file
// (RunFile) but for its snapshots' data.
#pragma once

#include "../flow/channel.hpp"
#include "../simulation.hpp"
#include "grading.hpp"

#include <cstdint>
#include <new>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

namespace grainca::io {

// The stations of a scene's files: 0 without [flow] (a closed column: no station
// dimension, the layout of before), else flow.stations.
inline Index file_stations(const Scene& sc) {
    const FlowParams* fp = sc.params<Advection>();
    return sc.has("flow") && fp ? fp->stations : 0;
}
// A channel's stations, on one process (Channel) or split (mpi::DistributedChannel):
// what has an outflow tally.
template <class Sim, class = void>
struct is_channel : std::false_type {};
template <class Sim>
struct is_channel<Sim, std::void_t<decltype(std::declval<const Sim&>().outflow_tally())>> : std::true_type {};
template <class Sim>
inline constexpr bool is_channel_v = is_channel<Sim>::value;

// The rows a record's row means and grading hold: nz, or nz per station.
inline Index record_rows(const Scene& sc) { return std::max<Index>(1, file_stations(sc)) * sc.lattice.nz; }

// The time series: one record per entry, appended in time order.
struct Series {
    std::vector<double> time;
    std::vector<std::int64_t> step, cycle;
    // Each counter of the registry (rule_registry().counters()), cumulative.
    std::vector<std::vector<std::uint64_t>> counters =
        std::vector<std::vector<std::uint64_t>>(rule_registry().counters().size());
    std::vector<double> mean_size;       // records x rows (nz, or stations x nz: record_rows)
    std::vector<std::int64_t> grading;   // records x rows x bins
    // A channel's: the cells that have left its last station (the outflow) and that have
    // entered its first (the inflow) by each record, per row and bin: records x nz x bins.
    std::vector<std::int64_t> outflow_grading, inflow_grading;
    std::vector<double> edges;           // bins (upper edges)

    std::size_t size() const { return time.size(); }
    std::size_t bins() const { return edges.size(); }

    // The memory of one record of `rows` rows (record_rows): its time, step, cycle,
    // counters, row means and grading (what the file holds of it, uncompressed), and a
    // channel's two tallies of nz rows.
    double record_bytes(Index rows, Index tally_rows = 0) const {
        return 8.0 * (3.0 + static_cast<double>(counters.size())) +
               8.0 * static_cast<double>(rows) * (1.0 + static_cast<double>(bins())) +
               16.0 * static_cast<double>(tally_rows) * static_cast<double>(bins());
    }
    // Room for `records` records in all, so that the series never reallocates while it
    // grows (a reallocation holds the old and the new copy at once): only address space
    // until records fill it. Nothing is reserved if the address space is refused.
    void reserve(std::size_t records, Index nz, Index tally_rows = 0) {
        try {
            time.reserve(records);
            step.reserve(records);
            cycle.reserve(records);
            for (auto& c : counters) c.reserve(records);
            mean_size.reserve(records * static_cast<std::size_t>(nz));
            grading.reserve(records * static_cast<std::size_t>(nz) * bins());
            outflow_grading.reserve(records * static_cast<std::size_t>(tally_rows) * bins());
            inflow_grading.reserve(records * static_cast<std::size_t>(tally_rows) * bins());
        } catch (const std::bad_alloc&) {
        } catch (const std::length_error&) {
        }
    }

    // A record of the simulation's state, at schedule step `at` (>= its steps()
    // when the state is absorbing and no longer changes).
    template <class Sim>
    void record(const Sim& sim, std::int64_t at) {
        time.push_back(static_cast<double>(at) * sim.scene().time.dt);
        step.push_back(at);
        cycle.push_back(sim.cycles_done());
        const auto& c = sim.counters();  // split: a collective call, made once
        for (std::size_t k = 0; k < counters.size(); ++k) counters[k].push_back(c[k]);
        const std::vector<double> m = sim.row_mean();
        mean_size.insert(mean_size.end(), m.begin(), m.end());
        const std::size_t off = grading.size();
        grading.resize(off + m.size() * bins());
        grading_of(sim, edges, grading.data() + off);
        if constexpr (is_channel_v<Sim>) {
            if (sim.outflow_tally().edges != edges) throw std::logic_error("a channel recorded without its tallies in the series' bins");
            outflow_grading.insert(outflow_grading.end(), sim.outflow_tally().counts.begin(), sim.outflow_tally().counts.end());
            inflow_grading.insert(inflow_grading.end(), sim.inflow_tally().counts.begin(), sim.inflow_tally().counts.end());
        }
    }
};

// Everything a file holds apart from the snapshots' data.
struct RunFile {
    std::string scene_text;  // canonical TOML
    Scene scene;
    std::string status;      // "complete" or "checkpoint"
    std::string version;     // grainca version that wrote it
    Lattice lattice;         // nz x nx, or a channel's stations x nz rows (LatticeShape)
    Progress progress;
    // A channel's outflow and inflow tallies at the lattice's step (nz x bins each):
    // state, like progress, since a checkpoint falls between records.
    std::vector<std::int64_t> outflow_now, inflow_now;
    std::int64_t record_every = 0;  // steps between records; 0: one record per cycle
    Series series;
    std::vector<double> snapshot_time;
    std::vector<std::int64_t> snapshot_step;
};

// The state of `sim` a file holds beside its lattice: its progress, and a channel's
// tallies now.
template <class Sim>
void take_state(RunFile& rf, const Sim& sim) {
    rf.progress = sim.progress();
    if constexpr (is_channel_v<Sim>) {
        rf.outflow_now = sim.outflow_tally().counts;
        rf.inflow_now = sim.inflow_tally().counts;
    }
}

}  // namespace grainca::io
