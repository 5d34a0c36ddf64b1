// Sweeps of scenes (docs/sweeps.md): a [sweep] table and a base scene, given by
// path (sweep.base) or inline (the file's other tables). [sweep.vary] maps scene
// keys to lists of values; the members are the base with those keys set, for every
// combination (mode "product") or for the lists taken together (mode "zip").
// Each member's scene is rendered to TOML and read by the scene parser, so a member
// is valid exactly when `grainca check` accepts its file. A bad sweep file
// (SweepError) is refused whole; a member whose values make a bad scene (a negative
// rate) is only marked invalid, with the parser's message, and the others stand.
#pragma once

#include "scene.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iomanip>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <vector>

namespace grainca {

// The sweep file itself is bad: bad input as a whole, nothing is run.
struct SweepError : SceneError {
    using SceneError::SceneError;
};

enum class SweepMode { product, zip };

// One swept key and its values, in the file's order.
struct SweepParameter {
    std::string key;  // a dotted scene key: "segregation.k_s"
    std::vector<TomlValue> values;
};

struct SweepMember {
    std::string name;                // m0000, m0001, ... in expansion order
    std::vector<std::size_t> index;  // position along each dimension of Sweep::shape()
    std::vector<TomlValue> values;   // one per parameter, in parameter order
    std::string scene_text;          // the canonical scene if valid, else the scene as rendered
    std::optional<Scene> scene;      // set when the scene parser accepts it
    std::string error;               // the parser's message otherwise

    bool valid() const { return scene.has_value(); }
};

// At most this many members: a product of long lists grows fast, and every member
// is held in memory.
constexpr std::size_t sweep_max_members = 1000000;


// A value as a message or the index shows it: compact TOML ("0.5", "\"row\"", "[1, 2]").
inline std::string show_value(const TomlValue& v) {
    switch (v.type()) {
        case toml::value_t::boolean: return v.as_boolean() ? "true" : "false";
        case toml::value_t::integer: return std::to_string(v.as_integer());
        case toml::value_t::floating: return detail::exact_number(v.as_floating());
        case toml::value_t::string: return detail::quoted(v.as_string().str);
        case toml::value_t::array: {
            std::string s = "[";
            for (const auto& e : v.as_array()) s += (s.size() > 1 ? ", " : "") + show_value(e);
            return s + "]";
        }
        case toml::value_t::table: {
            std::string s = "{";
            for (const auto& kv : v.as_table()) s += (s.size() > 1 ? ", " : "") + kv.first + " = " + show_value(kv.second);
            return s + "}";
        }
        default: {
            std::ostringstream os;
            os << v;
            return os.str();
        }
    }
}

// The key as [sweep.vary] names it in a message: sweep.vary."segregation.k_s".
inline std::string vary_name(const std::string& key) { return "sweep.vary." + detail::shown(key); }

struct Sweep {
    std::string text;  // the sweep file, as read
    std::string description;  // the base scene's description ("" if it has none)
    SweepMode mode = SweepMode::product;
    std::vector<SweepParameter> parameters;  // the dimensions (product), sorted by key
    std::vector<SweepMember> members;

    // Product: the length of each list; zip: the number of members.
    std::vector<std::size_t> shape() const {
        if (mode == SweepMode::zip) return {members.size()};
        std::vector<std::size_t> s;
        for (const auto& p : parameters) s.push_back(p.values.size());
        return s;
    }

