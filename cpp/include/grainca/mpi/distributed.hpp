// One simulation on P MPI ranks. Rank 0 runs the program (the command line, the run
// schedule, every file); the other ranks serve(): each call rank 0 makes that needs
// them is announced (band.hpp's Collective::announce), and they make the same call on
// their band at the same point. Rank 0 holds a Distributed, which looks to io::BasicRun
// like a Simulation of the whole lattice, though no rank ever holds it whole. A
// record's row means and gradings are computed by the ranks that hold the rows and
// gathered to rank 0; a file's lattice (snapshot, checkpoint, output) is gathered
// block by block as rank 0 writes it, and a checkpoint's is scattered block by block
// as rank 0 reads it. Rank 0 writes every file with the same code as without MPI, so
// the format is the same (docs/hpc.md).
// Errors: a scene error is found on rank 0 before anything is announced; an error
// inside a step (segregation too fast) is judged on agreed values, so every rank
// meets it at once; rank 0 reports it and the others wait for the next command.
#pragma once

#include "../io/output.hpp"
#include "../scene.hpp"
#include "../simulation.hpp"
#include "channel.hpp"
#include "collective.hpp"

#include <functional>
#include <memory>
#include <optional>
#include <string>

namespace grainca::mpi {

// Every rank's part of setting up: the collective, the band, its rows, and the band's
// Simulation. The rows are the scene's initial rows, made by each rank for itself
// (no rank holds the whole lattice), or rank 0's `whole` (an array scene) scattered.
struct Part {
    std::unique_ptr<MpiCollective> coll;
    std::optional<Simulation> sim;

    Part(MPI_Comm comm, const Scene& sc, const Lattice* whole, bool scatter, int threads)
        : coll(std::make_unique<MpiCollective>(comm, sc.lattice.nz, sc.lattice.nx, halo_rows(sc))) {
        const Band band = coll->band();
        Lattice local;
        if (scatter) coll->scatter(whole ? *whole : Lattice(), band, local);
        else local = initial_rows(sc, band.offset, band.offset + band.rows);
        sim.emplace(sc, std::move(local), band, *coll, threads);
    }

    // Every block of rows, in order, gathered to rank 0's `to` (the others pass none).
    void gather_blocks(Index block, const std::function<void(Index, Index, const double*)>& to) const {
        const Band& b = sim->band();
        const Index nz = b.nz, nx = sim->lattice().cols();
        std::vector<double> buf(to ? static_cast<std::size_t>(std::min(block, nz) * nx) : 0);
        io::for_each_row_block(nz, block, [&](Index first, Index count) {
            coll->gather_block(sim->lattice(), b, first, count, buf.data());
            if (to) to(first, count, buf.data());
        });
    }
    // Every block of rows, in order, from rank 0's `from`, scattered to their owners.
    void scatter_blocks(Index block, const std::function<void(Index, Index, double*)>& from, Lattice& local) const {
        const Band& b = sim->band();
        const Index nz = b.nz, nx = local.cols();
        std::vector<double> buf(from ? static_cast<std::size_t>(std::min(block, nz) * nx) : 0);
        io::for_each_row_block(nz, block, [&](Index first, Index count) {
            if (from) from(first, count, buf.data());
            coll->scatter_block(buf.data(), b, first, count, local);
        });
    }

    // Rank 0's progress and, block by block from rank 0's `lattice`, every band's rows.
    void restore_by_blocks(const io::LatticeReader* lattice, const Progress& p, Index block) {
        std::int64_t v[2] = {p.steps, p.cycles_done};
        coll->broadcast(v, 2);
        const Band& b = sim->band();
        Lattice local(b.rows, sim->scene().lattice.nx);
        std::function<void(Index, Index, double*)> from;
        if (lattice) from = [lattice](Index first, Index count, double* out) { lattice->read(first, count, out); };
        scatter_blocks(block, from, local);
        coll->refresh_halo(local, b);
        Progress q;
        q.steps = v[0];
        q.cycles_done = v[1];
        if (lattice) q.counters = p.counters;  // rank 0 keeps the counters
        sim->restore_band(local, q);
    }
    double max_size() const {
        const Band& b = sim->band();
        const Lattice& s = sim->lattice();
        return coll->max(s.middleRows(b.first - b.offset, b.end - b.first).maxCoeff());
    }

