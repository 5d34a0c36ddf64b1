// What a rule is, and the one table of rules (the registry) that everything else
// iterates over: the scene parser and printer, Simulation, the split over MPI ranks,
// the output file, the sweep index, the bindings and the executable's messages.
//
// THE RULE CONTRACT (the one list; ARCHITECTURE.md points here). A rule is one header:
// a class R deriving from Rule that declares
//   table, order                 its scene table, and where a step applies it (ascending)
//   Params                       its parameters (copyable: a Scene holds them in a std::any)
//   parse(Reader&, const Scene&) Params read and checked from its table. Called while the
//                                scene is parsed, in this order: [lattice], [time], [shear],
//                                [initial], then the rules in the registry's order, and only
//                                then [rates], [cycles], [output], [units]. So parse may read
//                                the scene's lattice, time, shear and initial grading, but not
//                                rates.conversion or rates.draw_bits: a bound that needs those
//                                belongs in check() (segregation.c_max <= 2, or <= 1 literal).
//   print(const Params&)         Params written back as its table, in canonical form
//   on(params, scene)            whether it can change anything (else it is never built)
//   streams()                    its random streams (random.hpp: ids never change meaning;
//                                the registry refuses two rules on one)
//   counters()                   its event counters (file attribute and series, Python
//                                property); CounterSpec::if_absent for files that lack one
//   R(params, RuleSetup)         construction for one scene and band
//   apply(StepContext&, counts)  one step: adds its events to counts[0 .. counters().size())
// and may declare, where Rule's default does not fit:
//   check(params, scene)         checks once the whole scene is read (default: none)
//   halo(params)                 the halo rows a band needs on each side (band.hpp; default 1)
//   keys_added_since_0_1_0()     its dotted keys that files of grainca 0.1.0 lack, which such
//                                a file means at their defaults (default: none)
//   start(StepContext&)          once, on the simulation's initial lattice (default: nothing)
//   can_stop and active()        a rule that can reach a state it no longer changes: can_stop
//                                = true and active() counting the cells it could still change
//                                (cycles of crushing wait for 0; default: false, never stops)
//   spans_stations               true for a rule that moves grains between the stations of a
//                                channel ([flow], flow/): a station's Simulation never builds
//                                it; the Channel applies it with StepContext::stations set
//                                (default: false, a rule of one station's lattice)
// RuleRegistry::add<R>() checks each of these at compile time (rule_contract below): a
// missing or mistyped one is a static_assert naming it, not an error deep in a lambda.
// One registration line adds R: register_rule<R>() (rules.hpp lists the shipped rules;
// a test adds its own). SPPARKS registers applications and HOOMD-blue its random
// streams in the same spirit.
// State a rule keeps between steps (comminution's eligibility) is its own business:
// each StepContext carries the lattice's version, which every change bumps, so a rule
// knows when what it remembers no longer describes the lattice.
#pragma once

#include "band.hpp"
#include "lattice.hpp"
#include "params.hpp"
#include "random.hpp"
#include "toml_reader.hpp"

#include <algorithm>
#include <any>
#include <cstdint>
#include <functional>
#include <memory>
#include <set>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

namespace grainca {

struct CounterSpec {
    using IfAbsent = std::function<std::uint64_t(const Scene&, std::int64_t steps)>;
    CounterSpec(std::string name_, std::string long_name_, std::string words_, bool per_step_ = false,
                IfAbsent if_absent_ = {})
        : name(std::move(name_)), long_name(std::move(long_name_)), words(std::move(words_)), per_step(per_step_),
          if_absent(std::move(if_absent_)) {}

