// One simulation: a scene, its lattice, and the rules the scene switches on.
// A step applies the registry's rules (rules.hpp) in their order: comminution, then
// segregation (two half-steps), then mixing (two half-steps); a rule the scene leaves
// out is never constructed and costs nothing.
// Everything a step reads is here or in the scene: there is no global state.
// Split across processes (band.hpp, mpi/), each process holds a Simulation of its
// band; the public calls that need the others announce themselves through the
// Collective, so that the other processes make the same call at the same point.
#pragma once

#include "band.hpp"
#include "cycles.hpp"
#include "initial.hpp"
#include "params.hpp"
#include "rules.hpp"

#include <chrono>
#include <cmath>
#include <functional>
#include <memory>
#include <optional>
#include <vector>

namespace grainca {

// The event counters of every rule of the registry (rule_registry().counters()), in
// its order; a rule that is off keeps its counters at 0. Segregation's sub-steps are
// counted on the process that owns row 0, so the sum over processes is the run's.
struct Counters {
    std::vector<std::uint64_t> values = std::vector<std::uint64_t>(rule_registry().counters().size(), 0);

    std::size_t size() const { return values.size(); }
    std::uint64_t& operator[](std::size_t k) { return values[k]; }
    std::uint64_t operator[](std::size_t k) const { return values[k]; }
    std::uint64_t operator[](const std::string& name) const { return values[rule_registry().counter_index(name)]; }
    bool operator==(const Counters& o) const { return values == o.values; }
};

// What a checkpoint must hold besides the scene and the lattice.
struct Progress {
    std::int64_t steps = 0;
    std::int64_t cycles_done = 0;
    Counters counters;
};

class Simulation {
  public:
    // Called about every `interval` of wall time during a run and once at its end;
    // returning false stops the run after the current step.
    using Observer = std::function<bool(const Simulation&)>;

    // `station`: one station of a channel ([flow], flow/channel.hpp), which applies the
    // rules that span stations itself; a scene with such a rule on is refused otherwise.
    explicit Simulation(Scene scene, std::optional<Lattice> initial = std::nullopt, int threads = 0, bool station = false)
        : scene_(std::move(scene)), band_(Band::whole(scene_.lattice.nz)), station_(station) {
        set_threads(threads);
        if (initial) {
            check_lattice(scene_, *initial);
            s_ = std::move(*initial);
        } else {
            s_ = initial_lattice(scene_);
        }
        build_rules();
    }

    // One process's part of a lattice split into bands: `local` holds the band's rows
    // (owned and halo), `coll` links it to the other processes, which must construct
    // theirs at the same time (the segregation check on the initial state is collective).
    Simulation(Scene scene, Lattice local, const Band& band, Collective& coll, int threads)
        : scene_(std::move(scene)), band_(band), coll_(&coll) {
        set_threads(threads);
        if (local.rows() != band.rows || local.cols() != scene_.lattice.nx || band.nz != scene_.lattice.nz)
            throw std::logic_error("a band of " + std::to_string(local.rows()) + " x " + std::to_string(local.cols()) +
                                   " cells does not fit its scene");
        s_ = std::move(local);
        build_rules();
    }

  private:
    // The rules the scene switches on, in the registry's order, each with the places of
    // its counters among all counters.
    void build_rules() {
        const std::vector<double> g = shear_rate(scene_);
        const RuleRegistry& reg = rule_registry();
        std::vector<std::size_t> on;
        for (std::size_t r = 0; r < reg.rules().size(); ++r)
            if (reg.rules()[r].on(scene_)) on.push_back(r);
        closed_ = !on.empty();
        for (std::size_t r : on) {
            const RuleEntry& e = reg.rules()[r];
            closed_ = closed_ && e.can_stop;
            // The channel applies it across its stations; it still changes this lattice
            // (so no other rule is alone, nor the system closed).
            if (e.spans_stations) {
                if (!station_)
                    throw SceneError("a scene with [" + e.table + "] is a channel of stations (docs/flow.md), which "
                                     "grainca::Channel runs; one Simulation (the executable's and Python's, so far) cannot");
                continue;
            }
            can_stop_ = can_stop_ || e.can_stop;
            Active a;
            a.rule = e.make(RuleSetup{scene_, g, band_, on.size() == 1});
            a.can_stop = e.can_stop;
            a.counter.assign(e.counters.size(), 0);
            for (std::size_t k = 0; k < reg.counters().size(); ++k)
                if (reg.counters()[k].rule == r) a.counter[reg.counters()[k].local] = k;
            rules_.push_back(std::move(a));
        }
        for (Active& a : rules_) {
            StepContext c = context(0);
            a.rule->start(c);
        }
    }

