// The Collective of band.hpp over MPI: the lattice split into bands of whole rows,
// rank r owning rows [r N_z / P, (r + 1) N_z / P).
// Why rows: a row mean (segregation) and comminution's neighbourhood (along x, periodic)
// then never cross a rank, so no reduction feeds a decision and the bits cannot depend
// on P; only the pairs of rows that straddle two bands need the neighbour's rows (one
// halo row, two for z-neighbour means, refreshed before every half-step). The only
// reductions are a maximum (segregation's c, judged the same on every rank) and
// integer sums (counts), both exact in any order.
// What it does not do: split a row. A lattice of few long rows (closed comminution at
// N_z = 1) cannot use more ranks than it has rows; see docs/hpc.md.
#pragma once

#include "../band.hpp"

#include <mpi.h>

#include <cstdint>
#include <limits>
#include <stdexcept>
#include <string>
#include <vector>

namespace grainca::mpi {

inline void check(int rc, const char* what) {
    if (rc != MPI_SUCCESS) throw std::runtime_error(std::string("MPI error in ") + what);
}

inline void broadcast_text(MPI_Comm comm, std::string& text) {
    std::int64_t n = static_cast<std::int64_t>(text.size());
    check(MPI_Bcast(&n, 1, MPI_INT64_T, 0, comm), "sending the scene");
    text.resize(static_cast<std::size_t>(n));
    check(MPI_Bcast(text.data(), static_cast<int>(n), MPI_CHAR, 0, comm), "sending the scene");
}

// A command from rank 0 to the others: what Simulation call to make next.
struct Command {
    std::int64_t op = 0, arg = 0;
};

class MpiCollective final : public Collective {
  public:
    MpiCollective(MPI_Comm comm, Index nz, Index nx, Index halo) : comm_(comm), nz_(nz), nx_(nx), halo_(halo) {
        MPI_Comm_rank(comm_, &rank_);
        MPI_Comm_size(comm_, &size_);
        check(MPI_Type_contiguous(static_cast<int>(nx), MPI_DOUBLE, &row_), "a row type");
        check(MPI_Type_commit(&row_), "a row type");
    }
    ~MpiCollective() override { MPI_Type_free(&row_); }
    MpiCollective(const MpiCollective&) = delete;
    MpiCollective& operator=(const MpiCollective&) = delete;

    Band band() const { return band_of_rank(nz_, halo_, rank_, size_); }
    int rank() const { return rank_; }

    double max(double x) override {
        check(MPI_Allreduce(MPI_IN_PLACE, &x, 1, MPI_DOUBLE, MPI_MAX, comm_), "a maximum");
        return x;
    }
    std::uint64_t sum(std::uint64_t x) override {
        check(MPI_Allreduce(MPI_IN_PLACE, &x, 1, MPI_UINT64_T, MPI_SUM, comm_), "a sum");
        return x;
    }

    // Owned rows next to a boundary go to the neighbour, whose halo they are.
    void refresh_halo(Lattice& s, const Band& b) override {
        if (size_ == 1) return;
        const int down = rank_ > 0 ? rank_ - 1 : MPI_PROC_NULL, up = rank_ + 1 < size_ ? rank_ + 1 : MPI_PROC_NULL;
        const Index below = b.first - b.offset, above = b.offset + b.rows - b.end;
        double* d = s.data();
        const Index own0 = below, own1 = b.end - b.offset;  // local rows
        // Up the lattice: my top rows to `up`'s lower halo; `down`'s top rows into mine.
        check(MPI_Sendrecv(d + (own1 - halo_up(up)) * nx_, halo_up(up), row_, up, 1, d, static_cast<int>(below), row_, down,
                           1, comm_, MPI_STATUS_IGNORE),
              "a halo exchange");
        // Down: my bottom rows to `down`'s upper halo; `up`'s bottom rows into mine.
        check(MPI_Sendrecv(d + own0 * nx_, halo_down(down), row_, down, 2, d + own1 * nx_, static_cast<int>(above), row_, up,
                           2, comm_, MPI_STATUS_IGNORE),
              "a halo exchange");
    }

    void announce(Op op, std::int64_t arg = 0) override {
        if (rank_ != 0) return;  // the others are waiting in serve(), at receive_command
        Command c{static_cast<std::int64_t>(op), arg};
        send_command(comm_, c);
    }

