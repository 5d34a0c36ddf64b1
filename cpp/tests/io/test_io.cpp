// The output file, checkpoints and exact continuation, from C++ (no subprocesses:
// the stop request that a signal would set is set by the progress callback).
#define CATCH_CONFIG_MAIN
#include <catch2/catch.hpp>

#include "common.hpp"

#include <csignal>
#include <cstdlib>
#include <fstream>
#include <string>

using namespace grainca;
using namespace grainca::test;
namespace gio = grainca::io;

namespace {

const char* cycles_scene = R"(
[lattice]
nz = 1
nx = 300
seed = 3
[time]
dt = 0.05
[initial]
kind = "powerlaw"
alpha = -2
[comminution]
beta = 0.2
[cycles]
count = 6
)";

}  // namespace

TEST_CASE("a run file holds the series, the final lattice and the snapshots", "[io]") {
    TempDir d;
    const std::string out = d.path + "/out.h5";
    gio::Run run = gio::Run::start(parse_scene_text(mixed_scene), out, opts(nullptr, 0));
    REQUIRE(run.run() == gio::RunResult::complete);
    CHECK_FALSE(gio::exists(gio::run_dir_of(out)));
    const gio::RunFile f = gio::read_run_file(out);
    CHECK(f.status == "complete");
    CHECK(f.progress.steps == 150);
    REQUIRE(f.series.size() == 31);  // every 5 steps from 0 to 150
    CHECK(f.series.step.front() == 0);
    CHECK(f.series.step.back() == 150);
    CHECK(f.snapshot_step == std::vector<std::int64_t>{0, 50, 125});
    // The last record is the final lattice.
    const auto m = row_means(f.lattice);
    for (std::size_t i = 0; i < m.size(); ++i) CHECK(f.series.mean_size[30 * m.size() + i] == m[i]);
    // Every row's grading counts all its cells.
    const std::size_t nb = f.series.bins();
    for (std::size_t i = 0; i < 12; ++i) {
        std::int64_t n = 0;
        for (std::size_t k = 0; k < nb; ++k) n += f.series.grading[(30 * 12 + i) * nb + k];
        CHECK(n == 40);
    }
}

TEST_CASE("stopped and resumed runs are bit-identical to an uninterrupted one", "[io][restart]") {
    TempDir d;
    const Scene sc = parse_scene_text(mixed_scene);
    const std::string full = d.path + "/full.h5", cut = d.path + "/cut.h5";
    run_complete(sc, full);

    for (std::int64_t stop_at : {1, 37, 50, 51, 149}) {
        INFO("stopped at step " << stop_at);
        run_interrupted_at(sc, cut, stop_at);
        CHECK_FALSE(gio::exists(cut));
        CHECK(gio::exists(gio::run_dir_of(cut) + "/checkpoint.h5"));
        resume_complete(cut, 2);
        same_files(full, cut);
        std::remove(cut.c_str());
    }
}

TEST_CASE("a damaged latest checkpoint falls back to the previous one", "[io][restart]") {
    TempDir d;
    const Scene sc = parse_scene_text(mixed_scene);
    const std::string full = d.path + "/full.h5", cut = d.path + "/cut.h5";
    run_complete(sc, full);
    run_interrupted_at(sc, cut, 80);
    const std::string ck = gio::run_dir_of(cut) + "/checkpoint.h5";
    REQUIRE(gio::exists(gio::run_dir_of(cut) + "/checkpoint_prev.h5"));
    REQUIRE(::truncate(ck.c_str(), 1000) == 0);
    std::string warning;
    gio::RunOptions o = opts(nullptr, 0);
    o.warn = [&](const std::string& w) { warning = w; };
    gio::Run again = gio::Run::resume(cut, std::nullopt, o);
    CHECK(again.simulation().steps() == 75);  // the checkpoint before, at t = 1.5
    CHECK(warning.find("using") != std::string::npos);
    REQUIRE(again.run() == gio::RunResult::complete);
    same_files(full, cut);
}

TEST_CASE("resume --end extends a finished run exactly", "[io][restart]") {
    TempDir d;
    Scene sc = parse_scene_text(mixed_scene);
    const std::string full = d.path + "/full.h5", part = d.path + "/part.h5";
    run_complete(sc, full);
    sc.time.end = 1.33;  // step 67, between two records
    run_complete(sc, part);
    CHECK(gio::read_run_file(part).series.step.back() == 67);
    gio::Run more = gio::Run::resume(part, 3.0, opts(nullptr, 0));
    REQUIRE(more.run() == gio::RunResult::complete);
    const gio::RunFile a = gio::read_run_file(full), b = gio::read_run_file(part);
    CHECK((a.lattice == b.lattice).all());
    CHECK(a.snapshot_step == b.snapshot_step);
    // The extended series has the old end (step 67) as an extra record.
    CHECK(b.series.size() == a.series.size() + 1);
    CHECK_THROWS_AS(gio::Run::resume(part, 1.0, opts(nullptr, 0)), SceneError);
}

TEST_CASE("cycles of crushing resume exactly, even mid-cycle", "[io][restart]") {
    TempDir d;
    const Scene sc = parse_scene_text(cycles_scene);
    const std::string full = d.path + "/full.h5", cut = d.path + "/cut.h5";
    run_complete(sc, full);
    const gio::RunFile f = gio::read_run_file(full);
    CHECK(f.progress.cycles_done == 6);
    CHECK(f.series.size() == 7);  // the start and one record per cycle
    for (std::int64_t stop_at : {std::int64_t(3), f.series.step[2], f.series.step[2] + 1}) {
        run_interrupted_at(sc, cut, stop_at);
        resume_complete(cut);
        same_files(full, cut);
        std::remove(cut.c_str());
    }
}

