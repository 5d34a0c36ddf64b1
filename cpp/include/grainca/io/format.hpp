// The names and versions of the files grainca writes (docs/output.md), and the name
// of a run directory's snapshot files: the one definition every reader and writer
// (C++ and, through grainca._core, Python) uses.
#pragma once

#include <cstdint>
#include <cstdio>
#include <optional>
#include <string>

namespace grainca::io {

constexpr const char* format_name = "grainca";
constexpr std::int64_t format_version = 1;
// The other files grainca writes, named so that a reader can say what it was given.
constexpr const char* snapshot_format_name = "grainca-snapshot";  // a run directory's snapshot
constexpr const char* sweep_format_name = "grainca-sweep";        // a sweep's index (sweep_index.hpp)

// The warning of every reader (grainca resume and info; grainca.open in Python, through
// grainca._core) that finds the latest checkpoint of a run unreadable and uses the one
// before it: `why` is what is wrong with the latest (a message naming it), `used` the
// previous checkpoint's path.
inline std::string checkpoint_fallback_warning(const std::string& why, const std::string& used) {
    return why + "; using the previous checkpoint " + used + " instead";
}

// Snapshot k of a run in progress, in its run directory: snapshot_NNNNNN.h5, k mod 10^6
// in six digits.
inline std::string snapshot_file_name(std::size_t k) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "snapshot_%06zu.h5", k % 1000000);
    return buf;
}
// The k of a file named so (nullopt: another name).
inline std::optional<std::size_t> snapshot_file_index(const std::string& name) {
    const std::string prefix = "snapshot_", suffix = ".h5";
    const std::size_t digits = 6;
    if (name.size() != prefix.size() + digits + suffix.size() || name.compare(0, prefix.size(), prefix) != 0 ||
        name.compare(prefix.size() + digits, suffix.size(), suffix) != 0)
        return std::nullopt;
    const std::string d = name.substr(prefix.size(), digits);
    if (d.find_first_not_of("0123456789") != std::string::npos) return std::nullopt;
    return static_cast<std::size_t>(std::stoul(d));
}

}  // namespace grainca::io