    void scatter(const Lattice& whole, const Band& b, Lattice& local) override {
        local.resize(b.rows, nx_);
        scatter_block(rank_ == 0 ? whole.data() : nullptr, b, 0, nz_, local);
        refresh_halo(local, b);
    }
    // Rows [first, first + count) of the lattice: gathered from their owners into rank
    // 0's `block`, or scattered from it to them (into `local`, the band's rows).
    void gather_block(const Lattice& local, const Band& b, Index first, Index count, double* block) const {
        std::vector<int> counts, displs;
        block_layout(first, count, counts, displs);
        const Index lo = std::max(first, b.first);
        check(MPI_Gatherv(local.data() + (lo - b.offset) * nx_, counts[rank_], row_, block, counts.data(), displs.data(),
                          row_, 0, comm_),
              "gathering the lattice");
    }
    void scatter_block(const double* block, const Band& b, Index first, Index count, Lattice& local) const {
        std::vector<int> counts, displs;
        block_layout(first, count, counts, displs);
        const Index lo = std::max(first, b.first);
        check(MPI_Scatterv(block, counts.data(), displs.data(), row_, local.data() + (lo - b.offset) * nx_, counts[rank_],
                           row_, 0, comm_),
              "scattering the lattice");
    }

    // Values of the owned rows (per_row each), gathered in row order to rank 0.
    void gather_rows(const double* own, Index per_row, double* whole) const { gather_rows_of(own, per_row, whole, MPI_DOUBLE); }
    void gather_rows(const std::int64_t* own, Index per_row, std::int64_t* whole) const {
        gather_rows_of(own, per_row, whole, MPI_INT64_T);
    }

    void broadcast(std::int64_t* x, int n) override { check(MPI_Bcast(x, n, MPI_INT64_T, 0, comm_), "a broadcast"); }
    void broadcast(double* x, int n) { check(MPI_Bcast(x, n, MPI_DOUBLE, 0, comm_), "a broadcast"); }

    static void send_command(MPI_Comm comm, Command c) {
        std::int64_t v[2] = {c.op, c.arg};
        check(MPI_Bcast(v, 2, MPI_INT64_T, 0, comm), "sending a command");
    }
    static Command receive_command(MPI_Comm comm) {
        std::int64_t v[2] = {0, 0};
        check(MPI_Bcast(v, 2, MPI_INT64_T, 0, comm), "receiving a command");
        return Command{v[0], v[1]};
    }

  private:
    template <class T>
    void gather_rows_of(const T* own, Index per_row, T* whole, MPI_Datatype type) const {
        std::vector<int> counts, displs;
        block_layout(0, nz_, counts, displs);
        for (int r = 0; r < size_; ++r) counts[r] *= static_cast<int>(per_row), displs[r] *= static_cast<int>(per_row);
        check(MPI_Gatherv(own, counts[rank_], type, whole, counts.data(), displs.data(), type, 0, comm_),
              "gathering a record");
    }

    // Rows my neighbour keeps of mine as its halo (0 if there is none).
    int halo_up(int up) const {
        if (up == MPI_PROC_NULL) return 0;
        const Band n = band_of_rank(nz_, halo_, up, size_);
        return static_cast<int>(n.first - n.offset);
    }
    int halo_down(int down) const {
        if (down == MPI_PROC_NULL) return 0;
        const Band n = band_of_rank(nz_, halo_, down, size_);
        return static_cast<int>(n.offset + n.rows - n.end);
    }
    // Each rank's owned rows within [first, first + count), relative to first.
    void block_layout(Index first, Index count, std::vector<int>& counts, std::vector<int>& displs) const {
        counts.resize(static_cast<std::size_t>(size_));
        displs.resize(static_cast<std::size_t>(size_));
        for (int r = 0; r < size_; ++r) {
            const Band b = band_of_rank(nz_, halo_, r, size_);
            const Index lo = std::max(first, b.first), hi = std::min(first + count, b.end);
            counts[r] = static_cast<int>(std::max<Index>(0, hi - lo));
            displs[r] = static_cast<int>(std::max<Index>(0, lo - first));
        }
    }

    MPI_Comm comm_;
    Index nz_, nx_, halo_;
    int rank_ = 0, size_ = 1;
    MPI_Datatype row_{};
};

}  // namespace grainca::mpi