    std::string name;       // the file's attribute and series, the Python property
    std::string long_name;  // the series' long_name
    std::string words;      // how a message says it: "segregation swaps"
    // Counted per step (segregation's sub-steps by the process that owns row 0; its
    // pair-row sub-steps skipped by the owner of each pair-row: a sum over processes is
    // the run's) rather than per event: a measure of the work, not an event, so messages
    // and the sweep index leave it out. Files list the per-event counters of all rules
    // first, then the per-step ones.
    bool per_step = false;
    // The value in a file written before the counter existed (from its scene and steps),
    // also for every record (with that record's steps); unset: such a file is refused.
    IfAbsent if_absent;
    // In files only when the scene has its rule's table (0 otherwise), so that a scene
    // without the table writes the file it wrote before the rule existed.
    bool only_with_table = false;
};

struct StreamSpec {
    std::string name;
    Stream id;
};

// The stations of a channel (flow/channel.hpp), as a rule that spans them sees them:
// each station's lattice and seed, in order down the slope, and what the rule leaves
// for the channel to record: per row, the grains that entered station 0 and the grains
// that left the last station in this step, in the order they moved.
// A channel split over processes (mpi/channel.hpp) gives each a block of stations:
// then `outflow` is what leaves the block's last station, and a block that does not
// start the channel draws no inflow (draws_inflow false): its first station's vacated
// columns are left in `vacated`, for the grains the block before sends.
struct Stations {
    std::vector<Lattice*> lattice;
    std::vector<std::uint64_t> seed;
    std::vector<std::vector<double>> inflow, outflow;  // [row][k]
    bool draws_inflow = true;
    std::vector<std::vector<Index>> vacated;  // [row][k], when !draws_inflow
};

// What a rule is built from.
struct RuleSetup {
    const Scene& scene;
    const std::vector<double>& gdot;  // shear_rate(scene)
    const Band& band;                 // the rows this process holds
    bool alone;                       // no other rule is on: nothing else changes the lattice
};

// What one step of a rule sees.
struct StepContext {
    Lattice& s;
    std::uint64_t seed;
    std::uint64_t step;
    int threads;
    const Band& band;
    Collective& coll;
    // Bumped by every change to the lattice (each rule's apply, a shuffle, a restore);
    // a rule's apply leaves the lattice at version + 1.
    std::uint64_t version;
    // A rule that spans stations: every station of the channel (s is station 0's then).
    Stations* stations = nullptr;
};

class Rule {
  public:
    virtual ~Rule() = default;
    virtual void apply(StepContext& ctx, std::uint64_t* counts) = 0;
    // Once, on the simulation's initial lattice (a collective call when split).
    virtual void start(StepContext& /*ctx*/) {}
    // A rule that can reach a state it no longer changes (cycles of crushing wait for
    // it) says so and counts, in active(), the cells of the owned rows it could change.
    static constexpr bool can_stop = false;
    static constexpr bool spans_stations = false;
    virtual std::uint64_t active(const Lattice& /*s*/, int /*threads*/, std::uint64_t /*version*/) { return 1; }

