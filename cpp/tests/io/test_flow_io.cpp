// A flow scene's output ([flow], docs/flow.md): the file's layout with its station
// dimension, volume balance in the file itself, exact restart of a channel, bits
// independent of threads, and one-line errors for bad input.
#include <catch2/catch.hpp>

#include "common.hpp"

#include <csignal>
#include <string>
#include <vector>

using namespace grainca;
using namespace grainca::test;
namespace gio = grainca::io;

namespace {

using ChannelRun = gio::BasicRun<Channel>;

// 3 stations of 6 x 24 cells, every rule on, records, checkpoints and snapshots: 60 steps.
std::string flow_scene(bool comminution) {
    return std::string(R"(
[lattice]
nz = 6
nx = 24
seed = 5
[time]
dt = 0.01
end = 0.6
[initial]
kind = "powerlaw"
alpha = -2
)") + (comminution ? "[comminution]\nk_b = 2\nbeta = 0.3\n" : "") +
           R"(
[segregation]
k_s = 0.5
[mixing]
D = 0.002
[flow]
stations = 3
dx = 0.25
[flow.inflow]
kind = "bidisperse"
small = 0.2
large = 1.0
fraction_small = 0.5
[output]
every = 0.05
checkpoint_every = 0.2
snapshots = [0.0, 0.3]
)";
}

std::vector<hsize_t> dims_of(hid_t f, const std::string& name) {
    gio::h5::Handle d = gio::h5::opened(H5Dopen2(f, name.c_str(), H5P_DEFAULT), H5Dclose, name);
    gio::h5::Handle sp = gio::h5::opened(H5Dget_space(d), H5Sclose, name);
    std::vector<hsize_t> dims(static_cast<std::size_t>(H5Sget_simple_extent_ndims(sp)));
    H5Sget_simple_extent_dims(sp, dims.data(), nullptr);
    return dims;
}

}  // namespace

TEST_CASE("a flow run's file has a station dimension and holds every station", "[io][flow]") {
    TempDir d;
    const std::string out = d.path + "/flow.h5";
    const Scene sc = parse_scene_text(flow_scene(true));
    REQUIRE(ChannelRun::start(sc, out, opts<Channel>(nullptr, 0)).run() == gio::RunResult::complete);
    const gio::RunFile f = gio::read_run_file(out);
    const std::size_t nt = 13, nb = f.series.bins();  // a record every 5 steps, 0 to 60
    REQUIRE(f.series.size() == nt);
    CHECK(f.snapshot_step == std::vector<std::int64_t>{0, 30});
    {
        const gio::h5::Handle h = gio::open_run_file(out);
        CHECK(gio::h5::read_attr_scalar<std::int64_t>(h, "stations", out) == 3);
        CHECK(dims_of(h, "station") == std::vector<hsize_t>{3});
        CHECK(dims_of(h, "mean_size") == std::vector<hsize_t>{nt, 3, 6});
        CHECK(dims_of(h, "grading") == std::vector<hsize_t>{nt, 3, 6, nb});
        CHECK(dims_of(h, "outflow_grading") == std::vector<hsize_t>{nt, 6, nb});
        CHECK(dims_of(h, "inflow_grading") == std::vector<hsize_t>{nt, 6, nb});
        CHECK(dims_of(h, "lattice") == std::vector<hsize_t>{3, 6, 24});
        CHECK(dims_of(h, "snapshots") == std::vector<hsize_t>{2, 3, 6, 24});
        // The station coordinate: (c + 1/2) dx down the slope, with its CF attributes.
        CHECK(gio::h5::read_dataset<double>(h, "station", {3}, out) == std::vector<double>{0.125, 0.375, 0.625});
        gio::h5::Handle st = gio::h5::opened(H5Dopen2(h, "station", H5P_DEFAULT), H5Dclose, "station");
        CHECK(gio::h5::read_attr_string(st, "units", out) == "1");
        CHECK(gio::h5::read_attr_string(st, "positive", out) == "down the slope");
        CHECK(gio::h5::read_attr_string(st, "long_name", out).find("distance") != std::string::npos);
    }
    // The file's lattice is the channel's, station by station: the same scene run in memory.
    Channel ch(sc, 1);
    ch.run();
    REQUIRE(f.lattice.rows() == 18);
    for (Index c = 0; c < 3; ++c) {
        CHECK((f.lattice.middleRows(c * 6, 6) == ch.station(c).lattice()).all());
        const std::vector<double> m = ch.station(c).row_mean();
        for (std::size_t i = 0; i < 6; ++i) CHECK(f.series.mean_size[((nt - 1) * 3 + static_cast<std::size_t>(c)) * 6 + i] == m[i]);
    }
    // The outflow counts the cells the schedule moved out of every row (C_i(n)).
    const FlowParams& fp = *sc.params<Advection>();
    const std::vector<FlowSchedule> sched = flow_schedule(fp, sc);
    std::int64_t total = 0;
    for (std::size_t i = 0; i < 6; ++i) {
        std::int64_t n = 0;
        for (std::size_t b = 0; b < nb; ++b) n += f.series.outflow_grading[((nt - 1) * 6 + i) * nb + b];
        CHECK(n == sched[i].crossed_by(60));
        total += n;
    }
    CHECK(total > 0);
    CHECK(f.outflow_now == std::vector<std::int64_t>(f.series.outflow_grading.end() - static_cast<std::ptrdiff_t>(6 * nb),
                                                      f.series.outflow_grading.end()));
    // The last snapshot is the channel at step 30.
    Channel half(sc, 1);
    half.run_to_step(30);
    const Lattice s1 = snapshot_of(out, sc, 1);
    for (Index c = 0; c < 3; ++c) CHECK((s1.middleRows(c * 6, 6) == half.station(c).lattice()).all());
}

