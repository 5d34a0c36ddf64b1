// A channel ([flow], docs/flow.md) on P MPI ranks, split by station: rank r holds the
// stations [N_c r / P, N_c (r + 1) / P), each a whole Simulation of its own seed, so
// that a station's closed-column step needs no communication. Advection crosses a
// block's ends only: each rank sends the grains leaving its last station to the next
// rank (exactly m_i(n) per row, in the order they left, a number both know from the
// schedule) and fills its first station's vacated columns with those of the rank
// before, as a single process moves them between two stations; rank 0 draws the inflow
// and receives the last rank's grains, the outflow (the ranks make a ring), so that
// both tallies are rank 0's. Every draw is keyed by (station seed, step, row, cell), so
// the bits are the serial run's for any P.
// As with a lattice split by rows (distributed.hpp), rank 0 runs the program and holds
// a DistributedChannel, which looks to io::BasicRun like a Channel; the others serve()
// it. A record's row means and gradings are gathered station by station; a file's
// lattice is gathered block by block as rank 0 writes it and a checkpoint's scattered
// block by block as rank 0 reads it, station by station, so a file written on P ranks
// resumes on Q. More ranks than stations are refused (SceneError, before anything is
// announced): a station is not split.
#pragma once

#include "../flow/channel.hpp"
#include "../io/output.hpp"
#include "collective.hpp"

#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace grainca::mpi {

// The stations of rank r of P.
inline StationBlock station_block(Index stations, int rank, int size) {
    const Index first = stations * rank / size, end = stations * (rank + 1) / size;
    return StationBlock{first, end - first};
}
inline int station_owner(Index stations, Index c, int size) {
    int r = static_cast<int>(c * size / stations);  // a guess at most one rank off
    while (r > 0 && station_block(stations, r, size).first > c) --r;
    while (station_block(stations, r, size).first + station_block(stations, r, size).count <= c) ++r;
    return r;
}

// The scene's stations split over `size` ranks: one station at least each.
inline void check_station_split(const Scene& sc, int size) {
    const Index n = io::file_stations(sc);
    if (n < size)
        throw SceneError("flow.stations = " + std::to_string(n) + (n == 1 ? " station" : " stations") + " cannot be split over " +
                         std::to_string(size) + " MPI ranks (each rank needs at least 1 station); use at most " +
                         std::to_string(n) + (n == 1 ? " rank" : " ranks"));
    if (sc.lattice.nz * sc.lattice.nx > std::numeric_limits<int>::max())
        throw SceneError("lattice.nz x lattice.nx = " + std::to_string(sc.lattice.nz * sc.lattice.nx) +
                         " cells is too large a station for MPI messages");
}

// The ring of the blocks: rank r sends to r + 1, and the last to rank 0.
class MpiStationLink final : public StationLink {
  public:
    explicit MpiStationLink(MPI_Comm comm) : comm_(comm) {
        MPI_Comm_rank(comm_, &rank_);
        MPI_Comm_size(comm_, &size_);
    }
    int rank() const { return rank_; }
    int size() const { return size_; }

    void announce_step() override {
        if (rank_ == 0) MpiCollective::send_command(comm_, Command{static_cast<std::int64_t>(Collective::Op::channel_step), 0});
    }
    void pass(const std::vector<std::vector<double>>& leaving, std::vector<std::vector<double>>& entering) override {
        out_.clear();
        for (const auto& row : leaving) out_.insert(out_.end(), row.begin(), row.end());
        in_.resize(out_.size());
        check(MPI_Sendrecv(out_.data(), static_cast<int>(out_.size()), MPI_DOUBLE, (rank_ + 1) % size_, 3, in_.data(),
                           static_cast<int>(in_.size()), MPI_DOUBLE, (rank_ + size_ - 1) % size_, 3, comm_, MPI_STATUS_IGNORE),
              "passing grains between stations");
        entering.resize(leaving.size());
        std::size_t at = 0;
        for (std::size_t i = 0; i < leaving.size(); ++i) {
            entering[i].assign(in_.begin() + static_cast<std::ptrdiff_t>(at),
                               in_.begin() + static_cast<std::ptrdiff_t>(at + leaving[i].size()));
            at += leaving[i].size();
        }
    }
    bool all(bool x) override {
        int v = x ? 1 : 0;
        check(MPI_Allreduce(MPI_IN_PLACE, &v, 1, MPI_INT, MPI_LAND, comm_), "agreeing on a step");
        return v != 0;
    }
    std::optional<std::string> first_error(const std::optional<std::pair<Index, std::string>>& mine) override {
        std::int64_t first = mine ? mine->first : std::numeric_limits<std::int64_t>::max();
        check(MPI_Allreduce(MPI_IN_PLACE, &first, 1, MPI_INT64_T, MPI_MIN, comm_), "agreeing on a step");
        if (first == std::numeric_limits<std::int64_t>::max()) return std::nullopt;
        // Its station's rank tells rank 0 why.
        const bool mine_first = mine && mine->first == first;
        int from = mine_first ? rank_ : 0;
        check(MPI_Allreduce(MPI_IN_PLACE, &from, 1, MPI_INT, MPI_MAX, comm_), "agreeing on a step");
        std::string why = mine_first ? mine->second : std::string();
        if (from != 0) {
            if (rank_ == from) {
                check(MPI_Send(why.data(), static_cast<int>(why.size()), MPI_CHAR, 0, 4, comm_), "reporting an error");
            } else if (rank_ == 0) {
                MPI_Status st;
                check(MPI_Probe(from, 4, comm_, &st), "reporting an error");
                int n = 0;
                MPI_Get_count(&st, MPI_CHAR, &n);
                why.resize(static_cast<std::size_t>(n));
                check(MPI_Recv(why.data(), n, MPI_CHAR, from, 4, comm_, MPI_STATUS_IGNORE), "reporting an error");
            }
        }
        return why;
    }

