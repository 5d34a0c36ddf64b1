// The directory of a sweep (docs/sweeps.md), one set of files per member:
//   <name>.toml    the member's scene (canonical; as rendered if the scene is invalid)
//   <name>.h5      its output, written by a run as `grainca run` writes it
//   <name>.h5.run/ its run while unfinished (runner.hpp), resumed, never restarted
//   <name>.error   the last failure of a member that is not complete
// and index.h5 over all of them (sweep_index.hpp). What a member needs is decided
// from these files alone, so a sweep may be stopped, rerun, or have its members run
// by other processes (Python's grainca.sweep) and always picks up where it stands; a
// member's output counts as complete only once all of it has been read and checked.
// A file that is in a member's way (another scene's output) is never replaced.
#pragma once

#include "../sweep.hpp"
#include "durable.hpp"
#include "output.hpp"
#include "runner.hpp"

#include <fstream>
#include <string>

namespace grainca::io {

inline std::string member_scene_path(const std::string& dir, const SweepMember& m) { return dir + "/" + m.name + ".toml"; }
inline std::string member_output_path(const std::string& dir, const SweepMember& m) { return dir + "/" + m.name + ".h5"; }
inline std::string member_error_path(const std::string& dir, const SweepMember& m) { return dir + "/" + m.name + ".error"; }
inline std::string sweep_index_path(const std::string& dir) { return dir + "/index.h5"; }

enum class MemberState {
    complete,   // <name>.h5 is a finished run of this member's scene
    to_run,     // nothing yet: run it
    to_resume,  // <name>.h5.run/ holds its unfinished run: resume it
    invalid,    // its scene is not valid (the parser's message)
    blocked,    // a file in its way: another scene's output or run, an unreadable file
};

struct MemberStatus {
    MemberState state;
    std::string error;  // invalid or blocked: why
};

// What a member's output says of itself, without reading its data: enough to tell a
// finished run of a scene from anything else.
struct RunHead {
    std::string status, scene_text;
};

inline RunHead read_run_head(const std::string& path) {
    using namespace h5;
    Handle f = open_run_file(path);
    return {read_attr_string(f, "status", path), read_attr_string(f, "scene", path)};
}

namespace detail {

// "segregation.k_s differs": the first key at which another file's scene differs.
inline std::string what_differs(const Scene& a, const std::string& other_text, const std::string& where) {
    Scene b;
    try {
        b = parse_stored_scene_text(other_text, where);
    } catch (const SceneError&) {
        return "its scene is not valid";
    }
    const std::string d = scene_difference(a, b);  // ignores time.end, which resume --end may change
    if (!d.empty()) return d + " differs";
    if (a.time.end != b.time.end) return "time.end differs";
    return "its scene text is not this grainca's canonical form";
}

// Whether another file's scene text is the member's scene: compared as scenes (every
// key's value, time.end too), not as text, so a file whose text an older grainca wrote
// (17-digit floats) is still the member's.
inline bool same_scene(const Scene& a, const std::string& other_text) {
    try {
        const Scene b = parse_stored_scene_text(other_text, "scene");
        return scene_difference(a, b).empty() && a.time.end == b.time.end;
    } catch (const SceneError&) {
        return false;
    }
}

}  // namespace detail

inline MemberStatus member_status(const std::string& dir, const SweepMember& m) {
    if (!m.valid()) return {MemberState::invalid, m.error};
    const std::string out = member_output_path(dir, m), run = run_dir_of(out);
    const std::string move_away = "; move it away to run this member";
    if (exists(out)) {
        RunHead head;
        try {
            head = read_run_head(out);
        } catch (const FileError& e) {
            return {MemberState::blocked, e.what() + move_away};
        }
        if (head.status == "complete" && detail::same_scene(*m.scene, head.scene_text)) {
            // Complete only if whole: every byte of its data read and checked, as info
            // does, so that a damaged member is said, never counted done.
            try {
                check_snapshots(out, read_run_file(out, false));
            } catch (const FileError& e) {
                return {MemberState::blocked, e.what() + move_away};
            }
            return {MemberState::complete, ""};
        }
        if (head.status != "complete") return {MemberState::blocked, out + " is not a finished run (status " + head.status + ")" + move_away};
        return {MemberState::blocked, out + " holds another scene (" + detail::what_differs(*m.scene, head.scene_text, out) + ")" + move_away};
    }
    if (is_dir(run)) {
        const std::string scene_path = run + "/scene.toml";
        std::string text;
        try {
            text = read_text_file(scene_path);
        } catch (const SceneError&) {
            return {MemberState::blocked, run + "/ is not a grainca run directory (no scene.toml)" + move_away};
        }
        if (!detail::same_scene(*m.scene, text))
            return {MemberState::blocked, run + "/ is a run of another scene (" + detail::what_differs(*m.scene, text, scene_path) + ")" + move_away};
        return {MemberState::to_resume, ""};
    }
    return {MemberState::to_run, ""};
}

// The stations of a member's channel, in a message: "a channel of 4 stations" or
// "a closed column (no [flow])".
inline std::string stations_text(Index nc) {
    return nc > 0 ? "a channel of " + std::to_string(nc) + " station" + (nc == 1 ? "" : "s") : "a closed column (no [flow])";
}

// One index stacks every member's data (sweep_index.hpp), so the valid members share
// one station count: all closed columns, or all channels of N_c stations. Otherwise
// the sweep is bad input as a whole, refused before anything runs.
inline void check_member_stations(const Sweep& sw) {
    const SweepMember* first = nullptr;
    for (const SweepMember& m : sw.members) {
        if (!m.valid()) continue;
        if (!first) {
            first = &m;
            continue;
        }
        const Index a = file_stations(*first->scene), b = file_stations(*m.scene);
        if (a != b)
            throw SweepError("member " + first->name + " (" + sw.describe(*first) + ") is " + stations_text(a) +
                             " but member " + m.name + " (" + sw.describe(m) + ") is " + stations_text(b) +
                             ": one sweep's members have one station count (sweep the others apart)");
    }
}

// Writes the member's scene file unless it already holds that text, so that a rerun
// changes nothing that is in place.
inline void write_member_scene(const std::string& dir, const SweepMember& m) {
    const std::string p = member_scene_path(dir, m);
    if (exists(p)) {
        try {
            if (read_text_file(p) == m.scene_text) return;
        } catch (const SceneError&) {
        }
    }
    write_text_durably(p, m.scene_text);
}

// The last failure of a member, kept beside it until it completes (for the index).
inline void record_member_error(const std::string& dir, const SweepMember& m, std::string message) {
    for (char& c : message)
        if (c == '\n' || c == '\r') c = ' ';
    write_text_durably(member_error_path(dir, m), message + "\n");
}
inline void clear_member_error(const std::string& dir, const SweepMember& m) { remove_if_exists(member_error_path(dir, m)); }
inline std::string read_member_error(const std::string& dir, const SweepMember& m) {
    std::ifstream f(member_error_path(dir, m));
    std::string line;
    if (f) std::getline(f, line);
    return line;
}

// A TOML value as JSON (the plan's parameters). Strings use the escapes TOML and
// JSON share; values JSON cannot hold (nan, inf, dates) become their TOML text.
inline std::string to_json(const TomlValue& v) {
    switch (v.type()) {
        case toml::value_t::boolean:
        case toml::value_t::integer:
        case toml::value_t::string: return show_value(v);
        case toml::value_t::floating:
            return std::isfinite(v.as_floating()) ? show_value(v) : grainca::detail::quoted(show_value(v));
        case toml::value_t::array: {
            std::string s = "[";
            for (const auto& e : v.as_array()) s += (s.size() > 1 ? ", " : "") + to_json(e);
            return s + "]";
        }
        case toml::value_t::table: {
            std::string s = "{";
            for (const auto& kv : v.as_table())
                s += (s.size() > 1 ? ", " : "") + grainca::detail::quoted(kv.first) + ": " + to_json(kv.second);
            return s + "}";
        }
        default: return grainca::detail::quoted(show_value(v));
    }
}

// One line of `grainca sweep --plan`: a JSON object for the member.
inline std::string plan_line(const std::string& dir, const Sweep& sw, const SweepMember& m, const MemberStatus& st) {
    using grainca::detail::quoted;
    std::string s = "{\"name\": " + quoted(m.name) + ", \"scene\": " + quoted(member_scene_path(dir, m)) +
                    ", \"output\": " + quoted(member_output_path(dir, m)) + ", \"params\": {";
    for (std::size_t d = 0; d < sw.parameters.size(); ++d)
        s += (d ? ", " : "") + quoted(sw.parameters[d].key) + ": " + to_json(m.values[d]);
    s += std::string("}, \"complete\": ") + (st.state == MemberState::complete ? "true" : "false");
    if (!st.error.empty()) s += ", \"error\": " + quoted(st.error);
    return s + "}";
}

}  // namespace grainca::io