  public:
    const Scene& scene() const { return scene_; }
    // The lattice this process holds: all of it, unless it is split into bands.
    const Lattice& lattice() const { return s_; }
    const Band& band() const { return band_; }
    int threads() const { return requested_threads_; }
    // Chosen while it runs (0 was asked for: ThreadChoice), or fixed.
    bool threads_auto() const { return auto_threads_; }
    // The threads the next step runs on: one for a lattice below parallel_min_cells;
    // with threads_auto(), what ThreadChoice measured to be faster.
    int threads_used() const { return auto_threads_ ? choice_.threads() : threads_; }
    const ThreadChoice& thread_choice() const { return choice_; }
    // t > 0: exactly t threads (one below parallel_min_cells); 0: up to all, chosen by
    // measuring as it runs (a lattice split over processes takes all: its steps wait
    // on the others, which would spoil the measure).
    void set_threads(int t) {
        requested_threads_ = t > 0 ? t : default_threads();
        threads_ = threads_for(static_cast<double>(scene_.lattice.nz) * static_cast<double>(scene_.lattice.nx),
                               requested_threads_);
        auto_threads_ = t <= 0 && coll_ == &Collective::single() && threads_ > 1;
        choice_ = auto_threads_ ? ThreadChoice(threads_) : ThreadChoice();
    }

    std::int64_t steps() const { return progress_.steps; }
    double time() const { return static_cast<double>(progress_.steps) * scene_.time.dt; }
    std::int64_t cycles_done() const { return progress_.cycles_done; }
    const Counters& counters() const { return progress_.counters; }
    const Progress& progress() const { return progress_; }
    // What the last step taken added to each counter (all 0 before the first): on the
    // process that owns row 0, last_step_counts()["segregation_substeps"] is that step's
    // segregation sub-steps k, as counters() holds their sum.
    const Counters& last_step_counts() const { return last_step_; }
    // The rule R of this simulation (nullptr: the scene does not switch it on).
    template <class R>
    const R* rule() const {
        for (const Active& a : rules_)
            if (const R* r = dynamic_cast<const R*>(a.rule.get())) return r;
        return nullptr;
    }

    std::vector<double> row_mean() const { return row_means(s_); }

    // The lattice, for a change from outside the rules (a channel's advection moves
    // grains between stations): its version moves on, so what the rules remember of it
    // is judged again.
    Lattice& lattice_to_change() {
        ++version_;
        return s_;
    }

    // Every rule on can stop (comminution alone) and none can change a cell: nothing
    // will ever change again.
    bool absorbing() {
        if (!closed_) return false;
        return active_cells() == 0;
    }
    // Cells that could change now, for the rules on that can stop (comminution's
    // breakable cells; 0 when none is on).
    std::uint64_t active_cells() {
        if (!can_stop_) return 0;
        coll_->announce(Collective::Op::count);
        return coll_->sum(local_active());
    }

    // The counters of all the bands (a collective call when split).
    Counters total_counters() {
        coll_->announce(Collective::Op::counters);
        Counters c = progress_.counters;
        for (std::size_t k = 0; k < c.size(); ++k) c[k] = coll_->sum(c[k]);
        return c;
    }