  private:
    MPI_Comm comm_;
    int rank_ = 0, size_ = 1;
    std::vector<double> out_, in_;
};

// Every rank's part: its block of stations, linked to the others' (no link on one rank:
// the channel of a single process, bit for bit).
struct ChannelPart {
    MPI_Comm comm;
    std::unique_ptr<MpiStationLink> link;
    std::optional<Channel> channel;
    int rank = 0, size = 1;
    Index all = 0;  // the channel's stations

    ChannelPart(MPI_Comm c, const Scene& sc, int threads) : comm(c), all(io::file_stations(sc)) {
        MPI_Comm_rank(comm, &rank);
        MPI_Comm_size(comm, &size);
        if (size > 1) link = std::make_unique<MpiStationLink>(comm);
        channel.emplace(sc, std::nullopt, threads, station_block(all, rank, size), link.get());
    }
    Index stations() const { return all; }
    Index nz() const { return channel->scene().lattice.nz; }
    Index nx() const { return channel->scene().lattice.nx; }
    StationBlock block_of(int r) const { return station_block(stations(), r, size); }

    Counters counters() const {
        Counters c = channel->counters();
        check(MPI_Reduce(rank == 0 ? MPI_IN_PLACE : c.values.data(), c.values.data(), static_cast<int>(c.size()),
                         MPI_UINT64_T, MPI_SUM, 0, comm),
              "summing the counters");
        return c;
    }
    // Values of every station (per_station each, station after station), gathered to rank 0.
    template <class T>
    std::vector<T> gather_stations(const std::vector<T>& own, Index per_station, MPI_Datatype type) const {
        std::vector<int> counts(static_cast<std::size_t>(size)), displs(static_cast<std::size_t>(size));
        for (int r = 0; r < size; ++r) {
            counts[r] = static_cast<int>(block_of(r).count * per_station);
            displs[r] = static_cast<int>(block_of(r).first * per_station);
        }
        std::vector<T> whole(rank == 0 ? static_cast<std::size_t>(stations() * per_station) : 0);
        check(MPI_Gatherv(own.data(), static_cast<int>(own.size()), type, whole.data(), counts.data(), displs.data(), type, 0, comm),
              "gathering a record");
        return whole;
    }
    std::vector<double> row_means() const { return gather_stations(channel->row_mean(), nz(), MPI_DOUBLE); }
    // The gradings of every station over rank 0's `edges`.
    std::vector<std::int64_t> grading(std::vector<double> edges) const {
        std::int64_t n = static_cast<std::int64_t>(edges.size());
        check(MPI_Bcast(&n, 1, MPI_INT64_T, 0, comm), "a broadcast");
        edges.resize(static_cast<std::size_t>(n));
        check(MPI_Bcast(edges.data(), static_cast<int>(n), MPI_DOUBLE, 0, comm), "a broadcast");
        std::vector<std::int64_t> own(static_cast<std::size_t>(channel->stations() * nz() * n));
        io::grading_of(*channel, edges, own.data());
        return gather_stations(own, nz() * n, MPI_INT64_T);
    }
    double max_size() const {
        double m = io::max_size(*channel);
        check(MPI_Allreduce(MPI_IN_PLACE, &m, 1, MPI_DOUBLE, MPI_MAX, comm), "a maximum");
        return m;
    }
    bool finished() { return channel->finished(); }