    // "segregation.k_s = -1.0, lattice.seed = 2": what sets a member apart.
    std::string describe(const SweepMember& m) const {
        std::string s;
        for (std::size_t d = 0; d < parameters.size(); ++d)
            s += (d ? ", " : "") + parameters[d].key + " = " + show_value(m.values[d]);
        return s;
    }
};

namespace detail {

// [sweep.vary] with its dotted keys; a nested table (vary.segregation.k_s = [...],
// TOML's unquoted dotted key) counts as the dotted key.
inline void flatten_vary(const TomlTable& t, const std::string& prefix, std::vector<SweepParameter>& out) {
    for (const auto& kv : t) {
        const std::string key = prefix.empty() ? kv.first : prefix + "." + kv.first;
        if (kv.second.is_table()) {
            flatten_vary(kv.second.as_table(), key, out);
            continue;
        }
        if (!kv.second.is_array())
            throw SweepError(vary_name(key) + " must be a list of values, not " + type_name(kv.second));
        const auto& a = kv.second.as_array();
        if (a.empty()) throw SweepError(vary_name(key) + " is an empty list");
        for (const auto& p : out)
            if (p.key == key) throw SweepError(vary_name(key) + " is given twice");
        out.push_back({key, std::vector<TomlValue>(a.begin(), a.end())});
    }
}

inline std::vector<std::string> split_key(const std::string& key) {
    std::vector<std::string> parts;
    std::size_t start = 0;
    while (true) {
        const auto dot = key.find('.', start);
        parts.push_back(key.substr(start, dot == std::string::npos ? std::string::npos : dot - start));
        if (dot == std::string::npos) break;
        start = dot + 1;
    }
    return parts;
}

// Sets `key` in the scene's root table. A scene is tables of values (TABLE.KEY) and
// a few top-level keys (schema, description); a table the base lacks is added.
inline void set_key(TomlTable& root, const std::string& key, const TomlValue& value) {
    const std::vector<std::string> parts = split_key(key);
    for (const auto& p : parts)
        if (p.empty() || parts.size() > 2)
            throw SweepError(vary_name(key) + " is not a scene key (a scene key is TABLE.KEY, e.g. segregation.k_s)");
    if (parts.size() == 1) {
        root[parts[0]] = value;
        return;
    }
    auto it = root.find(parts[0]);
    if (it == root.end()) it = root.emplace(parts[0], TomlTable{}).first;
    if (!it->second.is_table())
        throw SweepError(vary_name(key) + ": " + parts[0] + " is not a table in the base scene");
    it->second.as_table()[parts[1]] = value;
}

// Does the unknown key or table that the parser reports belong to this swept key:
// the key itself, its table, or a key inside a table that is swept whole?
inline bool names_key(const std::string& unknown, const std::string& key) {
    return unknown == key || key.rfind(unknown + ".", 0) == 0 || unknown.rfind(key + ".", 0) == 0;
}

inline std::string parent_of(const std::string& path) {
    const auto k = path.find_last_of('/');
    if (k == std::string::npos) return "";
    return path.substr(0, k + 1);
}

inline std::string member_name(std::size_t k) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "m%04zu", k);
    return buf;
}

}  // namespace detail