TEST_CASE("without comminution, volume balances in a flow run's file bin by bin", "[io][flow]") {
    TempDir d;
    const std::string out = d.path + "/flow.h5";
    REQUIRE(ChannelRun::start(parse_scene_text(flow_scene(false)), out, opts<Channel>(nullptr, 0)).run() ==
            gio::RunResult::complete);
    const gio::RunFile f = gio::read_run_file(out);  // read_run_file checks the balance too: the test recomputes it
    const std::size_t nt = f.series.size(), nb = f.series.bins(), rows = 18, nz = 6;
    const auto& se = f.series;
    std::int64_t moved = 0;
    for (std::size_t k = 0; k < nt; ++k)
        for (std::size_t b = 0; b < nb; ++b) {
            std::int64_t stations = 0, initial = 0, outflow = 0, inflow = 0;
            for (std::size_t i = 0; i < rows; ++i) {
                stations += se.grading[(k * rows + i) * nb + b];
                initial += se.grading[i * nb + b];
            }
            for (std::size_t i = 0; i < nz; ++i) {
                outflow += se.outflow_grading[(k * nz + i) * nb + b];
                inflow += se.inflow_grading[(k * nz + i) * nb + b];
            }
            CHECK(stations + outflow == initial + inflow);
            if (k == nt - 1) moved += outflow;
        }
    CHECK(moved > 0);  // the balance is not empty: grains did leave
    // The check a reader makes finds a tally that does not balance: one outflow cell moved
    // to another bin keeps every row's count but breaks the balance in two bins.
    gio::RunFile bad = f;
    std::size_t at = 0;
    while (bad.series.outflow_grading[at] == 0) ++at;
    bad.series.outflow_grading[at] -= 1;
    bad.series.outflow_grading[at % nb == 0 ? at + 1 : at - 1] += 1;
    std::vector<double> mean = bad.series.mean_size;
    mean.erase(mean.begin(), mean.end() - static_cast<std::ptrdiff_t>(rows));
    std::vector<std::int64_t> grad(bad.series.grading.end() - static_cast<std::ptrdiff_t>(rows * nb), bad.series.grading.end());
    CHECK_NOTHROW(gio::check_consistency(f, mean, grad, "x.h5"));
    CHECK_THROWS_WITH(gio::check_consistency(bad, mean, grad, "x.h5"), Catch::Contains("x.h5: volume does not balance in size bin"));
}