    // The others' part of rank 0's writing a lattice (io::write_lattice: station after
    // station, blocks of `block` rows in order): each sends its stations' blocks.
    void send_blocks(Index block) const {
        for (Index c = 0; c < channel->stations(); ++c) {
            const Lattice& s = channel->station(c).lattice();
            io::for_each_row_block(nz(), block, [&](Index first, Index count) {
                check(MPI_Send(s.data() + first * nx(), static_cast<int>(count * nx()), MPI_DOUBLE, 0, 5, comm),
                      "gathering the lattice");
            });
        }
    }
    // Rank 0's `lattice` (a file's, station after station), by blocks to the stations'
    // ranks, and rank 0's progress; every rank then restores its stations (rank 0
    // keeps the counters, summed over the stations, and the tallies).
    void restore_by_blocks(const io::LatticeReader* lattice, const Progress& p, Index block) {
        std::int64_t steps = p.steps;
        check(MPI_Bcast(&steps, 1, MPI_INT64_T, 0, comm), "a broadcast");
        const StationBlock mine = block_of(rank);
        std::vector<Lattice> own(static_cast<std::size_t>(mine.count), Lattice(nz(), nx()));
        std::vector<double> buf(rank == 0 ? static_cast<std::size_t>(std::min(block, nz()) * nx()) : 0);
        for (Index c = 0; c < stations(); ++c) {
            const int owner = station_owner(stations(), c, size);
            if (owner != rank && rank != 0) continue;
            io::for_each_row_block(nz(), block, [&](Index first, Index count) {
                const int n = static_cast<int>(count * nx());
                if (rank == 0) {
                    lattice->read(c * nz() + first, count, buf.data());
                    if (owner == 0) std::copy(buf.begin(), buf.begin() + n, own[static_cast<std::size_t>(c - mine.first)].data() + first * nx());
                    else check(MPI_Send(buf.data(), n, MPI_DOUBLE, owner, 6, comm), "scattering the lattice");
                } else {
                    check(MPI_Recv(own[static_cast<std::size_t>(c - mine.first)].data() + first * nx(), n, MPI_DOUBLE, 0, 6, comm,
                                   MPI_STATUS_IGNORE),
                          "scattering the lattice");
                }
            });
        }
        Progress q;
        q.steps = steps;
        if (rank == 0) q.counters = p.counters;
        channel->restore(own, q);
    }

    // The others: rank 0's call `op`.
    void serve(Collective::Op op, std::int64_t arg) {
        using Op = Collective::Op;
        switch (op) {
            case Op::channel_step: channel->step(); break;
            case Op::channel_counters: counters(); break;
            case Op::channel_row_means: row_means(); break;
            case Op::channel_grading: grading({}); break;
            case Op::channel_gather: send_blocks(arg); break;
            case Op::channel_scatter: restore_by_blocks(nullptr, Progress{}, arg); break;
            case Op::channel_max_size: max_size(); break;
            case Op::channel_finished: finished(); break;
            default: throw std::logic_error("unknown command " + std::to_string(static_cast<int>(op)) + " from rank 0");
        }
    }
};

class DistributedChannel {
  public:
    using Observer = std::function<bool(const DistributedChannel&)>;

    // Collective: the other ranks join through serve(). A scene error of the whole
    // scene is found before anyone is told; one of a station's start (strict
    // segregation on its initial lattice) is agreed, as a step's is.
    DistributedChannel(const Scene& scene, std::optional<Lattice> initial, int threads, MPI_Comm comm = MPI_COMM_WORLD)
        : comm_(comm) {
        int size = 1;
        MPI_Comm_size(comm_, &size);
        Channel::check_scene(scene, initial.has_value());
        check_station_split(scene, size);
        std::string text = to_toml_text(scene);
        MpiCollective::send_command(comm_, Command{static_cast<std::int64_t>(Collective::Op::channel_setup), threads});
        broadcast_text(comm_, text);
        part_ = std::make_unique<ChannelPart>(comm_, scene, threads);
    }

    const Scene& scene() const { return ch().scene(); }
    Index stations() const { return part_->stations(); }
    int threads() const { return ch().threads(); }
    std::int64_t steps() const { return ch().steps(); }
    double time() const { return ch().time(); }
    std::int64_t cycles_done() const { return 0; }
    std::int64_t step_at(double t) const { return ch().step_at(t); }