// Expands a parsed sweep file. `path` is the file's name in messages and where a
// relative sweep.base is found from.
inline Sweep parse_sweep(const TomlValue& root_value, const std::string& path, std::string text = "") {
    using namespace detail;
    if (!root_value.is_table()) throw SweepError(path + ": a sweep file must be a table");
    const TomlTable& root = root_value.as_table();
    auto st = root.find("sweep");
    if (st == root.end())
        throw SweepError(path + ": no [sweep] table (a sweep file is a [sweep] table and a base scene, docs/sweeps.md)");
    if (!st->second.is_table()) throw SweepError("sweep must be a table, not " + type_name(st->second));
    const TomlTable& t = st->second.as_table();
    for (const auto& kv : t)
        if (kv.first != "base" && kv.first != "mode" && kv.first != "vary")
            throw SweepError("unknown key sweep." + kv.first + " (a [sweep] table holds base, mode and vary)");

    Sweep sw;
    sw.text = std::move(text);
    if (auto m = t.find("mode"); m != t.end()) {
        if (!m->second.is_string()) throw SweepError("sweep.mode must be a string, not " + type_name(m->second));
        const std::string mode = m->second.as_string().str;
        if (mode == "zip") sw.mode = SweepMode::zip;
        else if (mode != "product")
            throw SweepError("sweep.mode must be one of \"product\", \"zip\" (got " + shown(mode) + ")");
    }

    // The base: a scene file beside the sweep file, or the sweep file's other tables.
    TomlTable base;
    std::string inline_tables;
    for (const auto& kv : root)
        if (kv.first != "sweep") {
            base[kv.first] = kv.second;
            inline_tables += (inline_tables.empty() ? "" : ", ") + (kv.second.is_table() ? "[" + kv.first + "]" : kv.first);
        }
    if (auto b = t.find("base"); b != t.end()) {
        if (!b->second.is_string())
            throw SweepError("sweep.base must be a string (the path of a scene file), not " + type_name(b->second));
        if (!base.empty())
            throw SweepError("sweep.base and an inline scene (" + inline_tables + ") are both given; keep one");
        std::string file = b->second.as_string().str;
        if (file.empty()) throw SweepError("sweep.base must name a scene file (got \"\")");
        if (file[0] != '/') file = parent_of(path) + file;
        TomlValue v;
        try {
            v = parse_toml_text(read_text_file(file), file);
        } catch (const SceneError& e) {
            throw SweepError(std::string("sweep.base: ") + e.what());
        }
        if (!v.is_table()) throw SweepError("sweep.base: " + file + " is not a scene");
        base = v.as_table();
        if (base.count("sweep")) throw SweepError("sweep.base: " + file + " is a sweep file, not a scene");
    } else if (base.empty()) {
        throw SweepError(path + ": no base scene (give sweep.base = \"scene.toml\", or the scene's tables beside [sweep])");
    }

    if (auto d = base.find("description"); d != base.end() && d->second.is_string()) sw.description = d->second.as_string().str;

    auto v = t.find("vary");
    if (v == t.end()) throw SweepError("sweep.vary is missing (it maps scene keys to lists of values)");
    if (!v->second.is_table()) throw SweepError("sweep.vary must be a table, not " + type_name(v->second));
    flatten_vary(v->second.as_table(), "", sw.parameters);
    if (sw.parameters.empty()) throw SweepError("sweep.vary is empty (give a scene key and its list of values)");
    // Sorted by key (flattening nested tables may interleave them otherwise): the
    // dimensions and the member numbering do not depend on how the file is laid out.
    std::sort(sw.parameters.begin(), sw.parameters.end(),
              [](const SweepParameter& a, const SweepParameter& b) { return a.key < b.key; });

    std::size_t count = 1;
    if (sw.mode == SweepMode::zip) {
        const SweepParameter& first = sw.parameters.front();
        for (const auto& p : sw.parameters)
            if (p.values.size() != first.values.size())
                throw SweepError("sweep.mode = \"zip\" needs lists of equal length: " + vary_name(first.key) + " has " +
                                 std::to_string(first.values.size()) + " values, " + vary_name(p.key) + " has " +
                                 std::to_string(p.values.size()));
        count = first.values.size();
    } else {
        for (const auto& p : sw.parameters) {
            if (count > sweep_max_members / p.values.size())
                throw SweepError("sweep.vary gives more than " + std::to_string(sweep_max_members) + " members");
            count *= p.values.size();
            std::set<std::string> seen;
            for (const auto& x : p.values)
                if (!seen.insert(show_value(x)).second)
                    throw SweepError(vary_name(p.key) + " holds " + show_value(x) + " twice");
        }
    }

    std::set<std::string> seen_members;
    for (std::size_t k = 0; k < count; ++k) {
        SweepMember m;
        m.name = member_name(k);
        if (sw.mode == SweepMode::zip) {
            m.index = {k};
            for (const auto& p : sw.parameters) m.values.push_back(p.values[k]);
        } else {
            // Row-major: the last dimension varies fastest.
            m.index.assign(sw.parameters.size(), 0);
            std::size_t r = k;
            for (std::size_t d = sw.parameters.size(); d-- > 0;) {
                m.index[d] = r % sw.parameters[d].values.size();
                r /= sw.parameters[d].values.size();
            }
            for (std::size_t d = 0; d < sw.parameters.size(); ++d) m.values.push_back(sw.parameters[d].values[m.index[d]]);
        }
        if (sw.mode == SweepMode::zip && !seen_members.insert(sw.describe(m)).second)
            throw SweepError("sweep.vary gives the same member twice (" + sw.describe(m) + ")");

        TomlTable scene = base;
        for (std::size_t d = 0; d < sw.parameters.size(); ++d) set_key(scene, sw.parameters[d].key, m.values[d]);
        const std::string rendered = toml_text(TomlValue(scene));
        try {
            m.scene = parse_scene_text(rendered, m.name);
            m.scene_text = to_toml_text(*m.scene);
        } catch (const UnknownKeyError& e) {
            // Which keys a scene has depends on its shape, never on a value: the sweep
            // file is at fault, whichever member shows it.
            for (const auto& p : sw.parameters)
                if (names_key(e.key, p.key)) throw SweepError(vary_name(p.key) + " is not a scene key (" + e.what() + ")");
            throw SweepError(std::string("the base scene: ") + e.what() + " (in member " + m.name + ": " + sw.describe(m) + ")");
        } catch (const SceneError& e) {
            m.scene_text = rendered;
            m.error = e.what();
        }
        sw.members.push_back(std::move(m));
    }
    return sw;
}

inline Sweep parse_sweep_text(const std::string& text, const std::string& path) {
    TomlValue v;
    try {
        v = parse_toml_text(text, path);
    } catch (const SceneError& e) {
        throw SweepError(e.what());
    }
    return parse_sweep(v, path, text);
}

inline Sweep load_sweep(const std::string& path) {
    std::string text;
    try {
        text = read_text_file(path, "sweep");  // a regular file of bounded size, as a scene
    } catch (const SceneError& e) {
        throw SweepError(e.what());
    }
    return parse_sweep_text(text, path);
}

}  // namespace grainca
