// One simulation on P MPI ranks. Rank 0 runs the program (the command line, the run
// schedule, every file); the other ranks serve(): each call rank 0 makes that needs
// them is announced (band.hpp's Collective::announce), and they make the same call on
// their band at the same point. Rank 0 holds a Distributed, which looks to io::BasicRun
// like a Simulation of the whole lattice. A record's row means and gradings are
// computed by the ranks that hold the rows and gathered to rank 0; snapshots,
// checkpoints and the output gather the lattice itself. Rank 0 writes every file
// with the same code as without MPI, so the format is the same (docs/hpc.md).
// Errors: a scene error is found on rank 0 before anything is announced; an error
// inside a step (segregation too fast) is judged on agreed values, so every rank
// meets it at once; rank 0 reports it and the others wait for the next command.
#pragma once

#include "../io/output.hpp"
#include "../scene.hpp"
#include "../simulation.hpp"
#include "collective.hpp"

#include <functional>
#include <memory>
#include <optional>
#include <string>

namespace grainca::mpi {

inline void broadcast_text(MPI_Comm comm, std::string& text) {
    std::int64_t n = static_cast<std::int64_t>(text.size());
    check(MPI_Bcast(&n, 1, MPI_INT64_T, 0, comm), "sending the scene");
    text.resize(static_cast<std::size_t>(n));
    check(MPI_Bcast(text.data(), static_cast<int>(n), MPI_CHAR, 0, comm), "sending the scene");
}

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

    // The owned rows' means, by the same sum as row_means(), gathered to rank 0.
    std::vector<double> row_means() const {
        const Band& b = sim->band();
        const Lattice& s = sim->lattice();
        const Index nx = s.cols();
        std::vector<double> own(static_cast<std::size_t>(b.end - b.first)), whole;
        for (Index i = b.first; i < b.end; ++i)
            own[i - b.first] = row_sum(s.data() + (i - b.offset) * nx, nx) / static_cast<double>(nx);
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

    // The whole lattice, gathered from the bands (a collective call).
    const Lattice& lattice() const {
        sim().gather_lattice(whole_);
        return whole_;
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
    void restore(const Lattice& s, const Progress& p) { sim().restore(s, p); }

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
    mutable Lattice whole_;
};

// The other ranks: make rank 0's calls until it says quit.
inline void serve(MPI_Comm comm = MPI_COMM_WORLD) {
    std::unique_ptr<Part> part;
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
                    part = std::make_unique<Part>(comm, parse_scene_text(text, "the scene from rank 0"), nullptr,
                                                  scatter != 0, static_cast<int>(c.arg));
                    break;
                }
                case Op::step: part->sim->step(); break;
                case Op::count: part->sim->active_cells(); break;
                case Op::gather: {
                    Lattice none;
                    part->sim->gather_lattice(none);
                    break;
                }
                case Op::restore: part->sim->receive_state(nullptr, Progress{}); break;
                case Op::shuffle: part->sim->shuffle(c.arg); break;
                case Op::counters: part->sim->total_counters(); break;
                case Op::row_means: part->row_means(); break;
                case Op::grading: part->grading({}, nullptr); break;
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

// A record's gradings: computed on the bands (io::Series::record finds this by ADL).
inline void grading_of(const Distributed& d, const std::vector<double>& edges, std::int64_t* out) { d.grading(edges, out); }

// Rank 0: tells the others to return from serve().
inline void send_quit(MPI_Comm comm = MPI_COMM_WORLD) {
    MpiCollective::send_command(comm, Command{static_cast<std::int64_t>(Collective::Op::quit), 0});
}

}  // namespace grainca::mpi