    // The owned rows' means (row_means(), as everywhere), gathered to rank 0.
    std::vector<double> row_means() const {
        const Band& b = sim->band();
        const Lattice& s = sim->lattice();
        const Index nx = s.cols();
        std::vector<double> own(static_cast<std::size_t>(b.end - b.first)), whole;
        grainca::row_means(s.data() + (b.first - b.offset) * nx, b.end - b.first, nx, own.data(), sim->threads());
        if (coll->rank() == 0) whole.resize(static_cast<std::size_t>(b.nz));
        coll->gather_rows(own.data(), 1, whole.data());
        return whole;
    }
    // The owned rows' gradings over rank 0's `edges`, gathered into rank 0's `out`.
    void grading(std::vector<double> edges, std::int64_t* out) const {
        std::int64_t n = static_cast<std::int64_t>(edges.size());
        coll->broadcast(&n, 1);
        edges.resize(static_cast<std::size_t>(n));
        coll->broadcast(edges.data(), static_cast<int>(n));
        const Band& b = sim->band();
        const Lattice& s = sim->lattice();
        std::vector<std::int64_t> own(static_cast<std::size_t>((b.end - b.first) * n));
        io::grading_rows(s.data() + (b.first - b.offset) * s.cols(), b.end - b.first, s.cols(), edges, own.data(),
                         sim->threads());
        coll->gather_rows(own.data(), n, out);
    }
};

class Distributed {
  public:
    using Observer = std::function<bool(const Distributed&)>;

    // Collective: the other ranks join through serve().
    Distributed(const Scene& scene, std::optional<Lattice> initial, int threads, MPI_Comm comm = MPI_COMM_WORLD)
        : comm_(comm) {
        int size = 1;
        MPI_Comm_size(comm_, &size);
        check_split(scene, size);
        if (initial) check_lattice(scene, *initial);
        else if (scene.initial.kind == InitialKind::array) initial_lattice(scene);  // its error, before anyone is told
        std::string text = to_toml_text(scene);
        MpiCollective::send_command(comm_, Command{static_cast<std::int64_t>(Collective::Op::setup), threads});
        broadcast_text(comm_, text);
        std::int64_t scatter = initial ? 1 : 0;
        check(MPI_Bcast(&scatter, 1, MPI_INT64_T, 0, comm_), "sending the scene");
        part_ = std::make_unique<Part>(comm_, scene, initial ? &*initial : nullptr, scatter != 0, threads);
    }

    const Scene& scene() const { return sim().scene(); }
    int threads() const { return sim().threads(); }
    std::int64_t steps() const { return sim().steps(); }
    double time() const { return sim().time(); }
    std::int64_t cycles_done() const { return sim().cycles_done(); }
    std::int64_t step_at(double t) const { return sim().step_at(t); }

    // The lattice a block at a time for rank 0's writer: each call gathers its rows.
    // The writer must take every block in order (io::write_lattice does); the first
    // call tells the other ranks, which then send block after block.
    io::RowsOut rows() const {
        return [this](Index first, Index count, double* out) {
            if (first == 0) coll().announce(Collective::Op::gather_blocks, count);
            coll().gather_block(sim().lattice(), sim().band(), first, count, out);
        };
    }
    // Restores a checkpoint's state, its lattice read by blocks (already checked once
    // by read_run_file, so a failure now is the file changing under the run).
    void restore(const io::LatticeReader& lattice, const Progress& p) {
        coll().announce(Collective::Op::scatter_blocks, lattice.rows_per_block());
        try {
            part_->restore_by_blocks(&lattice, p, lattice.rows_per_block());
        } catch (const std::exception& e) {
            std::fprintf(stderr, "grainca: error: %s\n", e.what());
            MPI_Abort(MPI_COMM_WORLD, 1);  // the other ranks are inside the scatter
        }
    }
    double max_size() const {
        coll().announce(Collective::Op::max_size);
        return part_->max_size();
    }
    std::vector<double> row_mean() const {
        coll().announce(Collective::Op::row_means);
        return part_->row_means();
    }
    void grading(const std::vector<double>& edges, std::int64_t* out) const {
        coll().announce(Collective::Op::grading);
        part_->grading(edges, out);
    }
    Counters counters() const { return sim().total_counters(); }
    Progress progress() const {
        Progress p = sim().progress();
        p.counters = counters();
        return p;
    }

