// The executable's exit codes and the one mapping from what went wrong to a code and
// a one-line message: the whole program (main.cpp) and each member of a sweep
// (sweep.hpp) use it, so "bad input" means the same everywhere.
#pragma once

#include <grainca/grainca.hpp>
#include <grainca/io/hdf5.hpp>

#include <CLI/CLI.hpp>

#include <exception>
#include <new>
#include <stdexcept>
#include <string>

namespace grainca::app {

// Documented below (exit_codes_help), in README.md and in docs/output.md.
constexpr int exit_done = 0;         // the run reached its end; the output is complete
constexpr int exit_failure = 1;      // failed while running (I/O error, out of memory); the last checkpoint stands
constexpr int exit_bad_input = 2;    // bad command line, scene or file; nothing was written or changed
constexpr int exit_interrupted = 3;  // stopped by SIGINT or SIGTERM; a checkpoint was written: resume it
                                     // (or, stopped while its input was read, nothing was: run it again)

// A bad command line found after parsing (a missing argument, options that do not go
// together): exit 2 with its message.
struct Usage : std::runtime_error {
    using std::runtime_error::runtime_error;
};

struct Failure {
    int code;
    std::string message;
    bool bad_input() const { return code == exit_bad_input; }
};

// Bad input (the command line, a scene, a file: nothing was changed) is 2; whatever
// the environment did to a run (I/O, memory) is 1.
inline Failure failure_of(std::exception_ptr e) {
    try {
        std::rethrow_exception(e);
    } catch (const Usage& x) {
        return {exit_bad_input, x.what()};
    } catch (const CLI::ParseError& x) {
        return {exit_bad_input, x.what()};
    } catch (const grainca::SceneError& x) {
        return {exit_bad_input, x.what()};
    } catch (const grainca::io::FileError& x) {
        return {exit_bad_input, x.what()};
    } catch (const grainca::io::IoError& x) {
        return {exit_failure, x.what()};
    } catch (const std::bad_alloc&) {
        return {exit_failure, "out of memory"};
    } catch (const std::exception& x) {
        return {exit_failure, x.what()};
    } catch (...) {
        return {exit_failure, "unknown failure"};
    }
}

inline std::string one_line(std::string s) {
    for (char& c : s)
        if (c == '\n' || c == '\r') c = ' ';
    return s;
}

// The help's account of the codes; `sweep` adds how a sweep sums up its members.
inline std::string exit_codes_help(bool sweep) {
    std::string s =
        "exit codes:\n"
        "  0  done: the run reached its end and OUT.h5 is complete\n"
        "  1  failed while running (I/O error, out of memory); the last checkpoint stands\n"
        "  2  bad input (command line, scene, or file); nothing was written or changed\n"
        "  3  interrupted by SIGINT or SIGTERM; a checkpoint was written: grainca resume OUT.h5\n"
        "     (while the scene file was still being read: nothing was written; run it again)\n";
    if (sweep)
        s += "  sweep: 1 if a member failed while running, else 2 if a member's scene is invalid\n"
             "  or a file is in its way (the other members ran); 3: rerun the sweep to continue\n";
    return s;
}

// The codes of the commands that only read (info, check): they write nothing.
inline std::string reading_exit_codes_help() {
    return "exit codes:\n"
           "  0  done\n"
           "  2  bad input (command line, a missing or unreadable file, an invalid scene)\n";
}

}  // namespace grainca::app
