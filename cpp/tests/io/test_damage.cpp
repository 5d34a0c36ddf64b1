// Damage HDF5 1.10 does not catch, and what a run costs per snapshot (issue 24).
#include <catch2/catch.hpp>

#include "common.hpp"

#include <cstring>
#include <fstream>
#include <iterator>
#include <string>
#include <sys/stat.h>
#include <unistd.h>
#include <vector>

using namespace grainca;
using namespace grainca::test;
namespace gio = grainca::io;

namespace {

std::vector<unsigned char> bytes_of(const std::string& p) {
    std::ifstream f(p, std::ios::binary);
    return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}
void write_bytes(const std::string& p, const std::vector<unsigned char>& b) {
    std::ofstream(p, std::ios::binary).write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(b.size()));
}
void put_le(unsigned char* p, std::uint64_t v, int n) {
    for (int k = 0; k < n; ++k) p[k] = static_cast<unsigned char>(v >> (8 * k));
}
long long file_size(const std::string& p) {
    struct stat st;
    REQUIRE(::stat(p.c_str(), &st) == 0);
    return static_cast<long long>(st.st_size);
}

}  // namespace

TEST_CASE("a global heap collection is checked against the file format", "[io][reliability]") {
    // 4096 bytes: the header, object 1 (10 bytes, padded to 16), object 2 (3 bytes), free space.
    std::vector<unsigned char> c(4096, 0);
    std::memcpy(c.data(), "GCOL\x01", 5);
    put_le(&c[8], 4096, 8);
    put_le(&c[16], 1, 2), put_le(&c[24], 10, 8);
    put_le(&c[48], 2, 2), put_le(&c[56], 3, 8);
    put_le(&c[72], 0, 2), put_le(&c[80], 4096 - 72, 8);
    CHECK(gio::h5::driver::collection_problem(c.data(), 4096) == "");
    auto broken = [&](std::size_t at, std::uint64_t v, int n) {
        std::vector<unsigned char> d = c;
        put_le(&d[at], v, n);
        return gio::h5::driver::collection_problem(d.data(), 4096);
    };
    CHECK(broken(24, 10 + (std::uint64_t(1) << 40), 8).find("runs past its end") != std::string::npos);
    CHECK(broken(24, 5000, 8).find("runs past its end") != std::string::npos);
    CHECK(broken(80, 4096 - 80, 8).find("free space") != std::string::npos);  // HDF5 1.10.8 loops for ever on this
    CHECK(broken(48, 1, 2).find("appears twice") != std::string::npos);
}

TEST_CASE("a damaged size in a file's string heap is a FileError, never a crash", "[io][reliability]") {
    TempDir d;
    const std::string out = d.path + "/out.h5";
    run_complete(parse_scene_text(mixed_scene), out);
    const std::vector<unsigned char> raw = bytes_of(out);
    const unsigned char sig[] = {'G', 'C', 'O', 'L', 1};
    const auto at = static_cast<std::size_t>(std::search(raw.begin(), raw.end(), sig, sig + 5) - raw.begin());
    REQUIRE(at < raw.size());
    // Every byte of the first object's size (HDF5 1.10.8 read past the heap on the high ones).
    for (std::size_t b = 0; b < 8; ++b) {
        std::vector<unsigned char> bad = raw;
        bad[at + 16 + 8 + b] ^= 0x40;
        const std::string p = d.path + "/bad" + std::to_string(b) + ".h5";
        write_bytes(p, bad);
        INFO(b);
        CHECK_THROWS_AS(gio::read_run_file(p), gio::FileError);
    }
}

TEST_CASE("a snapshot file does not grow with the number of snapshots", "[io][reliability]") {
    // It carries the run's scene without its snapshot times: with them, each of n
    // snapshot files held (and each check parsed) a list of n times.
    TempDir d;
    Scene few = parse_scene_text(mixed_scene), many = few;
    for (int k = 0; k < 5000; ++k) many.output.snapshots.push_back(10.0 + k);  // after time.end: never taken
    run_interrupted_at(few, d.path + "/few.h5", 60);
    run_interrupted_at(many, d.path + "/many.h5", 60);
    for (const char* n : {"snapshot_000000.h5", "snapshot_000001.h5"})
        CHECK(file_size(d.path + "/few.h5.run/" + n) == file_size(d.path + "/many.h5.run/" + n));
    resume_complete(d.path + "/many.h5");
    CHECK(gio::read_run_file(d.path + "/many.h5").snapshot_time.size() == 3);
}

TEST_CASE("a resume from the previous checkpoint drops the damaged latest", "[io][restart]") {
    TempDir d;
    const Scene sc = parse_scene_text(mixed_scene);
    const std::string full = d.path + "/full.h5", cut = d.path + "/cut.h5", dir = gio::run_dir_of(cut);
    run_complete(sc, full);
    run_interrupted_at(sc, cut, 80);  // checkpoint.h5 at step 80, checkpoint_prev.h5 at 75
    REQUIRE(::truncate((dir + "/checkpoint.h5").c_str(), 2000) == 0);
    volatile std::sig_atomic_t stop = 0;
    std::string warning;
    gio::RunOptions o = opts(&stop, 90);
    o.warn = [&](const std::string& w) { warning = w; };
    {
        gio::Run again = gio::Run::resume(cut, std::nullopt, o);
        CHECK(again.simulation().steps() == 75);
        CHECK(warning.find("; using the previous checkpoint " + dir + "/checkpoint_prev.h5 instead") != std::string::npos);
        CHECK_FALSE(gio::exists(dir + "/checkpoint.h5"));
        REQUIRE(again.run() == gio::RunResult::interrupted);  // the next checkpoint, at step 90
    }
    // The previous checkpoint is still step 75's, whole; not the damaged one.
    CHECK(gio::read_run_file(dir + "/checkpoint_prev.h5").progress.steps == 75);
    CHECK(gio::read_run_file(dir + "/checkpoint.h5").progress.steps == 90);
    resume_complete(cut);
    const gio::RunFile a = gio::read_run_file(full), b = gio::read_run_file(cut);
    CHECK(a.series.mean_size == b.series.mean_size);
    CHECK((a.lattice == b.lattice).all());
}

TEST_CASE("a file just written is checked against what was meant, value by value", "[io][reliability]") {
    TempDir d;
    const std::string out = d.path + "/out.h5", p = d.path + "/p.h5";
    run_complete(parse_scene_text(mixed_scene), out);
    const gio::RunFile rf = gio::read_run_file(out);
    gio::write_run_file(p, rf, gio::rows_of(rf.lattice));
    gio::check_written_run_file(p, rf);
    gio::RunFile other = rf;
    other.series.grading[7] += 1;  // in memory only: the file holds the value before
    other.series.grading[8] -= 1;
    CHECK_THROWS_AS(gio::check_written_run_file(p, other), gio::FileError);
}
