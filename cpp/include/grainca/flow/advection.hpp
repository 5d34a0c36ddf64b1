// Advection ([flow], docs/flow.md): grains carried downslope from station to station of
// a channel of N_c stations, each a column of N_z x N_x cells, at the rate u_i / dx.
//   r_i = N_x u_i dt / dx cells per step; by the end of step n, C_i(n) = n floor(r_i) +
//   floor(n frac(r_i)) cells of row i have crossed every station boundary, so step n
//   moves m_i(n) = C_i(n + 1) - C_i(n) across each: into station 0 from the inflow, from
//   station c to c + 1, from the last station to the outflow. Every station keeps its
//   N_z x N_x cells; volume is conserved exactly and the flux is exact to one cell.
//   The m leaving columns of a station's row are a uniform random set (Floyd's
//   algorithm, the advection stream keyed by the station's seed), taken in increasing j;
//   the k-th leaving grain of station c fills the k-th vacated column of station c + 1,
//   and station 0's vacated columns take inflow grains drawn from the inflow grading.
//   Each cell leaves with probability m / N_x whatever its past: a chain of well-mixed
//   tanks, whose exact residence-time distribution docs/flow.md derives.
// u_i: "shear" (the integral of |gdot| from the base to the row centre), a number (plug
// flow) or N_z numbers.
#pragma once

#include "../initial.hpp"
#include "../parallel.hpp"
#include "../random.hpp"
#include "../rule.hpp"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace grainca {

enum class VelocityKind { shear, plug, custom };

struct FlowParams {
    Index stations = 1;  // N_c
    double dx = 1.0;     // station spacing, in units of H
    VelocityKind velocity = VelocityKind::shear;
    double plug = 0.0;            // velocity = a number
    std::vector<double> values;   // velocity = N_z numbers
    std::optional<InitialParams> inflow;  // absent: [initial]'s grading
};

// u_i of every row.
inline std::vector<double> flow_velocity(const FlowParams& p, const Scene& sc) {
    const Index nz = sc.lattice.nz;
    if (p.velocity == VelocityKind::custom) return p.values;
    if (p.velocity == VelocityKind::plug) return std::vector<double>(static_cast<std::size_t>(nz), p.plug);
    const std::vector<double> g = shear_rate(sc);
    std::vector<double> u(static_cast<std::size_t>(nz));
    double below = 0;  // sum of |gdot| of the rows below
    for (Index i = 0; i < nz; ++i) {
        u[i] = sc.dz() * (below + 0.5 * std::abs(g[i]));
        below += std::abs(g[i]);
    }
    return u;
}

// The seed of station c: the run's for station 0 (a channel whose grains stand still is,
// at station 0, the closed column of its scene), a key drawn from it for the others.
inline std::uint64_t station_seed(std::uint64_t seed, Index c) {
    if (c == 0) return seed;
    const Words w = philox(seed, static_cast<std::uint64_t>(c), Stream::station, 0, 0, 0);
    return static_cast<std::uint64_t>(w[0]) | (static_cast<std::uint64_t>(w[1]) << 32);
}

// Cells of a row that cross each station boundary in step n (docs/flow.md): rate r in
// cells per step, cumulative n floor(r) + floor(n frac(r)).
class FlowSchedule {
  public:
    explicit FlowSchedule(double rate) : whole_(std::floor(rate)), frac_(rate - std::floor(rate)) {}
    std::int64_t crossed_by(std::uint64_t n) const {
        const double x = static_cast<double>(n);
        return static_cast<std::int64_t>(x * whole_) + static_cast<std::int64_t>(std::floor(x * frac_));
    }
    std::int64_t in_step(std::uint64_t n) const { return crossed_by(n + 1) - crossed_by(n); }

  private:
    double whole_, frac_;
};

// Inflow grain k of row i in step n, drawn from grading g.
// Every row's schedule: r_i = N_x u_i dt / dx cells a step, at most N_x (parse refuses
// u dt / dx > 1; this keeps its rounding from adding a cell). The checks of a file's
// tallies (io/consistency.hpp) use it too.
inline std::vector<FlowSchedule> flow_schedule(const FlowParams& p, const Scene& sc) {
    const double nx = static_cast<double>(sc.lattice.nx);
    std::vector<FlowSchedule> s;
    for (double x : flow_velocity(p, sc)) s.emplace_back(std::min(nx * x * sc.time.dt / p.dx, nx));
    return s;
}

// The largest grain the inflow can bring: the output's grading bins reach it as they reach
// the initial lattice's largest (a coarser inflow counted in the top bin of a fine column
// would give the deposit's grading wrong). powerlaw: U^(1/(3 - alpha)) < 1; two sizes: the larger.
inline double inflow_largest(const FlowParams& p, const Scene& sc) {
    const InitialParams& g = p.inflow ? *p.inflow : sc.initial;
    return g.kind == InitialKind::powerlaw ? 1.0 : std::max(g.small, g.large);
}

