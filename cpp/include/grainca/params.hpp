// The parameters of a scene, in the paper's symbols. Filled from TOML (scene.hpp)
// by the executable and, through the same parser, by Python; checked once.
#pragma once

#include "lattice.hpp"

#include <algorithm>
#include <any>
#include <cmath>
#include <cstdint>
#include <map>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace grainca {

// A number as an error message shows it.
inline std::string show_number(double x) {
    std::ostringstream os;
    os.precision(6);
    os << x;
    return os.str();
}

// Bad input: a message that names the parameter and, where one exists, its bound.
struct SceneError : std::invalid_argument {
    using std::invalid_argument::invalid_argument;
};

// A key or table the schema does not have. Which keys exist depends only on the
// shape of a scene, never on its values, so a sweep (sweep.hpp) tells this apart
// from a bad value: it is a fault of the sweep file, not of one member.
struct UnknownKeyError : SceneError {
    UnknownKeyError(const std::string& message, std::string key_) : SceneError(message), key(std::move(key_)) {}
    std::string key;  // dotted ("lattice.sede"), or the name of an unknown top-level table
};

// A per-step probability above 1 (literal conversion), or a calibrated
// segregation rate that no probability can represent.
struct ProbabilityError : SceneError {
    using SceneError::SceneError;
};

enum class Conversion { calibrated, literal };
enum class ShearProfile { simple, inclined, custom };
enum class InitialKind { powerlaw, bidisperse, layered, array };
enum class Order { random, sorted };

struct LatticeParams {
    Index nz = 100;
    Index nx = 1000;
    std::uint64_t seed = 1;
};

struct TimeParams {
    double dt = 0.01;
    std::optional<double> end;  // required unless the scene has [cycles]
};

// The number of steps of `dt` that model time `t` is, if it is a whole number of them
// (to a relative 1e-9, the rounding of t / dt); nullopt if it falls between two steps.
inline std::optional<std::int64_t> whole_steps(double t, double dt) {
    const double n = t / dt;
    const double r = std::round(n);
    if (std::abs(n - r) <= 1e-9 * std::max(1.0, r)) return static_cast<std::int64_t>(r);
    return std::nullopt;
}

// The step count at model time t: t / dt when it is a whole number of steps, else the
// first step after t. Every schedule (the end, the records, the snapshots) is read so,
// whichever front end computes it (grainca._core.step_at for Python's).
inline std::int64_t step_at(double t, double dt) {
    if (const std::optional<std::int64_t> n = whole_steps(t, dt)) return *n;
    return static_cast<std::int64_t>(std::ceil(t / dt));
}

struct ShearParams {
    ShearProfile profile = ShearProfile::simple;
    std::vector<double> values;  // custom profile, N_z values
};

struct InitialParams {
    InitialKind kind = InitialKind::powerlaw;
    double alpha = -2.0;
    Order order = Order::random;
    double small = 0.5;
    double large = 1.0;
    double fraction_small = 0.5;
};

struct CyclesParams {
    std::int64_t count = 500;
};

struct OutputParams {
    std::optional<double> every;
    std::optional<double> checkpoint_every;
    std::vector<double> snapshots;
};

// [units] (docs/scenes.md): what one model unit is in the world, for the file's
// attributes and the figures' axes. The model stays dimensionless: nothing a step
// computes reads these. Each is a UDUNITS string, "0.1 m" (a number and a unit) or
// "s"; empty: not given.
struct UnitsParams {
    std::string H;     // the layer depth H (z / H in the model)
    std::string time;  // the model's unit of time
    std::string size;  // a grainsize of 1
    bool empty() const { return H.empty() && time.empty() && size.empty(); }
};

struct Scene {
    std::string description;
    LatticeParams lattice;
    TimeParams time;
    ShearParams shear;
    InitialParams initial;
    // Each rule's parameters (rule.hpp), by its table name; absent: the rule is off.
    std::map<std::string, std::any> rules;
    Conversion conversion = Conversion::calibrated;
    // Bits of Philox a dense decision reads first (rates.draw_bits, docs/model.md): 16 (a
    // 16-bit half per pair, 16 more from a tie stream only when they cannot decide, so the
    // decision is exactly the 32-bit one of the word they make) or 32 (a word per pair, the
    // only layout of grainca <= 0.2.0 and what a stored scene without the key means).
    int draw_bits = 16;
    std::optional<CyclesParams> cycles;
    OutputParams output;
    UnitsParams units;

    double dz() const { return 1.0 / static_cast<double>(lattice.nz); }
    bool has(const std::string& table) const { return rules.count(table) != 0; }
    // Rule R's parameters (nullptr: the scene has no such table), to read or to change.
    template <class R>
    const typename R::Params* params() const {
        auto it = rules.find(R::table);
        return it == rules.end() ? nullptr : std::any_cast<typename R::Params>(&it->second);
    }
    template <class R>
    typename R::Params* params() {
        auto it = rules.find(R::table);
        return it == rules.end() ? nullptr : std::any_cast<typename R::Params>(&it->second);
    }
    // A rule that is present but cannot change anything (a zero coefficient, or one
    // row for a rule between rows) is as good as absent.
    template <class R>
    bool on() const {
        const typename R::Params* p = params<R>();
        return p && R::on(*p, *this);
    }
};

// gdot_i for every row.
inline std::vector<double> shear_rate(const Scene& sc) {
    const Index nz = sc.lattice.nz;
    std::vector<double> g(static_cast<std::size_t>(nz), 1.0);
    if (sc.shear.profile == ShearProfile::inclined)
        for (Index i = 0; i < nz; ++i) g[i] = std::sqrt(1.0 - row_centre(i, nz));
    else if (sc.shear.profile == ShearProfile::custom)
        g = sc.shear.values;
    return g;
}

}  // namespace grainca
