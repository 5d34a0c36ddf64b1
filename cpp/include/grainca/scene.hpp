// Scene schema v1: TOML text <-> Scene, with every check a scene needs before a
// lattice exists. The executable and the Python module both come through here,
// so there is one set of rules for what is valid. Errors name the key
// ("comminution.beta") and, where one exists, the admissible bound.
#pragma once

#include "rules.hpp"
#include "toml_reader.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iomanip>
#include <map>
#include <set>
#include <sstream>
#include <string>

namespace grainca {

constexpr std::int64_t scene_schema_version = 1;

namespace detail {
// A [units] value: a UDUNITS string, "0.1 m" (a positive number, then the unit) or "m".
// The unit itself is the reader's to understand (cfchecks, cf-units): it is written as
// given into the file's units attributes, so it only has to be one printable line.
inline std::string unit_text(Reader& r, const std::string& k) {
    const TomlValue* v = r.get(k);
    if (!v) return "";
    if (!v->is_string()) throw SceneError(r.key(k) + " must be a string such as \"0.1 m\" or \"s\", not " + type_name(*v));
    const std::string u = v->as_string().str;
    const bool printable = std::all_of(u.begin(), u.end(), [](char c) { return static_cast<unsigned char>(c) >= 0x20 && c != 0x7f; });
    if (u.empty() || u.size() > 64 || !printable || u.front() == ' ' || u.back() == ' ')
        throw SceneError(r.key(k) + " must be one line of at most 64 characters such as \"0.1 m\" (got \"" + u + "\")");
    char* end = nullptr;
    const double x = std::strtod(u.c_str(), &end);
    if (end != u.c_str()) {
        if (!(std::isfinite(x) && x > 0) || *end != ' ' || end[1] == '\0')
            throw SceneError(r.key(k) + " must be a positive number and a unit, as \"0.1 m\", or a unit (got \"" + u + "\")");
    }
    return u;
}
}  // namespace detail

inline Scene parse_scene(const TomlValue& root_value) {
    using namespace detail;
    if (!root_value.is_table()) throw SceneError("a scene must be a table");
    const TomlTable& root = root_value.as_table();
    const std::vector<RuleEntry>& rules = rule_registry().rules();
    std::set<std::string> tables = {"lattice", "time", "shear", "initial", "rates", "cycles", "output", "units"};
    for (const RuleEntry& e : rules) tables.insert(e.table);
    Scene sc;
    for (const auto& kv : root) {
        if (kv.first == "schema") {
            if (!kv.second.is_integer() || kv.second.as_integer() != scene_schema_version)
                throw SceneError("schema must be the integer " + std::to_string(scene_schema_version));
        } else if (kv.first == "description") {
            if (!kv.second.is_string()) throw SceneError("description must be a string, not " + type_name(kv.second));
            sc.description = kv.second.as_string().str;
            // The output's title attribute holds it as a C string, which a NUL would end.
            if (sc.description.find('\0') != std::string::npos)
                throw SceneError("description must not contain the character U+0000 (NUL): " + shown(sc.description));
        } else if (kv.first == "sweep" && kv.second.is_table()) {
            throw SceneError("a sweep file ([sweep] and a base scene), not a scene: run it with grainca sweep FILE -o DIR "
                             "or grainca.sweep(FILE, DIR) (docs/sweeps.md)");
        } else if (!tables.count(kv.first)) {
            // A table is compared with the tables, anything else with every top-level name.
            std::vector<std::string> names(tables.begin(), tables.end());
            if (!kv.second.is_table()) names.insert(names.begin(), {"schema", "description"});
            const std::string hint = did_you_mean(kv.first, names, [&](const std::string& c) {
                return kv.second.is_table() ? "[" + c + "]" : tables.count(c) ? "[" + c + "]" : c;
            });
            throw UnknownKeyError((kv.second.is_table() ? "unknown table [" + shown_key(kv.first) + "]" : "unknown key " + shown_key(kv.first)) + hint,
                                  kv.first);
        }
    }

    {
        Reader r(*table(root, "lattice", true), "lattice");
        sc.lattice.nz = r.integer("nz", 100, 1, std::int64_t(1) << 31);
        sc.lattice.nx = r.integer("nx", 1000, 1, std::int64_t(1) << 33);
        sc.lattice.seed = static_cast<std::uint64_t>(r.integer("seed", 1, 0, INT64_MAX));
        r.finish();
        if (static_cast<double>(sc.lattice.nz) * static_cast<double>(sc.lattice.nx) > 0x1p36)
            throw SceneError("lattice.nz * lattice.nx must be at most 2^36 cells");
    }
    const bool has_cycles = root.count("cycles") != 0;
    {
        Reader r(*table(root, "time", true), "time");
        sc.time.dt = r.number_at_least("dt", 0.01, 0.0, true);
        if (r.has("end")) sc.time.end = r.number_at_least("end", 0.0, 0.0, true);
        else r.get("end");
        r.finish();
        if (!sc.time.end && !has_cycles) throw SceneError("time.end is required (unless the scene has [cycles])");
        if (sc.time.end && *sc.time.end / sc.time.dt > 0x1p52)
            throw SceneError("time.end / time.dt must be at most 2^52 steps");
    }
    if (const TomlTable* t = table(root, "shear", false)) {
        Reader r(*t, "shear");
        const TomlValue* p = r.get("profile");
        if (p && p->is_array()) {
            sc.shear.profile = ShearProfile::custom;
            sc.shear.values = r.numbers("profile");
            if (static_cast<Index>(sc.shear.values.size()) != sc.lattice.nz)
                throw SceneError("shear.profile must hold lattice.nz = " + std::to_string(sc.lattice.nz) +
                                 " values (got " + std::to_string(sc.shear.values.size()) + ")");
        } else {
            const std::string s = r.choice("profile", "simple", {"simple", "inclined"});
            sc.shear.profile = s == "inclined" ? ShearProfile::inclined : ShearProfile::simple;
        }
        r.finish();
    }
    {
        Reader r(*table(root, "initial", true), "initial");
        sc.initial = read_grading(r, true);
        r.finish();
    }
    // The rules' tables, in the registry's order. The parse order is part of the rule
    // contract (rule.hpp): a rule's parse sees [lattice], [time], [shear] and [initial],
    // not [rates], [cycles], [output] or [units], which are read below; a bound that needs
    // them is the rule's check(), run at the end (segregation.c_max against the
    // conversion). Reordering would change which error a scene with several reports.
    for (const RuleEntry& e : rules)
        if (const TomlTable* t = table(root, e.table, false)) {
            Reader r(*t, e.table);
            std::any p = e.parse(r, sc);
            r.finish();
            sc.rules[e.table] = std::move(p);
        }
    if (const TomlTable* t = table(root, "rates", false)) {
        Reader r(*t, "rates");
        sc.conversion = r.choice("conversion", "calibrated", {"calibrated", "literal"}) == "literal"
                            ? Conversion::literal : Conversion::calibrated;
        const std::int64_t bits = r.integer("draw_bits", 16, INT64_MIN, INT64_MAX);
        if (bits != 16 && bits != 32) throw SceneError("rates.draw_bits must be 16 or 32 (got " + std::to_string(bits) + ")");
        sc.draw_bits = static_cast<int>(bits);
        r.finish();
    }
    if (const TomlTable* t = table(root, "cycles", false)) {
        Reader r(*t, "cycles");
        CyclesParams c;
        c.count = r.integer("count", 500, 1, std::int64_t(1) << 32);
        r.finish();
        // Cycles run a closed system to the state it no longer changes: every rule in the
        // scene must be one that can stop (rule.hpp), and one must be there.
        const auto tables_of = [&](bool can_stop, bool present_only) {
            std::string list;
            for (const RuleEntry& e : rules)
                if (e.can_stop == can_stop && (!present_only || sc.has(e.table)))
                    list += (list.empty() ? "[" : " and [") + e.table + "]";
            return list;
        };
        if (tables_of(true, true).empty())
            throw SceneError("[cycles] needs a " + tables_of(true, false) + " table: cycles of crushing crush");
        if (!tables_of(false, true).empty())
            throw SceneError("[cycles] is for closed systems: remove " + tables_of(false, false));
        sc.cycles = c;
    }
    if (const TomlTable* t = table(root, "output", false)) {
        Reader r(*t, "output");
        if (r.has("every")) sc.output.every = r.number_at_least("every", 0.0, 0.0, true);
        else r.get("every");
        if (r.has("checkpoint_every")) sc.output.checkpoint_every = r.number_at_least("checkpoint_every", 0.0, 0.0, true);
        else r.get("checkpoint_every");
        sc.output.snapshots = r.numbers("snapshots");
        for (double x : sc.output.snapshots)
            if (x < 0) throw SceneError("output.snapshots must hold times >= 0 (got " + show(x) + ")");
        r.finish();
    }

    if (const TomlTable* t = table(root, "units", false)) {
        Reader r(*t, "units");
        sc.units.H = unit_text(r, "H");
        sc.units.time = unit_text(r, "time");
        sc.units.size = unit_text(r, "size");
        r.finish();
    }

    // Each rule's checks of the whole scene: probabilities that do not depend on the
    // lattice (segregation's depend on the sizes: the simulation checks them).
    for (const RuleEntry& e : rules) e.check(sc);
    return sc;
}

// n steps of dt as the shortest decimal that is still n steps ("0.9", not 0.8999999999999999).
inline std::string step_time(std::int64_t n, double dt) {
    const double t = static_cast<double>(n) * dt;
    char buf[64];
    for (int p = 1; p <= 17; ++p) {
        std::snprintf(buf, sizeof buf, "%.*g", p, t);
        if (whole_steps(std::strtod(buf, nullptr), dt) == n) return buf;
    }
    return detail::exact_number(t);
}

namespace detail {
// "give 0.9 (3 steps) or 1.2 (4 steps)": the whole steps on either side of t.
inline std::string nearest_steps(double t, double dt) {
    const auto n = static_cast<std::int64_t>(std::floor(t / dt));
    const auto steps = [&](std::int64_t k) { return step_time(k, dt) + " (" + std::to_string(k) + (k == 1 ? " step)" : " steps)"); };
    return n < 1 ? steps(1) : steps(n) + " or " + steps(n + 1);
}
}  // namespace detail

// A run stops, and takes its snapshots, at whole steps: a time.end or a snapshot time
// between two steps is refused, naming the nearest times that are steps (rounding it
// would stop the run, or take the snapshot, at a time the scene does not say). A
// scene's end beyond its last step was rounded up silently by grainca <= 0.2.0; a file
// of theirs keeps that rule (parse_stored_scene_text does not check this).
inline void check_whole_steps(const Scene& sc) {
    const double dt = sc.time.dt;
    if (sc.time.end && !whole_steps(*sc.time.end, dt))
        throw SceneError("time.end = " + detail::exact_number(*sc.time.end) + " is not a whole number of steps of time.dt = " +
                         show_number(dt) + " (" + show_number(*sc.time.end / dt) + " steps): give time.end = " +
                         detail::nearest_steps(*sc.time.end, dt));
    if (sc.cycles) return;  // with [cycles], a snapshot is the first record at or after its time (docs/output.md)
    for (double t : sc.output.snapshots)
        if ((!sc.time.end || t <= *sc.time.end) && !whole_steps(t, dt))
            throw SceneError("output.snapshots holds " + detail::exact_number(t) + ", not a whole number of steps of time.dt = " +
                             show_number(dt) + ": give " + detail::nearest_steps(t, dt));
}

// What a run makes of the scene's cadences that are not whole steps ([output] every
// and checkpoint_every are rounded up to whole steps, at least one): one line each,
// for `grainca check` to say.
inline std::vector<std::string> schedule_notes(const Scene& sc) {
    std::vector<std::string> notes;
    const double dt = sc.time.dt;
    for (const auto& [key, value] : {std::pair{"output.every", sc.output.every}, {"output.checkpoint_every", sc.output.checkpoint_every}}) {
        if (!value || whole_steps(*value, dt)) continue;
        const auto n = std::max<std::int64_t>(1, static_cast<std::int64_t>(std::ceil(*value / dt)));
        notes.push_back(std::string(key) + " = " + detail::exact_number(*value) + " is not a whole number of steps of time.dt = " +
                        show_number(dt) + ": it is taken as " + step_time(n, dt) + " (" + std::to_string(n) +
                        (n == 1 ? " step)" : " steps)"));
    }
    return notes;
}

// Bounds on scene text, checked before toml11 sees it (its parser recurses once per
// level of nesting, so a deep enough value overflows the stack; and it keeps the
// whole text). A scene nests two levels ([table] and an array in it); a custom
// shear profile of 2^20 rows is a few MiB.
constexpr std::size_t scene_max_bytes = std::size_t(64) << 20;
constexpr int scene_max_depth = 32;

namespace detail {
// The deepest nesting of arrays and inline tables in TOML text, or the most parts
// of a dotted key (a.b.c nests tables too), strings and comments skipped; stops as
// soon as it passes `limit`.
inline int toml_depth(const std::string& t, int limit) {
    int depth = 0, deepest = 0, dots = 0;
    for (std::size_t k = 0; k < t.size(); ++k) {
        const char c = t[k];
        if (c == '.') {
            if (++dots > limit) return dots;
            continue;
        }
        if (c == '\n' || c == '=' || c == ',' || c == '[' || c == ']' || c == '{' || c == '}') dots = 0;
        if (c == '#') {
            k = t.find('\n', k);
            if (k == std::string::npos) break;
        } else if (c == '"' || c == '\'') {
            const bool multi = t.compare(k, 3, std::string(3, c)) == 0;
            const std::string close = multi ? std::string(3, c) : std::string(1, c);
            for (k += close.size(); k < t.size(); ++k) {
                if (c == '"' && t[k] == '\\') ++k;
                else if (t.compare(k, close.size(), close) == 0) {
                    k += close.size() - 1;
                    break;
                }
            }
        } else if (c == '[' || c == '{') {
            deepest = std::max(deepest, ++depth);
            if (deepest > limit) return deepest;
        } else if (c == ']' || c == '}') {
            --depth;
        }
    }
    return deepest;
}
}  // namespace detail

namespace detail {

// The offset of the first byte of `t` that is not part of valid UTF-8 (overlong forms,
// surrogates and code points past U+10FFFF are not), or npos.
inline std::size_t utf8_error(const std::string& t) {
    const auto* s = reinterpret_cast<const unsigned char*>(t.data());
    const std::size_t n = t.size();
    for (std::size_t k = 0; k < n;) {
        const unsigned char c = s[k];
        if (c < 0x80) {
            ++k;
            continue;
        }
        const std::size_t len = c >= 0xF0 ? 4 : c >= 0xE0 ? 3 : c >= 0xC0 ? 2 : 0;
        if (len == 0 || c > 0xF4 || k + len > n) return k;
        std::uint32_t cp = c & (0xFF >> (len + 1));
        for (std::size_t j = 1; j < len; ++j) {
            if ((s[k + j] & 0xC0) != 0x80) return k;
            cp = (cp << 6) | (s[k + j] & 0x3F);
        }
        const std::uint32_t least = len == 2 ? 0x80 : len == 3 ? 0x800 : 0x10000;
        if (cp < least || cp > 0x10FFFF || (cp >= 0xD800 && cp <= 0xDFFF)) return k;
        k += len;
    }
    return std::string::npos;
}

// Line and column (from 1) of byte `at`.
inline std::string line_and_column(const std::string& t, std::size_t at) {
    const std::size_t line = 1 + static_cast<std::size_t>(std::count(t.begin(), t.begin() + static_cast<std::ptrdiff_t>(at), '\n'));
    const std::size_t nl = at == 0 ? std::string::npos : t.rfind('\n', at - 1);
    return "line " + std::to_string(line) + ", column " + std::to_string(at - (nl == std::string::npos ? 0 : nl + 1) + 1);
}

// toml11 looks at the whole line of every value it reads (for its comments), so an
// array of n values on one line costs n times the line: quadratic. This text, for
// toml11 only, has a newline after every comma in an array that ends a line of more
// than array_line_bytes (TOML allows newlines between an array's values, so the values
// are the same). toml11's messages name the file, not the line (parse_toml_text keeps
// those), so no message changes. Inline tables may not span lines: a line of one
// longer than inline_table_line_bytes is refused, as no scene needs one.
constexpr std::size_t array_line_bytes = 256;
constexpr std::size_t inline_table_line_bytes = std::size_t(64) << 10;

inline std::string with_short_array_lines(const std::string& t, const std::string& name) {
    std::string out;
    out.reserve(t.size() + t.size() / array_line_bytes + 16);
    std::vector<char> open;  // 'h' a table header, 'a' an array, 't' an inline table
    std::size_t line_start = 0;
    bool blank_so_far = true;  // only blanks since the line began (a '[' there starts a header)
    for (std::size_t k = 0; k < t.size(); ++k) {
        const char c = t[k];
        if (c == '#') {  // a comment, to its end of line
            const std::size_t e = std::min(t.find('\n', k), t.size());
            out.append(t, k, e - k);
            k = e - 1;
            continue;
        }
        if (c == '"' || c == '\'') {  // a string, copied whole
            const bool multi = t.compare(k, 3, std::string(3, c)) == 0;
            const std::string close = multi ? std::string(3, c) : std::string(1, c);
            std::size_t e = k + close.size();
            for (; e < t.size(); ++e) {
                if (c == '"' && t[e] == '\\') ++e;
                else if (t.compare(e, close.size(), close) == 0) break;
            }
            e = std::min(e + close.size(), t.size());
            // A multi-line string may end with up to two more quotes of its kind.
            while (multi && e < t.size() && t[e] == c) ++e;
            for (std::size_t j = e; j > k; --j)  // a multi-line string's last line break, if any
                if (t[j - 1] == '\n') {
                    line_start = out.size() + (j - k);
                    break;
                }
            out.append(t, k, e - k);
            blank_so_far = false;
            k = e - 1;
            continue;
        }
        if (c == '[') open.push_back(open.empty() && blank_so_far ? 'h' : open.empty() || open.back() != 'h' ? 'a' : 'h');
        else if (c == '{') open.push_back('t');
        else if ((c == ']' || c == '}') && !open.empty()) open.pop_back();
        out += c;
        if (c == '\n') {
            line_start = out.size();
            blank_so_far = true;
            continue;
        }
        if (c != ' ' && c != '\t' && c != '\r') blank_so_far = false;
        if (open.empty()) continue;
        if (open.back() == 'a' && c == ',' && out.size() - line_start > array_line_bytes) {
            out += '\n';
            line_start = out.size();
        } else if (open.back() == 't' && out.size() - line_start > inline_table_line_bytes) {
            throw SceneError(name + ": an inline table on a line of more than " +
                             std::to_string(inline_table_line_bytes >> 10) + " KiB; write it as a [table], a key per line");
        }
    }
    return out;
}

}  // namespace detail

inline void check_scene_bounds(const std::string& text, const std::string& name) {
    if (text.size() > scene_max_bytes)
        throw SceneError(name + ": a scene is at most " + std::to_string(scene_max_bytes >> 20) + " MiB of text (got " +
                         std::to_string(text.size()) + " bytes)");
    const std::size_t bad = detail::utf8_error(text);
    if (bad != std::string::npos) {
        char byte[8];
        std::snprintf(byte, sizeof byte, "0x%02x", static_cast<unsigned char>(text[bad]));
        throw SceneError(name + ": not valid UTF-8 (byte " + byte + " at " + detail::line_and_column(text, bad) + ")");
    }
    if (detail::toml_depth(text, scene_max_depth) > scene_max_depth)
        throw SceneError(name + ": arrays, tables or dotted keys nested more than " + std::to_string(scene_max_depth) +
                         " deep; a scene needs two");
}

// Keys (dotted) added to the schema since grainca 0.1.0. A scene written by an older
// grainca lacks them and means their defaults; anything else a stored scene lacks is
// an error (io/output.hpp compares a file's scene with its canonical form).
inline std::set<std::string> keys_added_since_0_1_0() {
    std::set<std::string> keys = {"rates.draw_bits"};
    for (const RuleEntry& e : rule_registry().rules()) keys.insert(e.keys_added_since_0_1_0.begin(), e.keys_added_since_0_1_0.end());
    return keys;
}

// TOML text -> value; a syntax error becomes one line naming `name` (a file or "scene").
inline TomlValue parse_toml_text(const std::string& text, const std::string& name) {
    check_scene_bounds(text, name);
    std::istringstream is(detail::with_short_array_lines(text, name));
    TomlValue v;
    try {
        v = toml::parse<toml::discard_comments, std::map, std::vector>(is, name);
    } catch (const std::exception& e) {
        // toml11's messages span several lines with a picture of the source: keep the
        // first, and the line and column the picture points at (" 3 | x y", then "^").
        std::string msg = e.what();
        std::string where;
        const auto nl = msg.find('\n');
        if (nl != std::string::npos) {
            std::istringstream rest(msg.substr(nl + 1));
            msg = msg.substr(0, nl);
            std::string line;
            while (where.empty() && std::getline(rest, line)) {
                const auto bar = line.find(" | ");
                const auto digits = line.find_first_not_of(' ');
                if (bar == std::string::npos || digits == bar || line.find_first_not_of("0123456789", digits) != bar) continue;
                where = " at line " + line.substr(digits, bar - digits);
                std::string marks;
                if (std::getline(rest, marks)) {
                    const auto caret = marks.find('^', bar + 3);
                    if (caret != std::string::npos) where += ", column " + std::to_string(caret - (bar + 3) + 1);
                }
            }
        }
        if (msg.rfind("[error] ", 0) == 0) msg = msg.substr(8);
        // toml11 may quote what it read (a key of megabytes): a message stays one short line.
        if (msg.size() > 4 * detail::shown_max) msg = msg.substr(0, 4 * detail::shown_max) + "...";
        throw SceneError(name + ": not valid TOML" + where + ": " + msg);
    }
    return v;
}

// A new scene (a file, text, a sweep's member, a dict given to Python's Simulation):
// parsed and checked, its times whole steps. A stored scene is parse_scene's alone.
inline Scene parse_new_scene(const TomlValue& v) {
    Scene sc = parse_scene(v);
    check_whole_steps(sc);
    return sc;
}

inline Scene parse_scene_text(const std::string& text, const std::string& name = "scene") {
    return parse_new_scene(parse_toml_text(text, name));
}

// A scene stored by a run (a file's scene attribute, a run directory's scene.toml):
// a key added since 0.1.0 that it lacks means what the version that wrote it did, which
// for segregation.draws is the dense layout, for segregation.substep_k the lattice-wide k
// and for rates.draw_bits 32 (grainca <= 0.2.0), not a new scene's defaults, so that an
// old run resumes to its own bits.
inline Scene parse_stored_scene_text(const std::string& text, const std::string& name = "scene") {
    const TomlValue v = parse_toml_text(text, name);
    Scene sc = parse_scene(v);
    const auto rates = v.is_table() ? v.as_table().find("rates") : v.as_table().end();
    if (rates == v.as_table().end() || !rates->second.is_table() || !rates->second.as_table().count("draw_bits"))
        sc.draw_bits = 32;
    if (SegregationParams* p = sc.params<Segregation>()) {
        const auto it = v.is_table() ? v.as_table().find("segregation") : v.as_table().end();
        if (it != v.as_table().end() && it->second.is_table() && !it->second.as_table().count("draws"))
            p->draws = SegregationDraws::dense;
        if (it != v.as_table().end() && it->second.is_table() && !it->second.as_table().count("substep_k"))
            p->substep_k = SegregationSubstepK::lattice;
    }
    return sc;
}

// A scene file: a regular file (never a FIFO that blocks, nor /dev/zero that never
// ends), read to at most scene_max_bytes.
inline std::string read_text_file(const std::string& path, const std::string& what = "scene") {
    struct stat st;
    if (::stat(path.c_str(), &st) != 0) {
        const int e = errno;
        if (e == ENOENT) throw SceneError(what + " file " + path + " does not exist");
        throw SceneError("cannot read " + what + " file " + path + ": " + std::strerror(e));
    }
    if (!S_ISREG(st.st_mode)) throw SceneError(what + " file " + path + " is not a regular file");
    if (static_cast<std::uintmax_t>(st.st_size) > scene_max_bytes)
        throw SceneError(path + ": a " + what + " is at most " + std::to_string(scene_max_bytes >> 20) + " MiB of text (got " +
                         std::to_string(st.st_size) + " bytes)");
    const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK);  // O_NONBLOCK: never wait on a FIFO put there since
    if (fd < 0) throw SceneError("cannot read " + what + " file " + path + ": " + std::strerror(errno));
    std::string text;
    char buf[65536];
    while (text.size() <= scene_max_bytes) {
        const ssize_t n = ::read(fd, buf, sizeof buf);
        if (n < 0 && errno == EINTR) continue;
        if (n < 0) {
            const int e = errno;
            ::close(fd);
            throw SceneError("cannot read " + what + " file " + path + ": " + std::strerror(e));
        }
        if (n == 0) break;
        text.append(buf, static_cast<std::size_t>(n));
    }
    ::close(fd);
    return text;  // parse_toml_text refuses it if it grew past the bound meanwhile
}