    Counters counters() const {
        announce(Collective::Op::channel_counters);
        return part_->counters();
    }
    Progress progress() const {
        Progress p = ch().progress();
        p.counters = counters();
        return p;
    }
    std::vector<double> row_mean() const {
        announce(Collective::Op::channel_row_means);
        return part_->row_means();
    }
    void grading(const std::vector<double>& edges, std::int64_t* out) const {
        announce(Collective::Op::channel_grading);
        const std::vector<std::int64_t> g = part_->grading(edges);
        std::copy(g.begin(), g.end(), out);
    }
    double max_size() const {
        announce(Collective::Op::channel_max_size);
        return part_->max_size();
    }
    // Rank 0 holds both tallies: it draws the inflow and receives the outflow.
    void tally(std::vector<double> edges, std::optional<Tally> outflow = std::nullopt, std::optional<Tally> inflow = std::nullopt) {
        part_->channel->tally(std::move(edges), std::move(outflow), std::move(inflow));
    }
    const Tally& outflow_tally() const { return ch().outflow_tally(); }
    const Tally& inflow_tally() const { return ch().inflow_tally(); }

    // The lattice a block at a time for rank 0's writer, station after station (the
    // writer takes every block in order, as io::write_lattice does; its first call
    // tells the others, which then send theirs block after block).
    io::RowsOut rows() const {
        return [this](Index first, Index count, double* out) {
            const Index nz = scene().lattice.nz, nx = scene().lattice.nx;
            if (first == 0) announce(Collective::Op::channel_gather, count);
            const Index c = first / nz, i = first % nz;
            const int owner = station_owner(stations(), c, part_->size);
            if (owner == 0) {
                const Lattice& s = ch().station(c).lattice();
                std::copy(s.data() + i * nx, s.data() + (i + count) * nx, out);
            } else {
                check(MPI_Recv(out, static_cast<int>(count * nx), MPI_DOUBLE, owner, 5, comm_, MPI_STATUS_IGNORE),
                      "gathering the lattice");
            }
        };
    }
    // Restores a file's state: its lattice read by blocks and scattered, the tallies
    // and counters kept on rank 0 (already checked once by read_run_file, so a failure
    // now is the file changing under the run).
    void restore(const io::RunFile& rf, const std::string& path) {
        const io::LatticeReader lattice = io::run_lattice(path, io::lattice_shape(rf.scene));
        announce(Collective::Op::channel_scatter, lattice.rows_per_block());
        try {
            part_->restore_by_blocks(&lattice, rf.progress, lattice.rows_per_block());
        } catch (const std::exception& e) {
            std::fprintf(stderr, "grainca: error: %s\n", e.what());
            MPI_Abort(MPI_COMM_WORLD, 1);  // the other ranks are inside the scatter
        }
        const std::vector<double>& e = rf.series.edges;
        tally(e, Tally{e, rf.outflow_now}, Tally{e, rf.inflow_now});
    }

    bool finished() {
        announce(Collective::Op::channel_finished);
        return part_->finished();
    }
    std::int64_t run_cycles(std::int64_t, const Observer& = {}) {
        throw std::logic_error("cycles of crushing need a closed system, not a channel");
    }
    bool step() { return part_->channel->step(); }  // the link announces it
    std::int64_t run_to_step(std::int64_t target, const Observer& observe = {}, double interval = 0.2) {
        Channel::Observer inner;
        if (observe) inner = [this, &observe](const Channel&) { return observe(*this); };
        return part_->channel->run_to_step(target, inner, interval);
    }

  private:
    const Channel& ch() const { return *part_->channel; }
    void announce(Collective::Op op, std::int64_t arg = 0) const {
        MpiCollective::send_command(comm_, Command{static_cast<std::int64_t>(op), arg});
    }

    MPI_Comm comm_;
    std::unique_ptr<ChannelPart> part_;
};

// What io::BasicRun and io::Series::record ask of a channel (found by ADL).
inline void grading_of(const DistributedChannel& d, const std::vector<double>& edges, std::int64_t* out) { d.grading(edges, out); }
inline io::RowsOut rows_of(const DistributedChannel& d) { return d.rows(); }
inline double max_size(const DistributedChannel& d) { return d.max_size(); }
inline void restore_from(DistributedChannel& d, const io::RunFile& rf, const std::string& path) { d.restore(rf, path); }

}  // namespace grainca::mpi