TEST_CASE("bad files are FileErrors that name the file", "[io][bad]") {
    TempDir d;
    const std::string empty = d.path + "/empty.h5", junk = d.path + "/junk.h5", good = d.path + "/good.h5",
                      cut = d.path + "/cut.h5";
    std::ofstream(empty).close();
    std::ofstream(junk) << "this is not HDF5 at all";
    REQUIRE(gio::Run::start(parse_scene_text(mixed_scene), good, opts(nullptr, 0)).run() == gio::RunResult::complete);
    std::system(("head -c 3000 '" + good + "' > '" + cut + "'").c_str());
    for (const std::string& p : {empty, junk, cut, d.path + "/missing.h5"}) {
        INFO(p);
        try {
            gio::read_run_file(p);
            FAIL("no error");
        } catch (const gio::FileError& e) {
            const std::string m = e.what();
            CHECK(m.rfind(p, 0) == 0);
            CHECK(m.find('\n') == std::string::npos);
        }
    }
}

TEST_CASE("one run directory is run by one process at a time", "[io]") {
    TempDir d;
    const std::string out = d.path + "/out.h5";
    volatile std::sig_atomic_t stop = 0;
    gio::Run first = gio::Run::start(parse_scene_text(mixed_scene), out, opts(&stop, 10));
    CHECK_THROWS_AS(gio::Run::resume(out, std::nullopt, opts(nullptr, 0)), gio::FileError);
    REQUIRE(first.run() == gio::RunResult::interrupted);
}

TEST_CASE("a checkpoint of another scene is refused", "[io][bad]") {
    TempDir d;
    const std::string a = d.path + "/a.h5", b = d.path + "/b.h5";
    volatile std::sig_atomic_t stop = 0;
    Scene sa = parse_scene_text(mixed_scene), sb = sa;
    sb.lattice.seed = 8;
    REQUIRE(gio::Run::start(sa, a, opts(&stop, 60)).run() == gio::RunResult::interrupted);
    stop = 0;
    REQUIRE(gio::Run::start(sb, b, opts(&stop, 60)).run() == gio::RunResult::interrupted);
    std::system(("cp '" + gio::run_dir_of(b) + "/checkpoint.h5' '" + gio::run_dir_of(a) + "/checkpoint.h5'").c_str());
    try {
        gio::Run::resume(a, std::nullopt, opts(nullptr, 0));
        FAIL("no error");
    } catch (const gio::FileError& e) {
        CHECK(std::string(e.what()).find("lattice.seed") != std::string::npos);
    }
}

TEST_CASE("a write that fails midway leaves no file and HDF5 fit to write the next", "[io][reliability]") {
    // A failure while the lattice is written (here the rows' source throws, as a
    // full disk would make HDF5 fail): the file is abandoned and removed, never left
    // looking whole; the same path is then written and read back as if nothing happened.
    TempDir d;
    const std::string out = d.path + "/out.h5", ck = d.path + "/ck.h5";
    volatile std::sig_atomic_t stop = 0;
    gio::Run run = gio::Run::start(parse_scene_text(mixed_scene), out, opts(&stop, 20));
    REQUIRE(run.run() == gio::RunResult::interrupted);
    const gio::RunFile rf = gio::read_run_file(gio::run_dir_of(out) + "/checkpoint.h5");
    const gio::RowsOut failing = [](Index first, Index, double*) {
        if (first >= 0) throw gio::IoError("the rows cannot be had");
    };
    CHECK_THROWS_AS(gio::write_run_file(ck, rf, failing), gio::IoError);
    CHECK_FALSE(gio::exists(ck));
    CHECK_THROWS_AS(gio::write_snapshot_file(ck, rf.scene_text, 0, 0.0, 12, 40, failing), gio::IoError);
    CHECK_FALSE(gio::exists(ck));
    gio::write_run_file(ck, rf, gio::rows_of(rf.lattice));
    const gio::RunFile back = gio::read_run_file(ck);
    CHECK((back.lattice == rf.lattice).all());
    CHECK(back.series.mean_size == rf.series.mean_size);
}

TEST_CASE("an attribute that disagrees with the data is refused", "[io][reliability]") {
    TempDir d;
    const std::string out = d.path + "/out.h5";
    REQUIRE(gio::Run::start(parse_scene_text(mixed_scene), out, opts(nullptr, 0)).run() == gio::RunResult::complete);
    gio::RunFile rf = gio::read_run_file(out);
    for (int k = 0; k < 3; ++k) {
        gio::RunFile bad = rf;
        const std::string p = d.path + "/bad" + std::to_string(k) + ".h5";
        if (k == 0) bad.progress.steps += 1;
        if (k == 1) bad.progress.counters[rule_registry().counter_index("crushes")] += 1;
        if (k == 2) bad.series.mean_size.back() *= 1.0000001;
        gio::write_run_file(p, bad, gio::rows_of(rf.lattice));
        INFO(k);
        CHECK_THROWS_AS(gio::read_run_file(p), gio::FileError);
    }
}