    // Defaults of the declarations above.
    static Index halo(const std::any& /*params*/) { return 1; }
    static std::set<std::string> keys_added_since_0_1_0() { return {}; }
    template <class P>
    static void check(const P& /*params*/, const Scene& /*scene*/) {}
};

// The contract above, checked: each declaration's presence and type, one detector each.
namespace rule_contract {
template <class R, template <class> class Op, class = void>
struct detect : std::false_type {};
template <class R, template <class> class Op>
struct detect<R, Op, std::void_t<Op<R>>> : std::true_type {};
template <class R, template <class> class Op>
constexpr bool has = detect<R, Op>::value;

template <class R>
using table_t = std::enable_if_t<std::is_convertible_v<decltype(R::table), const char*>>;
template <class R>
using order_t = std::enable_if_t<std::is_convertible_v<decltype(R::order), int>>;
template <class R>
using params_t = std::enable_if_t<std::is_copy_constructible_v<typename R::Params>>;
template <class R>
using parse_t = std::enable_if_t<std::is_same_v<decltype(R::parse(std::declval<detail::Reader&>(), std::declval<const Scene&>())),
                                                typename R::Params>>;
template <class R>
using print_t = std::enable_if_t<std::is_convertible_v<decltype(R::print(std::declval<const typename R::Params&>())), TomlTable>>;
template <class R>
using on_t = std::enable_if_t<
    std::is_same_v<decltype(R::on(std::declval<const typename R::Params&>(), std::declval<const Scene&>())), bool>>;
template <class R>
using check_t = std::enable_if_t<
    std::is_void_v<decltype(R::check(std::declval<const typename R::Params&>(), std::declval<const Scene&>()))>>;
template <class R>
using halo_t = std::enable_if_t<std::is_convertible_v<decltype(R::halo(std::declval<const typename R::Params&>())), Index>>;
template <class R>
using keys_t = std::enable_if_t<std::is_same_v<decltype(R::keys_added_since_0_1_0()), std::set<std::string>>>;
template <class R>
using streams_t = std::enable_if_t<std::is_same_v<decltype(R::streams()), std::vector<StreamSpec>>>;
template <class R>
using counters_t = std::enable_if_t<std::is_same_v<decltype(R::counters()), std::vector<CounterSpec>>>;
template <class R>
using can_stop_t = std::enable_if_t<std::is_same_v<std::remove_cv_t<decltype(R::can_stop)>, bool>>;
template <class R>
using spans_t = std::enable_if_t<std::is_same_v<std::remove_cv_t<decltype(R::spans_stations)>, bool>>;
template <class R>
using ctor_t = std::enable_if_t<std::is_constructible_v<R, const typename R::Params&, const RuleSetup&>>;
// &R::active names Rule's own active() unless R declares one.
template <class R>
constexpr bool declares_active = !std::is_same_v<decltype(&R::active), std::uint64_t (Rule::*)(const Lattice&, int, std::uint64_t)>;

// One static_assert per declaration, each naming it; true when all hold.
template <class R>
constexpr bool check() {
    static_assert(std::is_base_of_v<Rule, R>, "rule contract (rule.hpp): a rule derives from grainca::Rule");
    static_assert(has<R, table_t>, "rule contract (rule.hpp): a rule declares static constexpr const char* table (its scene table)");
    static_assert(has<R, order_t>, "rule contract (rule.hpp): a rule declares static constexpr int order (where a step applies it)");
    constexpr bool params = has<R, params_t>;
    static_assert(params, "rule contract (rule.hpp): a rule declares a copyable type Params (using Params = ...)");
    if constexpr (params) {
        static_assert(has<R, parse_t>, "rule contract (rule.hpp): a rule declares static Params parse(detail::Reader&, const Scene&)");
        static_assert(has<R, print_t>, "rule contract (rule.hpp): a rule declares static TomlTable print(const Params&)");
        static_assert(has<R, on_t>, "rule contract (rule.hpp): a rule declares static bool on(const Params&, const Scene&)");
        static_assert(has<R, check_t>,
                      "rule contract (rule.hpp): check is static void check(const Params&, const Scene&) (or Rule's default)");
        static_assert(has<R, halo_t>, "rule contract (rule.hpp): halo is static Index halo(const Params&) (or Rule's default)");
        static_assert(has<R, ctor_t>, "rule contract (rule.hpp): a rule is constructible from (const Params&, const RuleSetup&)");
    }
    static_assert(has<R, streams_t>, "rule contract (rule.hpp): a rule declares static std::vector<StreamSpec> streams()");
    static_assert(has<R, counters_t>, "rule contract (rule.hpp): a rule declares static std::vector<CounterSpec> counters()");
    static_assert(has<R, keys_t>, "rule contract (rule.hpp): keys_added_since_0_1_0 is static std::set<std::string> "
                                  "keys_added_since_0_1_0() (or Rule's default)");
    constexpr bool stop = has<R, can_stop_t>;
    static_assert(stop, "rule contract (rule.hpp): can_stop is static constexpr bool can_stop (or Rule's default)");
    if constexpr (stop)
        static_assert(!R::can_stop || declares_active<R>,
                      "rule contract (rule.hpp): a rule with can_stop = true declares std::uint64_t active(const Lattice&, int, "
                      "std::uint64_t) override");
    static_assert(has<R, spans_t>,
                  "rule contract (rule.hpp): spans_stations is static constexpr bool spans_stations (or Rule's default)");
    static_assert(!std::is_abstract_v<R>, "rule contract (rule.hpp): a rule declares void apply(StepContext&, std::uint64_t*) override");
    if constexpr (params)
        return std::is_base_of_v<Rule, R> && has<R, table_t> && has<R, order_t> && has<R, parse_t> && has<R, print_t> &&
               has<R, on_t> && has<R, check_t> && has<R, halo_t> && has<R, ctor_t> && has<R, streams_t> && has<R, counters_t> &&
               has<R, keys_t> && stop && has<R, spans_t> && !std::is_abstract_v<R>;
    return false;
}
}  // namespace rule_contract

// One row of the registry: a rule's declarations, type-erased.
struct RuleEntry {
    std::string table;
    int order = 0;
    bool can_stop = false;
    bool spans_stations = false;
    std::vector<StreamSpec> streams;
    std::vector<CounterSpec> counters;
    std::set<std::string> keys_added_since_0_1_0;  // dotted; older files mean their defaults
    std::function<std::any(detail::Reader&, const Scene&)> parse;
    std::function<TomlTable(const std::any&)> print;
    std::function<bool(const Scene&)> on;
    std::function<void(const Scene&)> check;
    std::function<Index(const Scene&)> halo;  // for a scene that has the table
    std::function<std::unique_ptr<Rule>(const RuleSetup&)> make;
};

// A counter of the registry, with the rule it belongs to.
struct CounterRef {
    CounterSpec spec;
    std::size_t rule;    // index in RuleRegistry::rules()
    std::size_t local;   // index among its rule's counters
};

class RuleRegistry {
  public:
    static constexpr std::size_t max_counters_per_rule = 8;
    // Adds rule R; a declaration of the contract that R lacks is a compile-time error
    // naming it (rule_contract::check), and nothing below is instantiated then.
    template <class R>
    void add() {
        if constexpr (rule_contract::check<R>()) add_checked<R>();
    }