TEST_CASE("the grading bins reach an inflow coarser than the initial column", "[io][flow]") {
    // A column of fines (0.02 | 0.05) fed with 0.2 | 1.0: the bins were sized from the initial
    // lattice (top edge 0.1), so every inflow grain fell in the top bin. Now they reach 1.0 and
    // the deposit's grading holds the two inflow sizes in their own bins.
    std::string text = flow_scene(false);
    const std::string from = "[initial]\nkind = \"powerlaw\"\nalpha = -2\n";
    REQUIRE(text.find(from) != std::string::npos);
    text.replace(text.find(from), from.size(), "[initial]\nkind = \"bidisperse\"\nsmall = 0.02\nlarge = 0.05\n");
    TempDir d;
    const std::string out = d.path + "/coarse.h5";
    REQUIRE(ChannelRun::start(parse_scene_text(text), out, opts<Channel>(nullptr, 0)).run() == gio::RunResult::complete);
    const gio::RunFile f = gio::read_run_file(out);
    const std::vector<double>& e = f.series.edges;
    REQUIRE(e.back() >= 1.0);
    const std::size_t nb = f.series.bins(), nz = 6, last = f.series.size() - 1;
    std::vector<std::int64_t> by_bin(nb, 0);
    for (std::size_t i = 0; i < nz; ++i)
        for (std::size_t b = 0; b < nb; ++b) by_bin[b] += f.series.outflow_grading[(last * nz + i) * nb + b];
    const std::size_t b02 = static_cast<std::size_t>(size_bin(e, 0.2)), b1 = static_cast<std::size_t>(size_bin(e, 1.0));
    CHECK(b02 != b1);
    CHECK(by_bin[b1] > 0);
    // what left is the column's fines and the inflow's two sizes, each in its own bin
    std::int64_t elsewhere = 0;
    for (std::size_t b = 0; b < nb; ++b)
        if (b != b02 && b != b1 && b != static_cast<std::size_t>(size_bin(e, 0.02)) && b != static_cast<std::size_t>(size_bin(e, 0.05)))
            elsewhere += by_bin[b];
    CHECK(elsewhere == 0);
}

TEST_CASE("a flow run stopped and resumed is bit for bit the uninterrupted run", "[io][flow][restart]") {
    TempDir d;
    const Scene sc = parse_scene_text(flow_scene(true));
    const std::string full = d.path + "/full.h5", cut = d.path + "/cut.h5";
    REQUIRE(ChannelRun::start(sc, full, opts<Channel>(nullptr, 0)).run() == gio::RunResult::complete);
    // Between records (7), on a record (25), on a checkpoint and record (40), after the last snapshot.
    for (std::int64_t stop_at : {1, 7, 25, 40, 59}) {
        INFO("stopped at step " << stop_at);
        volatile std::sig_atomic_t stop = 0;
        REQUIRE(ChannelRun::start(sc, cut, opts<Channel>(&stop, stop_at)).run() == gio::RunResult::interrupted);
        CHECK_FALSE(gio::exists(cut));
        const gio::RunFile ck = gio::read_run_file(gio::run_dir_of(cut) + "/checkpoint.h5");
        CHECK(ck.progress.steps == stop_at);
        REQUIRE(ChannelRun::resume(cut, std::nullopt, opts<Channel>(nullptr, 0, 2)).run() == gio::RunResult::complete);
        same_files(full, cut);
        std::remove(cut.c_str());
    }
    // A finished flow run extended with --end goes on as one run to the later end.
    const std::string longer = d.path + "/longer.h5", ext = d.path + "/ext.h5";
    Scene sl = sc;
    sl.time.end = 0.8;
    REQUIRE(ChannelRun::start(sl, longer, opts<Channel>(nullptr, 0)).run() == gio::RunResult::complete);
    REQUIRE(ChannelRun::start(sc, ext, opts<Channel>(nullptr, 0)).run() == gio::RunResult::complete);
    REQUIRE(ChannelRun::resume(ext, 0.8, opts<Channel>(nullptr, 0)).run() == gio::RunResult::complete);
    const gio::RunFile a = gio::read_run_file(longer), b = gio::read_run_file(ext);
    CHECK((a.lattice == b.lattice).all());
    CHECK(a.outflow_now == b.outflow_now);
    CHECK(a.inflow_now == b.inflow_now);
}

