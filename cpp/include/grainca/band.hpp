// The rows one process holds, and what processes must agree on.
// A single process holds the whole lattice. Split across processes (mpi/), each holds
// a band of whole rows: the rows it owns and updates, [first, end), and up to `halo`
// copies of its neighbours' rows on either side. Whole rows, because every decision
// reads a row mean and comminution's neighbourhood runs along the row: both stay
// local and their bits cannot depend on the split. A pair of rows that straddles two
// bands is decided by both holders from the same inputs and the same draws (every
// draw is keyed by the global row), so both copies agree bit for bit.
#pragma once

#include "lattice.hpp"
#include "params.hpp"

#include <algorithm>
#include <cstdint>
#include <limits>
#include <string>

namespace grainca {

struct Band {
    Index nz = 0;              // rows of the whole lattice
    Index offset = 0;          // global row of local row 0
    Index rows = 0;            // local rows held (owned and halo)
    Index first = 0, end = 0;  // global rows owned

    static Band whole(Index nz) { return Band{nz, 0, nz, 0, nz}; }

    // The pairs (lo, lo + 1) of half-step h (lo = h mod 2) that touch an owned row:
    // global lo = lo0 + 2 k for k < count.
    struct Pairs {
        Index lo0 = 0, count = 0;
    };
    Pairs pairs(std::uint32_t h) const {
        Index lo0 = first > 0 ? first - 1 : 0;
        if ((lo0 & 1) != static_cast<Index>(h & 1)) ++lo0;
        const Index last = std::min(end - 1, nz - 2);
        return Pairs{lo0, last >= lo0 ? (last - lo0) / 2 + 1 : 0};
    }
    // A pair is counted (swaps) by the process that owns its lower row.
    bool counts(Index lo) const { return lo >= first; }
};

// -- splitting a lattice into P bands (used by mpi/; halo_rows is in rules.hpp) ----
inline Band band_of_rank(Index nz, Index halo, int rank, int size) {
    Band b;
    b.nz = nz;
    b.first = nz * rank / size;
    b.end = nz * (rank + 1) / size;
    b.offset = std::max<Index>(0, b.first - halo);
    b.rows = std::min(nz, b.end + halo) - b.offset;
    return b;
}

// The reductions and exchanges a step needs when the lattice is split. One process
// agrees with itself, so the defaults do nothing; mpi/ implements them with MPI.
// The reductions are exact whatever the split: a maximum, and sums of integers.
class Collective {
  public:
    virtual ~Collective() = default;
    virtual double max(double x) { return x; }
    virtual std::uint64_t sum(std::uint64_t x) { return x; }
    // Brings the halo rows of `s` up to date from their owners.
    virtual void refresh_halo(Lattice& /*s*/, const Band& /*band*/) {}

    // What a Simulation's public calls announce, so that the other processes make the
    // same call (mpi/ broadcasts it from rank 0; a single process has no one to tell).
    enum class Op : std::int32_t {
        setup = 1, step, count, shuffle, counters, row_means, grading,
        gather_blocks, scatter_blocks, max_size, quit,
        // a channel's stations split over the processes (mpi/channel.hpp)
        channel_setup, channel_step, channel_counters, channel_row_means, channel_grading,
        channel_gather, channel_scatter, channel_max_size, channel_finished
    };
    virtual void announce(Op /*op*/, std::int64_t /*arg*/ = 0) {}
    // The bands from rank 0's whole lattice (an array scene; checkpoints go by blocks).
    virtual void scatter(const Lattice& whole, const Band& /*band*/, Lattice& local) { local = whole; }
    // Rank 0's values of `n` integers, everywhere.
    virtual void broadcast(std::int64_t* /*x*/, int /*n*/) {}

    static Collective& single() {
        static Collective one;
        return one;
    }
};

}  // namespace grainca