inline Scene load_scene(const std::string& path) { return parse_scene_text(read_text_file(path), path); }
inline Scene load_stored_scene(const std::string& path) { return parse_stored_scene_text(read_text_file(path), path); }

// The canonical form of a scene: every default filled in, keys sorted.
inline TomlValue to_toml(const Scene& sc) {
    TomlTable root;
    root["schema"] = scene_schema_version;
    if (!sc.description.empty()) root["description"] = sc.description;
    root["lattice"] = TomlTable{{"nz", sc.lattice.nz}, {"nx", sc.lattice.nx},
                                {"seed", static_cast<std::int64_t>(sc.lattice.seed)}};
    TomlTable time{{"dt", sc.time.dt}};
    if (sc.time.end) time["end"] = *sc.time.end;
    root["time"] = time;
    if (sc.shear.profile == ShearProfile::custom) {
        TomlValue::array_type a(sc.shear.values.begin(), sc.shear.values.end());
        root["shear"] = TomlTable{{"profile", a}};
    } else {
        root["shear"] = TomlTable{{"profile", sc.shear.profile == ShearProfile::inclined ? "inclined" : "simple"}};
    }
    root["initial"] = grading_table(sc.initial, true);
    for (const RuleEntry& e : rule_registry().rules()) {
        auto it = sc.rules.find(e.table);
        if (it != sc.rules.end()) root[e.table] = e.print(it->second);
    }
    root["rates"] = TomlTable{{"conversion", sc.conversion == Conversion::literal ? "literal" : "calibrated"},
                              {"draw_bits", static_cast<std::int64_t>(sc.draw_bits)}};
    if (sc.cycles) root["cycles"] = TomlTable{{"count", sc.cycles->count}};
    TomlTable out;
    if (sc.output.every) out["every"] = *sc.output.every;
    if (sc.output.checkpoint_every) out["checkpoint_every"] = *sc.output.checkpoint_every;
    if (!sc.output.snapshots.empty())
        out["snapshots"] = TomlValue::array_type(sc.output.snapshots.begin(), sc.output.snapshots.end());
    if (!out.empty()) root["output"] = out;
    if (!sc.units.empty()) {  // a scene without [units] keeps the text it had
        TomlTable u;
        if (!sc.units.H.empty()) u["H"] = sc.units.H;
        if (!sc.units.time.empty()) u["time"] = sc.units.time;
        if (!sc.units.size.empty()) u["size"] = sc.units.size;
        root["units"] = u;
    }
    return TomlValue(root);
}

// TOML text of a value, every float the shortest decimal that reads back as itself
// ("0.2"; grainca <= 0.2.0 wrote 17 digits, "0.20000000000000001": readers compare
// scenes as structures, so both read alike).
inline std::string toml_text(const TomlValue& v) {
    std::ostringstream os;
    os << std::setprecision(17) << v;
    return shortest_floats(os.str());
}

inline std::string to_toml_text(const Scene& sc) { return toml_text(to_toml(sc)); }

}  // namespace grainca