TEST_CASE("a flow run's file is the same on 1 and 2 threads", "[io][flow]") {
    TempDir d;
    const Scene sc = parse_scene_text(flow_scene(true));
    const std::string one = d.path + "/one.h5", two = d.path + "/two.h5";
    REQUIRE(ChannelRun::start(sc, one, opts<Channel>(nullptr, 0, 1)).run() == gio::RunResult::complete);
    REQUIRE(ChannelRun::start(sc, two, opts<Channel>(nullptr, 0, 2)).run() == gio::RunResult::complete);
    same_files(one, two);
}

TEST_CASE("bad flow input gets one line naming the problem", "[io][flow][bad]") {
    TempDir d;
    const std::string out = d.path + "/flow.h5";
    const Scene sc = parse_scene_text(flow_scene(false));
    // A flow scene is a channel: a closed column's run refuses it before it creates anything.
    CHECK_THROWS_WITH(gio::Run::start(sc, out, opts(nullptr, 0)), Catch::Contains("is a channel of stations"));
    CHECK_FALSE(gio::exists(gio::run_dir_of(out)));
    // A scene without [flow] is no channel.
    CHECK_THROWS_WITH(ChannelRun::start(parse_scene_text(mixed_scene), out, opts<Channel>(nullptr, 0)),
                      Catch::Contains("a channel needs a [flow] table"));
    CHECK_FALSE(gio::exists(gio::run_dir_of(out)));
    REQUIRE(ChannelRun::start(sc, out, opts<Channel>(nullptr, 0)).run() == gio::RunResult::complete);
    // Its lattice read as a closed column's, or with another number of stations.
    CHECK_THROWS_WITH(gio::run_lattice(out, 6, 24), Catch::Contains(out + ": dataset /lattice has 3 dimensions, expected 2"));
    CHECK_THROWS_WITH(gio::LatticeReader(gio::open_run_file(out), out, "lattice", -1, gio::LatticeShape{4, 6, 24}),
                      Catch::Contains(out + ": dataset /lattice holds 3 stations, which does not fit the scene (flow.stations = 4)"));
    // A tally that does not count the cells the flow moved by its record's step.
    gio::RunFile f = gio::read_run_file(out);
    const std::size_t rows = 18, nb = f.series.bins();
    std::vector<double> mean(f.series.mean_size.end() - static_cast<std::ptrdiff_t>(rows), f.series.mean_size.end());
    std::vector<std::int64_t> grad(f.series.grading.end() - static_cast<std::ptrdiff_t>(rows * nb), f.series.grading.end());
    gio::RunFile more = f;
    more.series.inflow_grading[5 * nb] += 1;  // record 0, row 5, bin 0
    CHECK_THROWS_WITH(gio::check_consistency(more, mean, grad, "x.h5"),
                      Catch::Contains("x.h5: /inflow_grading of record 0 does not count the cells the flow moves by its step in row 5"));
    gio::RunFile lost = f;
    lost.outflow_now.pop_back();
    CHECK_THROWS_WITH(gio::check_consistency(lost, mean, grad, "x.h5"),
                      Catch::Contains("x.h5: the outflow and inflow tallies do not fit the series"));
}
