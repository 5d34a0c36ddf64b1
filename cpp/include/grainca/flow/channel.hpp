// A channel ([flow], docs/flow.md): N_c stations down a slope, each a Simulation of the
// scene's column with its own seed (station_seed), and the rules that span stations
// (advection) applied across them. One step: every station takes the step of a closed
// column (stations are independent here: any order, any thread), then advection moves
// grains between them, simultaneously. Every draw is a function of (seed, step,
// station, row, cell), so the bits do not depend on threads.
// Split over MPI ranks (mpi/channel.hpp), each process holds a block of whole stations
// and a StationLink to the others: only advection crosses a block's ends, and it moves
// exactly the grains it would move between two stations of one block, so the bits do
// not depend on the split either.
#pragma once

#include "../simulation.hpp"
#include "advection.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <optional>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace grainca {

// The stations [first, first + count) of a channel a process holds: all of them, or a
// block of a channel split over processes.
struct StationBlock {
    Index first = 0, count = 0;
};

// The other processes of a channel split over them (mpi/channel.hpp), as a step needs
// them; a channel on one process has none.
class StationLink {
  public:
    virtual ~StationLink() = default;
    // Rank 0: tells the others that a step comes, which they then take too.
    virtual void announce_step() = 0;
    // The grains leaving this block's last station (per row, in the order they left) go
    // to the next block; `entering` gets those leaving the block before's, as many per
    // row (every station boundary moves m_i(n)). The block that starts the channel gets
    // the last block's: the channel's outflow.
    virtual void pass(const std::vector<std::vector<double>>& leaving, std::vector<std::vector<double>>& entering) = 0;
    // Whether x holds on every process.
    virtual bool all(bool x) = 0;
    // A step's error, agreed: given this block's first station that refused its step
    // (and why), the message of the first such station of the channel (the one a
    // single process meets first) everywhere it is needed; nothing when none did.
    virtual std::optional<std::string> first_error(const std::optional<std::pair<Index, std::string>>& mine) = 0;
};

// Grains counted per row and size bin since step 0: the outflow's (the deposit) or the
// inflow's. counts[i * bins + k]; bins as the output's gradings (size_bin).
struct Tally {
    std::vector<double> edges;
    std::vector<std::int64_t> counts;

    Tally() = default;
    Tally(std::vector<double> e, Index nz) : edges(std::move(e)), counts(static_cast<std::size_t>(nz) * edges.size(), 0) {}
    Tally(std::vector<double> e, std::vector<std::int64_t> c) : edges(std::move(e)), counts(std::move(c)) {}
    bool empty() const { return edges.empty(); }
    void add(const std::vector<std::vector<double>>& rows) {
        if (edges.empty()) return;
        for (std::size_t i = 0; i < rows.size(); ++i)
            for (double s : rows[i]) ++counts[i * edges.size() + size_bin(edges, s)];
    }
};

class Channel {
  public:
    using Observer = std::function<bool(const Channel&)>;

    explicit Channel(Scene scene, int threads = 0) : Channel(std::move(scene), std::nullopt, threads) {}
    // The form io::BasicRun builds a simulation with: a channel starts from its grading
    // only (a given lattice is refused, as initial.kind = "array" is).
    Channel(Scene scene, std::optional<Lattice> initial, int threads) : Channel(std::move(scene), std::move(initial), threads, {}, nullptr) {}
    // A block of the stations (count 0: all of them), on a process linked to the others'.
    Channel(Scene scene, std::optional<Lattice> initial, int threads, StationBlock block, StationLink* link)
        : scene_(std::move(scene)), link_(link) {
        check_scene(scene_, initial.has_value());
        const FlowParams* fp = scene_.params<Advection>();
        threads_ = threads > 0 ? threads : default_threads();
        if (block.count == 0) block = StationBlock{0, fp->stations};
        if (block.first < 0 || block.count < 1 || block.first + block.count > fp->stations)
            throw std::logic_error("a block of stations outside the channel");
        first_ = block.first;
        const Index n = block.count;
        stations_.reserve(static_cast<std::size_t>(n));
        std::optional<std::pair<Index, std::string>> error;  // a station's start refused (strict segregation)
        for (Index c = 0; c < n; ++c) {
            Scene sc = scene_;
            sc.lattice.seed = station_seed(scene_.lattice.seed, first_ + c);
            try {
                stations_.push_back(std::make_unique<Simulation>(std::move(sc), std::nullopt, threads, true));
            } catch (const SceneError& e) {
                if (!link_) throw;
                error.emplace(first_ + c, e.what());  // the others are told first
                break;
            }
        }
        if (link_)
            if (const std::optional<std::string> e = link_->first_error(error)) throw SceneError(*e);
        const RuleRegistry& reg = rule_registry();
        const std::vector<double> g = shear_rate(scene_);
        const Band whole = Band::whole(scene_.lattice.nz);
        for (std::size_t r = 0; r < reg.rules().size(); ++r) {
            const RuleEntry& e = reg.rules()[r];
            if (!e.spans_stations || !e.on(scene_)) continue;
            Spanning a;
            a.rule = e.make(RuleSetup{scene_, g, whole, false});
            for (std::size_t k = 0; k < reg.counters().size(); ++k)
                if (reg.counters()[k].rule == r) a.counter.push_back(k);
            spanning_.push_back(std::move(a));
        }
        moved_.seed.resize(static_cast<std::size_t>(n));
        for (Index c = 0; c < n; ++c) moved_.seed[static_cast<std::size_t>(c)] = station_seed(scene_.lattice.seed, first_ + c);
        moved_.draws_inflow = first_ == 0;
    }