inline double inflow_size(const InitialParams& g, Index nz, std::uint64_t seed, std::uint64_t n, Index i, std::uint64_t k) {
    switch (g.kind) {
        case InitialKind::layered:
            return i < static_cast<Index>(std::llround(g.fraction_small * nz)) ? g.small : g.large;
        case InitialKind::bidisperse: {
            const Words w = philox(seed, n, Stream::inflow, 0, static_cast<std::uint64_t>(i), k);
            return u01_53(w[0], w[1]) < g.fraction_small ? g.small : g.large;
        }
        default: {
            const Words w = philox(seed, n, Stream::inflow, 0, static_cast<std::uint64_t>(i), k);
            return std::pow(u01_53(w[0], w[1]), 1.0 / (3.0 - g.alpha));
        }
    }
}

class Advection : public Rule {
  public:
    static constexpr const char* table = "flow";
    static constexpr int order = 40;  // after every rule of a station
    static constexpr bool spans_stations = true;
    using Params = FlowParams;

    static Params parse(detail::Reader& r, const Scene& sc) {
        Params p;
        p.stations = r.integer("stations", 1, 1, std::int64_t(1) << 31);
        p.dx = r.number_at_least("dx", 1.0, 0.0, true);
        const TomlValue* v = r.get("velocity");
        if (!v || (v->is_string() && v->as_string().str == "shear")) {
            p.velocity = VelocityKind::shear;
        } else if (v->is_array()) {
            p.velocity = VelocityKind::custom;
            p.values = r.numbers("velocity");
            if (static_cast<Index>(p.values.size()) != sc.lattice.nz)
                throw SceneError("flow.velocity must hold lattice.nz = " + std::to_string(sc.lattice.nz) + " values (got " +
                                 std::to_string(p.values.size()) + ")");
            for (std::size_t i = 0; i < p.values.size(); ++i)
                if (!(p.values[i] >= 0))
                    throw SceneError("flow.velocity must hold speeds >= 0 (row " + std::to_string(i) + " has " +
                                     detail::show(p.values[i]) + ")");
        } else if (v->is_floating() || v->is_integer()) {
            p.velocity = VelocityKind::plug;
            p.plug = r.number_at_least("velocity", 0.0, 0.0, false);
        } else {
            throw SceneError("flow.velocity must be \"shear\", a number or an array of lattice.nz numbers (got " +
                             (v->is_string() ? detail::shown(v->as_string().str) : detail::type_name(*v)) + ")");
        }
        if (const TomlValue* in = r.get("inflow")) {
            if (!in->is_table()) throw SceneError("flow.inflow must be a table, not " + detail::type_name(*in));
            detail::Reader g(in->as_table(), "flow.inflow");
            p.inflow = read_grading(g, false);
            g.finish();
        }
        // A row cannot send more than a station's row in one step.
        const std::vector<double> u = flow_velocity(p, sc);
        const auto fastest = std::max_element(u.begin(), u.end());
        if (fastest != u.end() && *fastest * sc.time.dt / p.dx > 1.0)
            throw SceneError("flow: row " + std::to_string(fastest - u.begin()) + " moves u dt / dx = " +
                             detail::show(*fastest * sc.time.dt / p.dx) + " of a station per step (at most 1); time.dt must be <= " +
                             detail::show(p.dx / *fastest) + " or flow.dx >= " + detail::show(*fastest * sc.time.dt));
        return p;
    }
    static TomlTable print(const Params& p) {
        TomlTable t{{"stations", static_cast<std::int64_t>(p.stations)}, {"dx", p.dx}};
        if (p.velocity == VelocityKind::shear) t["velocity"] = "shear";
        else if (p.velocity == VelocityKind::plug) t["velocity"] = p.plug;
        else t["velocity"] = TomlValue::array_type(p.values.begin(), p.values.end());
        if (p.inflow) t["inflow"] = grading_table(*p.inflow, false);
        return t;
    }
    static bool on(const Params& p, const Scene& sc) {
        const std::vector<double> u = flow_velocity(p, sc);
        return std::any_of(u.begin(), u.end(), [](double x) { return x > 0; });
    }
    // ([cycles] with [flow] is refused where [cycles] is read: flow cannot stop.)
    static void check(const Params& p, const Scene& sc) {
        if (!p.inflow && sc.initial.kind == InitialKind::array)
            throw SceneError("flow.inflow is needed: [initial] kind = \"array\" is no grading the inflow can be drawn from");
    }
    static std::vector<StreamSpec> streams() {
        return {{"station", Stream::station}, {"advection", Stream::advection}, {"inflow", Stream::inflow}};
    }
    static std::vector<CounterSpec> counters() {
        CounterSpec c{"advected", "cells moved across a station boundary so far (into the outflow included)", "cells advected"};
        c.only_with_table = true;
        return {c};
    }

    Advection(const FlowParams& p, const RuleSetup& s)
        : nz_(s.scene.lattice.nz), nx_(s.scene.lattice.nx), seed_(s.scene.lattice.seed),
          inflow_(p.inflow ? *p.inflow : s.scene.initial) {
        schedule_ = flow_schedule(p, s.scene);
    }

