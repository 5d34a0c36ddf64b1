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

inline Scene parse_scene(const TomlValue& root_value) {
    using namespace detail;
    if (!root_value.is_table()) throw SceneError("a scene must be a table");
    const TomlTable& root = root_value.as_table();
    const std::vector<RuleEntry>& rules = rule_registry().rules();
    std::set<std::string> tables = {"lattice", "time", "shear", "initial", "rates", "cycles", "output"};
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
        } else if (!tables.count(kv.first)) {
            throw UnknownKeyError("unknown table [" + shown_key(kv.first) + "]", kv.first);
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
        const std::string kind = r.choice("kind", "powerlaw", {"powerlaw", "bidisperse", "layered", "array"});
        if (kind == "powerlaw") {
            sc.initial.kind = InitialKind::powerlaw;
            sc.initial.alpha = r.number("alpha", -2.0);
            if (!(sc.initial.alpha < 3.0))
                throw SceneError("initial.alpha must be < 3 (got " + show(sc.initial.alpha) + ")");
            sc.initial.order = r.choice("order", "random", {"random", "sorted"}) == "sorted" ? Order::sorted : Order::random;
        } else if (kind == "bidisperse" || kind == "layered") {
            sc.initial.kind = kind == "layered" ? InitialKind::layered : InitialKind::bidisperse;
            sc.initial.small = r.number_at_least("small", 0.5, 0.0, true);
            sc.initial.large = r.number_at_least("large", 1.0, 0.0, true);
            sc.initial.fraction_small = r.number_at_least("fraction_small", 0.5, 0.0, false);
            if (sc.initial.fraction_small > 1.0)
                throw SceneError("initial.fraction_small must be <= 1 (got " + show(sc.initial.fraction_small) + ")");
            if (sc.initial.small > sc.initial.large)
                throw SceneError("initial.small must be <= initial.large (got small = " + show(sc.initial.small) +
                                 ", large = " + show(sc.initial.large) + ")");
        } else {
            sc.initial.kind = InitialKind::array;
        }
        r.finish();
    }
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

    // Each rule's checks of the whole scene: probabilities that do not depend on the
    // lattice (segregation's depend on the sizes: the simulation checks them).
    for (const RuleEntry& e : rules) e.check(sc);
    return sc;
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
        // toml11's messages span several lines with a picture of the source; keep the first.
        std::string msg = e.what();
        const auto nl = msg.find('\n');
        if (nl != std::string::npos) {
            std::string rest = msg.substr(nl + 1);
            msg = msg.substr(0, nl);
            const auto at = rest.find("--> ");
            if (at != std::string::npos) msg += " (" + rest.substr(at + 4, rest.find('\n', at) - at - 4) + ")";
        }
        if (msg.rfind("[error] ", 0) == 0) msg = msg.substr(8);
        // toml11 may quote what it read (a key of megabytes): a message stays one short line.
        if (msg.size() > 4 * detail::shown_max) msg = msg.substr(0, 4 * detail::shown_max) + "...";
        throw SceneError(name + ": not valid TOML: " + msg);
    }
    return v;
}

inline Scene parse_scene_text(const std::string& text, const std::string& name = "scene") {
    return parse_scene(parse_toml_text(text, name));
}

// A scene stored by a run (a file's scene attribute, a run directory's scene.toml):
// a key added since 0.1.0 that it lacks means what the version that wrote it did, which
// for segregation.draws is the dense layout and for rates.draw_bits 32 (grainca <= 0.2.0),
// not a new scene's defaults, so that an old run resumes to its own bits.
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
    }
    return sc;
}

// A scene file: a regular file (never a FIFO that blocks, nor /dev/zero that never
// ends), read to at most scene_max_bytes.
inline std::string read_text_file(const std::string& path, const std::string& what = "scene") {
    struct stat st;
    if (::stat(path.c_str(), &st) != 0) throw SceneError("cannot read " + what + " file " + path);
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
    switch (sc.initial.kind) {
        case InitialKind::powerlaw:
            root["initial"] = TomlTable{{"kind", "powerlaw"}, {"alpha", sc.initial.alpha},
                                        {"order", sc.initial.order == Order::sorted ? "sorted" : "random"}};
            break;
        case InitialKind::bidisperse:
        case InitialKind::layered:
            root["initial"] = TomlTable{{"kind", sc.initial.kind == InitialKind::layered ? "layered" : "bidisperse"},
                                        {"small", sc.initial.small}, {"large", sc.initial.large},
                                        {"fraction_small", sc.initial.fraction_small}};
            break;
        case InitialKind::array: root["initial"] = TomlTable{{"kind", "array"}}; break;
    }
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
    return TomlValue(root);
}

inline std::string to_toml_text(const Scene& sc) {
    std::ostringstream os;
    os << std::setprecision(17) << to_toml(sc);
    return os.str();
}

}  // namespace grainca