    // What a channel refuses of the whole scene (before any station is built).
    static void check_scene(const Scene& sc, bool given_lattice) {
        const FlowParams* fp = sc.params<Advection>();
        if (!fp || !sc.has(Advection::table)) throw SceneError("a channel needs a [flow] table");
        if (sc.cycles) throw SceneError("[cycles] cannot be used with [flow]: cycles of crushing need a closed system");
        if (given_lattice) throw SceneError("a channel starts from its [initial] grading, not from a given lattice");
        if (sc.initial.kind == InitialKind::array)
            throw SceneError("initial.kind = \"array\" is not available with [flow] yet: every station starts from a grading");
    }

    const Scene& scene() const { return scene_; }
    // The stations this process holds: all of them, or a block from first_station().
    Index stations() const { return static_cast<Index>(stations_.size()); }
    Index first_station() const { return first_; }
    // Station first_station() + c (its scene carries the station's seed).
    const Simulation& station(Index c) const { return *stations_.at(static_cast<std::size_t>(c)); }
    int threads() const { return threads_; }

    std::int64_t steps() const { return progress_.steps; }
    double time() const { return static_cast<double>(progress_.steps) * scene_.time.dt; }
    std::int64_t cycles_done() const { return 0; }
    // The row means of every station, station after station (station c's row i at c * nz + i).
    std::vector<double> row_mean() const {
        std::vector<double> m;
        m.reserve(static_cast<std::size_t>(stations() * scene_.lattice.nz));
        for (const auto& s : stations_) {
            const std::vector<double> r = s->row_mean();
            m.insert(m.end(), r.begin(), r.end());
        }
        return m;
    }
    // At time.end, or nothing can change any more.
    bool finished() {
        if (progress_.steps >= step_at(*scene_.time.end)) return true;
        return spanning_.empty() && absorbing();
    }
    // A channel has no cycles of crushing (refused with [flow]); io::BasicRun's cycles
    // mode is compiled for every simulation but never reached with a channel.
    std::int64_t run_cycles(std::int64_t, const Observer& = {}) {
        throw std::logic_error("cycles of crushing need a closed system, not a channel");
    }
    // Every rule's counters summed over the stations, and the spanning rules' own.
    const Counters& counters() const { return progress_.counters; }
    const Progress& progress() const { return progress_; }
    // What the last step moved: per row, the grains that entered station 0 and those
    // that left the last station (the outflow), in the order they moved.
    const std::vector<std::vector<double>>& last_inflow() const { return moved_.inflow; }
    const std::vector<std::vector<double>>& last_outflow() const { return moved_.outflow; }
    // From now on, count the outflow and the inflow per row and bin of `edges` (on top of
    // the counts given: a state restored; none: from zero).
    void tally(std::vector<double> edges, std::optional<Tally> outflow = std::nullopt, std::optional<Tally> inflow = std::nullopt) {
        const Index nz = scene_.lattice.nz;
        outflow_ = outflow ? std::move(*outflow) : Tally(edges, nz);
        inflow_ = inflow ? std::move(*inflow) : Tally(edges, nz);
        if (outflow_.edges != edges || inflow_.edges != edges || outflow_.counts.size() != static_cast<std::size_t>(nz) * edges.size() ||
            inflow_.counts.size() != outflow_.counts.size())
            throw std::logic_error("a tally of other bins or rows than the channel's");
    }
    const Tally& outflow_tally() const { return outflow_; }
    const Tally& inflow_tally() const { return inflow_; }
    // Cells of row i that have left the last station by now (as many entered station 0).
    std::int64_t outflow_cells(Index i) const {
        const Advection* a = advection();
        return a ? a->crossed_by(i, static_cast<std::uint64_t>(progress_.steps)) : 0;
    }