    // The rules in the order a step applies them. The first use seals the registry.
    const std::vector<RuleEntry>& rules() const {
        seal();
        return rules_;
    }
    // Every counter: the per-event counters of the rules in order, then the per-step ones.
    const std::vector<CounterRef>& counters() const {
        seal();
        return counters_;
    }
    std::size_t counter_index(const std::string& name) const {
        const auto& c = counters();
        for (std::size_t k = 0; k < c.size(); ++k)
            if (c[k].spec.name == name) return k;
        throw std::logic_error("no counter " + name);
    }
    // The streams that no rule owns, then every rule's.
    std::vector<StreamSpec> streams() const {
        std::vector<StreamSpec> s = {{"initial", Stream::initial}, {"shuffle", Stream::shuffle}};
        for (const RuleEntry& r : rules())
            for (const StreamSpec& x : r.streams) s.push_back(x);
        return s;
    }

  private:
    template <class R>
    void add_checked() {
        if (sealed_) throw std::logic_error(std::string("rule ") + R::table + " registered after the rules were first used");
        RuleEntry e;
        e.table = R::table;
        e.order = R::order;
        e.can_stop = R::can_stop;
        e.spans_stations = R::spans_stations;
        e.streams = R::streams();
        e.counters = R::counters();
        if (e.counters.size() > max_counters_per_rule) throw std::logic_error(e.table + " has too many counters");
        e.keys_added_since_0_1_0 = R::keys_added_since_0_1_0();
        using P = typename R::Params;
        e.parse = [](detail::Reader& r, const Scene& sc) { return std::any(R::parse(r, sc)); };
        e.print = [](const std::any& p) { return R::print(std::any_cast<const P&>(p)); };
        e.on = [](const Scene& sc) { return sc.template on<R>(); };
        e.check = [](const Scene& sc) {
            if (const P* p = sc.template params<R>()) R::check(*p, sc);
        };
        e.halo = [](const Scene& sc) { return R::halo(*sc.template params<R>()); };
        e.make = [](const RuleSetup& s) -> std::unique_ptr<Rule> {
            return std::make_unique<R>(*s.scene.template params<R>(), s);
        };
        for (const RuleEntry& o : rules_) {
            if (o.table == e.table) throw std::logic_error("two rules with table " + e.table);
            for (const StreamSpec& a : o.streams)
                for (const StreamSpec& b : e.streams)
                    if (a.id == b.id || a.name == b.name)
                        throw std::logic_error("rules " + o.table + " and " + e.table + " share a stream");
            for (const CounterSpec& a : o.counters)
                for (const CounterSpec& b : e.counters)
                    if (a.name == b.name) throw std::logic_error("rules " + o.table + " and " + e.table + " share counter " + a.name);
        }
        rules_.insert(std::upper_bound(rules_.begin(), rules_.end(), e,
                                       [](const RuleEntry& a, const RuleEntry& b) { return a.order < b.order; }),
                      std::move(e));
    }

    void seal() const {
        if (sealed_) return;
        sealed_ = true;
        for (int per_step = 0; per_step < 2; ++per_step)
            for (std::size_t r = 0; r < rules_.size(); ++r)
                for (std::size_t k = 0; k < rules_[r].counters.size(); ++k)
                    if (rules_[r].counters[k].per_step == static_cast<bool>(per_step))
                        counters_.push_back(CounterRef{rules_[r].counters[k], r, k});
    }

    std::vector<RuleEntry> rules_;
    mutable std::vector<CounterRef> counters_;
    mutable bool sealed_ = false;
};

}  // namespace grainca
