// Reading a scene's TOML: the value types, and a Reader for one table that checks
// types and bounds, names the key in every error and refuses keys it was not asked
// for. scene.hpp reads the fixed tables with it and each rule (rule.hpp) its own.
#pragma once

#include "params.hpp"
#include "show.hpp"

#include <toml.hpp>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <set>
#include <string>
#include <vector>

namespace grainca {

// std::map keeps keys sorted, so errors and the canonical text are deterministic.
using TomlValue = toml::basic_value<toml::discard_comments, std::map, std::vector>;
using TomlTable = TomlValue::table_type;

namespace detail {

inline std::string type_name(const TomlValue& v) {
    switch (v.type()) {
        case toml::value_t::boolean: return "a boolean";
        case toml::value_t::integer: return "an integer";
        case toml::value_t::floating: return "a float";
        case toml::value_t::string: return "a string";
        case toml::value_t::array: return "an array";
        case toml::value_t::table: return "a table";
        default: return "a date or time";
    }
}

inline std::string show(double x) { return show_number(x); }

// A string as TOML writes it, in double quotes: \" \\ \n \t, and any other control
// character as \uXXXX (so a NUL shows as \u0000, never ends the text).
inline std::string quoted(const std::string& s) {
    std::string out = "\"";
    for (unsigned char c : s) {
        if (c == '"' || c == '\\') out += '\\', out += static_cast<char>(c);
        else if (c == '\n') out += "\\n";
        else if (c == '\t') out += "\\t";
        else if (c < 0x20 || c == 0x7f) {
            char buf[8];
            std::snprintf(buf, sizeof buf, "\\u%04x", c);
            out += buf;
        } else out += static_cast<char>(c);
    }
    return out + "\"";
}

// What a one-line message shows of a name or string the user wrote: longer than
// shown_max bytes, its start (whole UTF-8 characters), "..." and its length.
constexpr std::size_t shown_max = 64;
inline std::string shown_cut(const std::string& s, const std::string& shown_start, bool cut) {
    return cut ? shown_start + " (" + std::to_string(s.size()) + " bytes)" : shown_start;
}
inline std::string start_of(const std::string& s, bool& cut) {
    cut = s.size() > shown_max;
    if (!cut) return s;
    std::size_t n = shown_max - 3;
    while (n > 0 && (static_cast<unsigned char>(s[n]) & 0xC0) == 0x80) --n;  // never inside a character
    return s.substr(0, n) + "...";
}
// A string value, quoted.
inline std::string shown(const std::string& s) {
    bool cut = false;
    const std::string start = start_of(s, cut);
    return shown_cut(s, quoted(start), cut);
}
// A key: bare as TOML writes a bare key (A-Za-z0-9_-), else quoted.
inline std::string shown_key(const std::string& k) {
    const bool bare = !k.empty() && std::all_of(k.begin(), k.end(), [](char c) {
        return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' || c == '-';
    });
    bool cut = false;
    const std::string start = start_of(k, cut);
    return shown_cut(k, bare ? start : quoted(start), cut);
}

// toml11 reads an integer beyond 64 bits as the nearest bound (INT64_MAX or
// INT64_MIN); the token as written tells the two apart. Sets `written` to it.
inline bool beyond_64_bits(const TomlValue& v, std::string& written) {
    const std::int64_t x = v.as_integer();
    if (x != INT64_MAX && x != INT64_MIN) return false;
    const toml::detail::region_base* reg = toml::detail::get_region(v);
    if (!reg || !reg->is_ok()) return false;  // not from TOML text (Python ints are checked there)
    written = reg->str();
    std::string t;
    for (char c : written)
        if (c != '_') t += c;
    std::size_t off = 0;
    const bool neg = !t.empty() && t[0] == '-';
    if (!t.empty() && (t[0] == '+' || t[0] == '-')) off = 1;
    int base = 10;
    if (t.compare(off, 2, "0x") == 0) base = 16;
    else if (t.compare(off, 2, "0o") == 0) base = 8;
    else if (t.compare(off, 2, "0b") == 0) base = 2;
    if (base != 10) off += 2;
    errno = 0;
    const unsigned long long m = std::strtoull(t.c_str() + off, nullptr, base);
    if (errno == ERANGE) return true;
    return neg ? m > 0x8000000000000000ull : m > 0x7fffffffffffffffull;
}

// An integer where a number is wanted, refused if it does not fit 64 bits (toml11
// would clamp it): the value as written, never another one.
inline double integer_as_number(const TomlValue& v, const std::string& key) {
    std::string written;
    if (beyond_64_bits(v, written))
        throw SceneError(key + " = " + written + " is an integer beyond 64 bits; write it as a float (e.g. 1e23)");
    return static_cast<double>(v.as_integer());
}

// Reads one table; remembers which keys were read so that the rest are errors.
class Reader {
  public:
    Reader(const TomlTable& t, std::string name) : t_(t), name_(std::move(name)) {}