    bool absorbing() { return sim().absorbing(); }
    bool finished() { return sim().finished(); }
    bool step() { return sim().step(); }

    std::int64_t run_to_step(std::int64_t target, const Observer& observe = {}, double interval = 0.2) {
        return sim().run_to_step(target, inner(observe), interval);
    }
    std::int64_t run_cycles(std::int64_t n, const Observer& observe = {}) { return sim().run_cycles(n, inner(observe)); }

  private:
    Simulation& sim() const { return *part_->sim; }
    MpiCollective& coll() const { return *part_->coll; }
    Simulation::Observer inner(const Observer& observe) {
        if (!observe) return {};
        return [this, &observe](const Simulation&) { return observe(*this); };
    }

    MPI_Comm comm_;
    std::unique_ptr<Part> part_;
};

// The other ranks: make rank 0's calls until it says quit.
inline void serve(MPI_Comm comm = MPI_COMM_WORLD) {
    std::unique_ptr<Part> part;
    std::unique_ptr<ChannelPart> channel;  // a [flow] scene's stations (channel.hpp)
    using Op = Collective::Op;
    while (true) {
        const Command c = MpiCollective::receive_command(comm);
        try {
            switch (static_cast<Op>(c.op)) {
                case Op::setup: {
                    std::string text;
                    broadcast_text(comm, text);
                    std::int64_t scatter = 0;
                    check(MPI_Bcast(&scatter, 1, MPI_INT64_T, 0, comm), "receiving the scene");
                    part.reset();
                    part = std::make_unique<Part>(comm, parse_stored_scene_text(text, "the scene from rank 0"), nullptr,
                                                  scatter != 0, static_cast<int>(c.arg));
                    break;
                }
                case Op::step: part->sim->step(); break;
                case Op::count: part->sim->active_cells(); break;
                case Op::shuffle: part->sim->shuffle(c.arg); break;
                case Op::counters: part->sim->total_counters(); break;
                case Op::row_means: part->row_means(); break;
                case Op::gather_blocks: part->gather_blocks(c.arg, {}); break;
                case Op::scatter_blocks: part->restore_by_blocks(nullptr, Progress{}, c.arg); break;
                case Op::max_size: part->max_size(); break;
                case Op::grading: part->grading({}, nullptr); break;
                case Op::channel_setup: {
                    std::string text;
                    broadcast_text(comm, text);
                    channel.reset();
                    channel = std::make_unique<ChannelPart>(comm, parse_stored_scene_text(text, "the scene from rank 0"),
                                                            static_cast<int>(c.arg));
                    break;
                }
                case Op::channel_step:
                case Op::channel_counters:
                case Op::channel_row_means:
                case Op::channel_grading:
                case Op::channel_gather:
                case Op::channel_scatter:
                case Op::channel_max_size:
                case Op::channel_finished: channel->serve(static_cast<Op>(c.op), c.arg); break;
                case Op::quit: return;
                default: throw std::logic_error("unknown command " + std::to_string(c.op) + " from rank 0");
            }
        } catch (const ProbabilityError&) {
            // Rank 0 met the same error at the same point and reports it.
        } catch (const SceneError&) {
        } catch (const std::exception& e) {
            std::fprintf(stderr, "grainca: error on an MPI rank: %s\n", e.what());
            MPI_Abort(comm, 1);
        }
    }
}

// What io::BasicRun and io::Series::record ask of a simulation (found by ADL).
inline void grading_of(const Distributed& d, const std::vector<double>& edges, std::int64_t* out) { d.grading(edges, out); }
inline io::RowsOut rows_of(const Distributed& d) { return d.rows(); }
inline double max_size(const Distributed& d) { return d.max_size(); }
inline void restore_from(Distributed& d, const io::RunFile& rf, const std::string& path) {
    d.restore(io::run_lattice(path, rf.scene.lattice.nz, rf.scene.lattice.nx), rf.progress);
}

// Rank 0: tells the others to return from serve().
inline void send_quit(MPI_Comm comm = MPI_COMM_WORLD) {
    MpiCollective::send_command(comm, Command{static_cast<std::int64_t>(Collective::Op::quit), 0});
}

}  // namespace grainca::mpi