    // The cells of row i that cross each station boundary in step n (at most N_x: parse
    // refuses u dt / dx > 1), and by the start of step n.
    std::int64_t moving(Index i, std::uint64_t n) const { return schedule_[static_cast<std::size_t>(i)].in_step(n); }
    std::int64_t crossed_by(Index i, std::uint64_t n) const { return schedule_[static_cast<std::size_t>(i)].crossed_by(n); }

    void apply(StepContext& c, std::uint64_t* counts) override {
        if (!c.stations) throw std::logic_error("advection needs the stations of its channel");
        Stations& st = *c.stations;
        const Index ns = static_cast<Index>(st.lattice.size());
        st.inflow.assign(static_cast<std::size_t>(nz_), {});
        st.outflow.assign(static_cast<std::size_t>(nz_), {});
        st.vacated.assign(st.draws_inflow ? 0 : static_cast<std::size_t>(nz_), {});
        std::uint64_t moved = 0;
        const int threads = threads_for(static_cast<double>(ns) * static_cast<double>(nz_) * static_cast<double>(nx_), c.threads);
#pragma omp parallel num_threads(threads) reduction(+ : moved)
        {
            std::vector<std::uint8_t> taken(static_cast<std::size_t>(nx_), 0);
            std::vector<Index> here, before;  // leaving columns of station c and c - 1
#pragma omp for schedule(dynamic)
            for (Index i = 0; i < nz_; ++i) {
                const std::int64_t m = moving(i, c.step);
                if (m == 0) continue;
                // From the last station down: each station's grains are read before any
                // enter it, so the step is simultaneous over stations.
                leaving(st.seed[ns - 1], c.step, i, m, taken, here);
                const double* last = st.lattice[ns - 1]->data() + i * nx_;
                std::vector<double>& out = st.outflow[static_cast<std::size_t>(i)];
                for (Index j : here) out.push_back(last[j]);
                for (Index b = ns - 1; b >= 1; --b) {  // the boundary between stations b - 1 and b
                    leaving(st.seed[b - 1], c.step, i, m, taken, before);
                    double* to = st.lattice[b]->data() + i * nx_;
                    const double* from = st.lattice[b - 1]->data() + i * nx_;
                    for (std::int64_t k = 0; k < m; ++k) to[here[k]] = from[before[k]];
                    std::swap(here, before);
                }
                if (!st.draws_inflow) {  // the block before sends them (fill_vacated)
                    st.vacated[static_cast<std::size_t>(i)] = here;
                    moved += static_cast<std::uint64_t>(m) * static_cast<std::uint64_t>(ns);
                    continue;
                }
                double* first = st.lattice[0]->data() + i * nx_;
                std::vector<double>& in = st.inflow[static_cast<std::size_t>(i)];
                for (std::int64_t k = 0; k < m; ++k) {
                    const double x = inflow_size(inflow_, nz_, seed_, c.step, i, static_cast<std::uint64_t>(k));
                    in.push_back(x);
                    first[here[k]] = x;
                }
                moved += static_cast<std::uint64_t>(m) * static_cast<std::uint64_t>(ns);
            }
        }
        counts[0] += moved;
    }

    // A block of stations that does not start the channel: the grains leaving the last
    // station of the block before (`entering`, per row in the order they left) fill its
    // first station's vacated columns, the k-th grain the k-th column, as within a block.
    static void fill_vacated(Stations& st, const std::vector<std::vector<double>>& entering) {
        const Index nx = st.lattice[0]->cols();
        for (std::size_t i = 0; i < st.vacated.size(); ++i) {
            const std::vector<Index>& to = st.vacated[i];
            if (entering[i].size() != to.size()) throw std::logic_error("a block of stations sent another number of grains than its schedule");
            double* first = st.lattice[0]->data() + static_cast<Index>(i) * nx;
            for (std::size_t k = 0; k < to.size(); ++k) first[to[k]] = entering[i][k];
        }
    }

  private:
    // The m leaving columns of a station's row, in increasing j: Floyd's uniform m-subset
    // of 0..nx-1, draw k choosing in 0..nx-m+k. `taken` is all zero before and after.
    void leaving(std::uint64_t seed, std::uint64_t n, Index i, std::int64_t m, std::vector<std::uint8_t>& taken,
                 std::vector<Index>& out) const {
        out.clear();
        for (std::int64_t k = 0; k < m; ++k) {
            const Index t = nx_ - m + k;
            const Words w = philox(seed, n, Stream::advection, 0, static_cast<std::uint64_t>(i), static_cast<std::uint64_t>(k));
            Index r = static_cast<Index>(below(static_cast<std::uint64_t>(t + 1), w[0], w[1]));
            if (taken[static_cast<std::size_t>(r)]) r = t;
            taken[static_cast<std::size_t>(r)] = 1;
            out.push_back(r);
        }
        std::sort(out.begin(), out.end());
        for (Index j : out) taken[static_cast<std::size_t>(j)] = 0;
    }

    Index nz_, nx_;
    std::uint64_t seed_;
    InitialParams inflow_;
    std::vector<FlowSchedule> schedule_;
};

}  // namespace grainca