    std::string key(const std::string& k) const { return name_ + "." + k; }
    bool has(const std::string& k) const { return t_.count(k) != 0; }

    const TomlValue* get(const std::string& k) {
        used_.insert(k);
        auto it = t_.find(k);
        return it == t_.end() ? nullptr : &it->second;
    }

    double number(const std::string& k, double dflt) {
        const TomlValue* v = get(k);
        if (!v) return dflt;
        double x;
        if (v->is_floating()) x = v->as_floating();
        else if (v->is_integer()) x = integer_as_number(*v, key(k));
        else throw SceneError(key(k) + " must be a number, not " + type_name(*v));
        if (!std::isfinite(x)) throw SceneError(key(k) + " must be finite (got " + show(x) + ")");
        return x;
    }
    double number_at_least(const std::string& k, double dflt, double lo, bool strict) {
        const double x = number(k, dflt);
        if (strict ? !(x > lo) : !(x >= lo))
            throw SceneError(key(k) + " must be " + (strict ? "> " : ">= ") + show(lo) +
                             " (got " + show(x) + ")");
        return x;
    }
    std::int64_t integer(const std::string& k, std::int64_t dflt, std::int64_t lo, std::int64_t hi) {
        const TomlValue* v = get(k);
        if (!v) return dflt;
        if (!v->is_integer()) throw SceneError(key(k) + " must be an integer, not " + type_name(*v));
        const std::int64_t x = v->as_integer();
        std::string written;
        const bool clamped = beyond_64_bits(*v, written);
        if (clamped || x < lo || x > hi)
            throw SceneError(key(k) + " must be in " + std::to_string(lo) + ".." + std::to_string(hi) +
                             " (got " + (clamped ? written : std::to_string(x)) + ")");
        return x;
    }
    std::string choice(const std::string& k, const std::string& dflt, const std::set<std::string>& allowed) {
        const TomlValue* v = get(k);
        if (!v) return dflt;
        if (!v->is_string()) throw SceneError(key(k) + " must be a string, not " + type_name(*v));
        const std::string s = v->as_string().str;
        if (!allowed.count(s)) {
            std::string list;
            for (const auto& a : allowed) list += (list.empty() ? "\"" : ", \"") + a + "\"";
            throw SceneError(key(k) + " must be one of " + list + " (got " + shown(s) + ")");
        }
        return s;
    }
    std::vector<double> numbers(const std::string& k) {
        const TomlValue* v = get(k);
        std::vector<double> out;
        if (!v) return out;
        if (!v->is_array()) throw SceneError(key(k) + " must be an array of numbers, not " + type_name(*v));
        for (const auto& e : v->as_array()) {
            double x;
            if (e.is_floating()) x = e.as_floating();
            else if (e.is_integer()) x = integer_as_number(e, key(k));
            else throw SceneError(key(k) + " must hold numbers, not " + type_name(e));
            if (!std::isfinite(x)) throw SceneError(key(k) + " must hold finite numbers (got " + show(x) + ")");
            out.push_back(x);
        }
        return out;
    }
    // Keys this table does not know, with the key it most likely misspells.
    void finish() const {
        for (const auto& kv : t_)
            if (!used_.count(kv.first))
                throw UnknownKeyError("unknown key " + name_ + "." + shown_key(kv.first) +
                                          did_you_mean(kv.first, std::vector<std::string>(used_.begin(), used_.end()),
                                                       [&](const std::string& c) { return key(c); }),
                                      key(kv.first));
    }

  private:
    const TomlTable& t_;
    std::string name_;
    std::set<std::string> used_;
};

inline const TomlTable* table(const TomlTable& root, const std::string& name, bool required) {
    auto it = root.find(name);
    if (it == root.end()) {
        if (required) throw SceneError("missing table [" + name + "]");
        return nullptr;
    }
    if (!it->second.is_table()) throw SceneError(name + " must be a table, not " + type_name(it->second));
    return &it->second.as_table();
}

}  // namespace detail

// The largest dt at which the literal conversion keeps a probability p = rate * dt <= 1.
inline void check_literal(const std::string& rule, const std::string& formula, double c, double dt) {
    if (c > 1.0)
        throw ProbabilityError(rule + ": with rates.conversion = \"literal\", p = " + formula + " = " +
                               detail::show(c) + " > 1; the largest admissible time.dt is " +
                               detail::show(dt / c));
}

}  // namespace grainca
