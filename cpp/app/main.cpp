// grainca: run a scene file to an HDF5 output file, with checkpoints and exact
// restart, and no Python in the loop. See `grainca --help`, README.md and docs/output.md.
//
// command_line.hpp  the parser: one subcommand per command, its options, help, checks
// exit_codes.hpp    the exit codes and the one mapping from an error to a code
// run_to_end.hpp    the one path that takes a run to its end (run, resume, sweep)
// progress_line.hpp the progress line (for people) and its JSON form (for programs)
// commands.hpp      run, resume, info, check
// sweep.hpp         sweep
// wait_policy.hpp   OpenMP's spin at a barrier, set before libgomp reads it
#include "command_line.hpp"
#include "commands.hpp"
#include "exit_codes.hpp"
#include "interruptible.hpp"
#include "run_to_end.hpp"
#include "sweep.hpp"
#include "wait_policy.hpp"

#include <grainca/build_commit.hpp>
#include <grainca/grainca.hpp>
#include <grainca/io/runner.hpp>
#ifdef GRAINCA_MPI
#include <grainca/mpi/distributed.hpp>
#endif

#include <csignal>
#include <cstdlib>
#include <exception>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

namespace {

using namespace grainca::app;

std::string joined(const std::vector<std::string>& names) {
    std::string out;
    for (const std::string& n : names) out += (out.empty() ? "" : ", ") + n;
    return out;
}

// grainca --version: what this build holds. The commit it was built from, the kernels'
// clones and Philox's paths compiled and the ones this CPU runs, OpenMP, and the HDF5
// and MPI libraries this process has loaded (a wheel bundles its own HDF5: the one that runs, not the headers').
std::string version_text() {
    std::ostringstream os;
    os << "grainca " << grainca::version() << " (scene schema v" << grainca::scene_schema_version
       << ", output format " << grainca::io::format_version << ")\n";
    os << "commit:  " << grainca::build_commit() << "\n";
    const std::vector<std::string> clones = grainca::kernel_clones();
    os << "kernels: "
       << (clones.empty() ? "compiled once, for this build's flags"
                          : "clones " + joined(clones) + "; this CPU runs " + grainca::kernel_clone_run())
       << "\n";
    os << "philox:  " << joined(grainca::simd_width_names()) << "; this process runs " << grainca::simd_width_name();
    if (const char* cap = std::getenv("GRAINCA_SIMD"); cap && *cap) os << " (GRAINCA_SIMD=" << cap << ")";
    os << "\n";
    if (grainca::have_openmp())
        os << "OpenMP:  " << grainca::openmp_version() << ", up to " << grainca::default_threads() << " threads, wait "
           << wait_policy_text() << "\n";
    else
        os << "OpenMP:  none (serial, the same results)\n";
    unsigned major = 0, minor = 0, release = 0;
    H5get_libversion(&major, &minor, &release);
    os << "HDF5:    " << major << "." << minor << "." << release << "\n";
#ifdef GRAINCA_MPI
    char library[MPI_MAX_LIBRARY_VERSION_STRING] = {};
    int length = 0, version = 0, subversion = 0;
    MPI_Get_library_version(library, &length);
    MPI_Get_version(&version, &subversion);
    const std::string name(library, library + length);
    os << "MPI:     " << name.substr(0, name.find_first_of(",\n")) << " (MPI " << version << "." << subversion << ")\n";
#else
    os << "MPI:     none (a serial build: under mpirun every rank would run the whole scene)\n";
#endif
    return os.str();
}

int run_main(int argc, char** argv) {
    std::ios::sync_with_stdio(true);
    grainca::io::h5::quiet();
    try {
        CommandLine cl;
        if (const auto done = cl.parse(argc, argv)) return *done;
        const Options& a = cl.options();
        if (a.command == "run") return cmd_run(a);
        if (a.command == "resume") return cmd_resume(a);
        if (a.command == "info") return cmd_info(a);
        if (a.command == "check") return cmd_check(a);
        return cmd_sweep(a);
    } catch (const CommandLine::Version&) {
        std::cout << version_text();
        return exit_done;
    } catch (const StoppedEarly& e) {
        std::cerr << "grainca: " << e.what() << std::endl;
        std::cout << std::flush;
#ifdef GRAINCA_MPI
        MPI_Abort(MPI_COMM_WORLD, exit_interrupted);  // the other ranks wait to serve a run that never began
#endif
        std::_Exit(exit_interrupted);  // the reading thread may still run: no exit-time clean-up
    } catch (...) {
        const Failure f = failure_of(std::current_exception());
        std::cerr << "grainca: error: " << one_line(f.message) << std::endl;
        return f.code;
    }
}

}  // namespace

// With MPI, rank 0 is the program and the other ranks serve it (mpi/distributed.hpp).
// They ignore SIGINT and SIGTERM: rank 0 takes the signal, gathers a checkpoint from
// them, and then tells them to quit.
int main(int argc, char** argv) {
    choose_wait_policy(argv);  // may execute this program again, with GOMP_SPINCOUNT set
    install_signals();  // first: a SIGTERM from here on is a checkpoint and exit 3, never death
    // No HDF5 clean-up at exit: every file grainca writes is flushed and closed (or
    // abandoned, io/hdf5.hpp's WriteFile) before, and the library's own clean-up
    // crashes on a file whose write failed.
    H5dont_atexit();
#ifdef GRAINCA_MPI
    int provided = 0;
    MPI_Init_thread(&argc, &argv, MPI_THREAD_FUNNELED, &provided);
    int rank = 0;
    MPI_Comm_rank(MPI_COMM_WORLD, &rank);
    if (rank != 0) {
        std::signal(SIGINT, SIG_IGN);
        std::signal(SIGTERM, SIG_IGN);
        grainca::mpi::serve();
        MPI_Finalize();
        return exit_done;
    }
    const int code = run_main(argc, argv);
    // A failure while running may have left the others inside a collective call (rank
    // 0 ran out of memory gathering the lattice, say): abort them rather than risk a
    // hang. The error is printed and the last checkpoint stands, as without MPI.
    if (code == exit_failure) MPI_Abort(MPI_COMM_WORLD, exit_failure);
    grainca::mpi::send_quit();
    MPI_Finalize();
    return code;
#else
    return run_main(argc, argv);
#endif
}