    // One step. Returns false, and changes nothing, at an absorbing state.
    bool step() {
        guard();
        coll_->announce(Collective::Op::step);
        failed_ = true;  // cleared on success: an exception mid-step leaves the state unusable
        if (closed_ && coll_->sum(local_active()) == 0) {
            failed_ = false;
            return false;
        }
        const auto t0 = auto_threads_ ? std::chrono::steady_clock::now() : std::chrono::steady_clock::time_point{};
        if (auto_threads_) threads_ = choice_.threads();
        for (Active& a : rules_) {
            std::uint64_t counts[max_counters] = {};
            StepContext c = context(static_cast<std::uint64_t>(progress_.steps));
            a.rule->apply(c, counts);
            ++version_;
            for (std::size_t k = 0; k < a.counter.size(); ++k) {
                progress_.counters[a.counter[k]] += counts[k];
                last_step_[a.counter[k]] = counts[k];
            }
        }
        ++progress_.steps;
        failed_ = false;
        if (auto_threads_) choice_.took(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
        return true;
    }

    // Steps until `steps()` reaches target_steps, an absorbing state, or the observer says stop.
    // Returns the number of steps taken.
    std::int64_t run_to_step(std::int64_t target_steps, const Observer& observe = {}, double interval = 0.2) {
        guard();
        const std::int64_t start = progress_.steps;
        if (rules_.empty()) {
            progress_.steps = std::max(progress_.steps, target_steps);  // nothing to draw, nothing to change
        } else {
            Clock clock(interval);
            while (progress_.steps < target_steps) {
                if (!step()) break;
                if (observe && clock.due() && !observe(*this)) break;
            }
        }
        if (observe) observe(*this);
        return progress_.steps - start;
    }

    // The step count at model time t: round(t / dt) when t is a whole number of
    // steps to within rounding, otherwise the first step at or after t.
    std::int64_t step_at(double t) const { return grainca::step_at(t, scene_.time.dt); }

    std::int64_t run_until(double t, const Observer& observe = {}) { return run_to_step(step_at(t), observe); }

    // Cycles of crushing: crush to the absorbing state, then shuffle every row if
    // another cycle follows. Runs `n` cycles (fewer if the scene's count or time.end
    // comes first); returns the number completed.
    std::int64_t run_cycles(std::int64_t n, const Observer& observe = {}) {
        guard();
        if (!scene_.cycles) throw SceneError("this scene has no [cycles] table");
        const std::int64_t total = scene_.cycles->count;
        const std::int64_t cap = scene_.time.end ? step_at(*scene_.time.end) : INT64_MAX;
        const std::int64_t start = progress_.cycles_done;
        Clock clock(0.2);
        while (progress_.cycles_done < std::min(total, start + n) && progress_.steps < cap) {
            bool stopped = false;
            while (progress_.steps < cap) {
                if (!step()) break;
                if (observe && clock.due() && !observe(*this)) { stopped = true; break; }
            }
            if (stopped || progress_.steps >= cap) break;
            ++progress_.cycles_done;
            if (progress_.cycles_done < total) shuffle(progress_.cycles_done);
            if (observe && clock.due() && !observe(*this)) break;
        }
        if (observe) observe(*this);
        return progress_.cycles_done - start;
    }

    // The whole scene: to time.end, or through all its cycles of crushing.
    void run(const Observer& observe = {}) {
        if (scene_.cycles) run_cycles(scene_.cycles->count, observe);
        else run_until(*scene_.time.end, observe);
    }

    bool finished() {
        if (scene_.cycles) return progress_.cycles_done >= scene_.cycles->count ||
                                  (scene_.time.end && progress_.steps >= step_at(*scene_.time.end));
        return progress_.steps >= step_at(*scene_.time.end) || absorbing();
    }

    // The shuffle of every row after cycle `cycle` of crushing.
    void shuffle(std::int64_t cycle) {
        if (!closed_) throw std::logic_error("cycles of crushing need a closed system");
        coll_->announce(Collective::Op::shuffle, cycle);
        shuffle_rows(s_, scene_.lattice.seed, static_cast<std::uint64_t>(cycle), threads_, band_);
        progress_.cycles_done = cycle;
        ++version_;
    }

    // Restores a state written by a checkpoint of the same scene (the whole lattice).
    void restore(const Lattice& s, const Progress& p) {
        check_lattice(scene_, s);
        restore_band(s, p);
    }
    // Restores this process's band: all of the lattice, or (a split run reads its
    // checkpoint block by block: mpi/distributed.hpp) the band's rows, halos included.
    // Copied into the lattice's own buffer, which never moves (Python views it).
    void restore_band(const Lattice& local, const Progress& p) {
        if (local.rows() != band_.rows || local.cols() != scene_.lattice.nx)
            throw std::logic_error("a band of " + std::to_string(local.rows()) + " x " + std::to_string(local.cols()) +
                                   " cells does not fit its scene");
        s_ = local;
        progress_ = p;
        last_step_ = Counters{};  // no step taken from the restored state yet
        failed_ = false;
        ++version_;
    }

  private:
    struct Clock {
        using C = std::chrono::steady_clock;
        explicit Clock(double seconds) : every(seconds), next(C::now()) { next += dur(); }
        bool due() {
            const auto now = C::now();
            if (now < next) return false;
            next = now + dur();
            return true;
        }
        C::duration dur() const { return std::chrono::duration_cast<C::duration>(std::chrono::duration<double>(every)); }
        double every;
        C::time_point next;
    };

    void guard() const {
        if (failed_) throw std::logic_error("this simulation stopped in the middle of a step after an error and cannot continue");
    }

    StepContext context(std::uint64_t step) {
        return StepContext{s_, scene_.lattice.seed, step, threads_, band_, *coll_, version_};
    }
    std::uint64_t local_active() {
        std::uint64_t n = 0;
        for (Active& a : rules_)
            if (a.can_stop) n += a.rule->active(s_, threads_, version_);
        return n;
    }

    static constexpr std::size_t max_counters = RuleRegistry::max_counters_per_rule;
    struct Active {
        std::unique_ptr<Rule> rule;
        bool can_stop = false;
        std::vector<std::size_t> counter;  // its counters' places in Counters
    };

    Scene scene_;
    Band band_;
    bool station_ = false;  // a station of a channel (flow/channel.hpp)
    Collective* coll_ = &Collective::single();
    int requested_threads_ = 1;
    int threads_ = 1;  // what the loops use
    bool auto_threads_ = false;
    ThreadChoice choice_;
    Lattice s_;
    Progress progress_;
    Counters last_step_;  // last_step_counts()
    bool failed_ = false;
    std::vector<Active> rules_;
    bool closed_ = false;        // every rule on can stop, and one is on
    bool can_stop_ = false;      // some rule on can stop
    std::uint64_t version_ = 0;  // of the lattice: bumped by every change (rule.hpp)
};

}  // namespace grainca