    // One step. Returns false, and changes nothing, when nothing can change any more
    // (the grains stand still and every station is absorbing).
    bool step() {
        if (failed_) throw std::logic_error("this channel stopped in the middle of a step after an error and cannot continue");
        if (link_) link_->announce_step();
        if (spanning_.empty() && absorbing()) return false;
        failed_ = true;
        const std::uint64_t n = static_cast<std::uint64_t>(progress_.steps);
        std::optional<std::pair<Index, std::string>> error;
        for (std::size_t c = 0; c < stations_.size(); ++c) {
            Simulation& s = *stations_[c];
            try {
                // Only with the grains standing still can a station stop (it is then a
                // closed column that nothing else touches): it stays as it is, its steps behind.
                if (!s.step()) continue;
            } catch (const ProbabilityError& e) {
                if (!link_) throw;
                error.emplace(first_ + static_cast<Index>(c), e.what());  // the others are told first
                break;
            }
            const Counters& d = s.last_step_counts();
            for (std::size_t k = 0; k < d.size(); ++k) progress_.counters[k] += d[k];
        }
        if (link_)
            if (const std::optional<std::string> e = link_->first_error(error)) throw ProbabilityError(*e);
        if (!spanning_.empty()) {
            moved_.lattice.clear();
            for (auto& s : stations_) moved_.lattice.push_back(&s->lattice_to_change());
            const Band whole = Band::whole(scene_.lattice.nz);
            for (Spanning& a : spanning_) {
                std::uint64_t counts[RuleRegistry::max_counters_per_rule] = {};
                StepContext c{*moved_.lattice[0], scene_.lattice.seed, n, threads_, whole, Collective::single(), 0, &moved_};
                a.rule->apply(c, counts);
                for (std::size_t k = 0; k < a.counter.size(); ++k) progress_.counters[a.counter[k]] += counts[k];
            }
            if (link_) {
                link_->pass(moved_.outflow, entering_);
                if (first_ > 0) Advection::fill_vacated(moved_, entering_);
                else std::swap(moved_.outflow, entering_);  // the last block's: the channel's outflow
            }
            outflow_.add(moved_.outflow);
            inflow_.add(moved_.inflow);
        }
        ++progress_.steps;
        failed_ = false;
        return true;
    }

    // Restores a state of the same scene: every station's lattice, and the channel's
    // progress (its steps and counters, summed over the stations). Nothing else is
    // state: every draw and the flow schedule are functions of the step, so the run
    // goes on bit for bit as if it had never stopped.
    void restore(const std::vector<Lattice>& lattices, const Progress& p) {
        if (static_cast<Index>(lattices.size()) != stations())
            throw std::logic_error("a state of " + std::to_string(lattices.size()) + " stations for a channel of " +
                                   std::to_string(stations()));
        for (std::size_t c = 0; c < stations_.size(); ++c) {
            check_lattice(stations_[c]->scene(), lattices[c]);
            stations_[c]->restore_band(lattices[c], Progress{p.steps, 0, Counters{}});
        }
        progress_ = p;
        moved_.inflow.clear();
        moved_.outflow.clear();
        failed_ = false;
    }

    std::int64_t step_at(double t) const {
        if (const std::optional<std::int64_t> n = whole_steps(t, scene_.time.dt)) return *n;
        return static_cast<std::int64_t>(std::ceil(t / scene_.time.dt));
    }

    // Steps to target_steps (or until nothing can change, or the observer says stop,
    // called about every `interval` seconds and at the end); returns the steps taken.
    std::int64_t run_to_step(std::int64_t target_steps, const Observer& observe = {}, double interval = 0.2) {
        const std::int64_t start = progress_.steps;
        auto next = std::chrono::steady_clock::now();
        const auto every = std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(interval));
        while (progress_.steps < target_steps) {
            if (!step()) break;
            if (observe && std::chrono::steady_clock::now() >= next) {
                next = std::chrono::steady_clock::now() + every;
                if (!observe(*this)) break;
            }
        }
        if (observe) observe(*this);
        return progress_.steps - start;
    }
    std::int64_t run_until(double t, const Observer& observe = {}) { return run_to_step(step_at(t), observe); }
    void run(const Observer& observe = {}) { run_until(*scene_.time.end, observe); }

  private:
    struct Spanning {
        std::unique_ptr<Rule> rule;
        std::vector<std::size_t> counter;  // its counters' places in Counters
    };
    // Every station absorbing (on every process).
    bool absorbing() {
        const bool here = std::all_of(stations_.begin(), stations_.end(), [](const auto& s) { return s->absorbing(); });
        return link_ ? link_->all(here) : here;
    }
    const Advection* advection() const {
        for (const Spanning& a : spanning_)
            if (const Advection* r = dynamic_cast<const Advection*>(a.rule.get())) return r;
        return nullptr;
    }

    Scene scene_;
    StationLink* link_ = nullptr;
    Index first_ = 0;  // the global index of stations_[0]
    std::vector<std::vector<double>> entering_;  // from the block before, each step
    int threads_ = 1;
    std::vector<std::unique_ptr<Simulation>> stations_;
    std::vector<Spanning> spanning_;
    Stations moved_;
    Tally outflow_, inflow_;  // empty until tally()
    Progress progress_;
    bool failed_ = false;
};

}  // namespace grainca
