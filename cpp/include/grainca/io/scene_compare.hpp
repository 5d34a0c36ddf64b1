// Comparing scenes: what must agree between a run, its checkpoints and its snapshots,
// and whether a file's scene text is in canonical form. No HDF5: grainca._core uses it too.
#pragma once

#include "../scene.hpp"

#include <functional>
#include <iomanip>
#include <set>
#include <sstream>
#include <string>

namespace grainca::io {

// The scene without its time.end: what must agree between a run and its checkpoints
// (resume --end changes the end, nothing else).
inline std::string scene_key(Scene sc) {
    sc.time.end.reset();
    return to_toml_text(sc);
}

// The first key at which two scene tables differ ("" if none), compared as values
// (numbers as printed to 17 digits). A key in `may_lack` may be missing from `a`.
inline std::string toml_difference(const TomlValue& ta, const TomlValue& tb, const std::set<std::string>& may_lack = {}) {
    std::string found;
    std::function<void(const TomlValue&, const TomlValue&, const std::string&)> walk =
        [&](const TomlValue& u, const TomlValue& v, const std::string& key) {
            if (!found.empty()) return;
            if (u.is_table() && v.is_table()) {
                std::set<std::string> keys;
                for (const auto& kv : u.as_table()) keys.insert(kv.first);
                for (const auto& kv : v.as_table()) keys.insert(kv.first);
                for (const auto& k : keys) {
                    const std::string sub = key.empty() ? k : key + "." + k;
                    auto iu = u.as_table().find(k), iv = v.as_table().find(k);
                    if (iu == u.as_table().end() && iv != v.as_table().end() && may_lack.count(sub)) continue;
                    if (iu == u.as_table().end() || iv == v.as_table().end()) {
                        found = sub;
                        return;
                    }
                    walk(iu->second, iv->second, sub);
                }
                return;
            }
            std::ostringstream su, sv;
            su << std::setprecision(17) << u;
            sv << std::setprecision(17) << v;
            if (su.str() != sv.str()) found = key;
        };
    walk(ta, tb, "");
    return found;
}

// The first key at which two scenes differ, ignoring time.end ("" if none).
inline std::string scene_difference(const Scene& a, const Scene& b) {
    Scene x = a, y = b;
    x.time.end.reset();
    y.time.end.reset();
    return toml_difference(to_toml(x), to_toml(y));
}

// Where a file's scene text departs from the canonical form of the scene it parses to
// ("" if nowhere). Compared as a structure, not as text, and a key added since the
// file's version (keys_added_since_0_1_0) may be absent: its default stands in.
inline std::string non_canonical_key(const std::string& text, const Scene& sc, const std::string& name) {
    return toml_difference(parse_toml_text(text, name), to_toml(sc), keys_added_since_0_1_0());
}

}  // namespace grainca::io
