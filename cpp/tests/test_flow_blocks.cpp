// A channel split into blocks of stations (flow/channel.hpp's StationLink; MPI ranks in
// mpi/channel.hpp): here each block steps on its own thread, linked through memory as
// the ranks are through MPI (a ring), so that advection on blocks is checked without
// MPI: the blocks' stations and rank 0's tallies must be the whole channel's, bit for
// bit, for every split. (tests/python/test_mpi.py runs the MPI build itself.)
#include <grainca/grainca.hpp>

#include <catch2/catch.hpp>

#include <condition_variable>
#include <limits>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

using namespace grainca;

namespace {

// What the blocks share: one slot each, and a barrier.
struct Ring {
    explicit Ring(int n) : size(n), grains(static_cast<std::size_t>(n)), flags(static_cast<std::size_t>(n)),
                           errors(static_cast<std::size_t>(n)) {}
    int size;
    std::vector<std::vector<std::vector<double>>> grains;
    std::vector<char> flags;
    std::vector<std::optional<std::pair<Index, std::string>>> errors;
    std::mutex m;
    std::condition_variable cv;
    int arrived = 0;
    std::uint64_t round = 0;
    void wait() {
        std::unique_lock<std::mutex> l(m);
        const std::uint64_t r = round;
        if (++arrived == size) {
            arrived = 0;
            ++round;
            cv.notify_all();
        } else {
            cv.wait(l, [&] { return round != r; });
        }
    }
};

class RingLink final : public StationLink {
  public:
    RingLink(Ring& ring, int rank) : ring_(ring), rank_(rank) {}
    void announce_step() override {}
    void pass(const std::vector<std::vector<double>>& leaving, std::vector<std::vector<double>>& entering) override {
        ring_.grains[static_cast<std::size_t>(rank_)] = leaving;
        ring_.wait();
        entering = ring_.grains[static_cast<std::size_t>((rank_ + ring_.size - 1) % ring_.size)];
        ring_.wait();
    }
    bool all(bool x) override {
        ring_.flags[static_cast<std::size_t>(rank_)] = x;
        ring_.wait();
        bool a = true;
        for (char f : ring_.flags) a = a && f;
        ring_.wait();
        return a;
    }
    std::optional<std::string> first_error(const std::optional<std::pair<Index, std::string>>& mine) override {
        ring_.errors[static_cast<std::size_t>(rank_)] = mine;
        ring_.wait();
        std::optional<std::pair<Index, std::string>> first;
        for (const auto& e : ring_.errors)
            if (e && (!first || e->first < first->first)) first = e;
        ring_.wait();
        if (!first) return std::nullopt;
        return first->second;
    }

  private:
    Ring& ring_;
    int rank_;
};

// What a block holds at the end of its run.
struct Block {
    Index first = 0;
    std::vector<Lattice> stations;
    Counters counters;
    Tally outflow, inflow;
    std::string error;  // the SceneError it stopped with
    bool ran = false;
};

// The blocks of `sizes` stations of the scene's channel, each built and run to `steps`
// on a thread of its own (block 0 tallies in `edges`). The checks are made after, on
// this thread.
std::vector<Block> run_in_blocks(const Scene& sc, const std::vector<Index>& sizes, std::int64_t steps,
                                 const std::vector<double>& edges) {
    const int n = static_cast<int>(sizes.size());
    Ring ring(n);
    std::vector<Block> out(static_cast<std::size_t>(n));
    std::vector<std::thread> threads;
    Index first = 0;
    for (int r = 0; r < n; ++r) {
        const StationBlock block{first, sizes[static_cast<std::size_t>(r)]};
        first += block.count;
        threads.emplace_back([&sc, &ring, &out, &edges, steps, r, block] {
            Block& b = out[static_cast<std::size_t>(r)];
            RingLink link(ring, r);
            try {
                Channel ch(sc, std::nullopt, 1, block, &link);
                if (r == 0) ch.tally(edges);
                ch.run_to_step(steps);
                b.ran = true;
                b.first = ch.first_station();
                for (Index c = 0; c < ch.stations(); ++c) b.stations.push_back(ch.station(c).lattice());
                b.counters = ch.counters();
                b.outflow = ch.outflow_tally();
                b.inflow = ch.inflow_tally();
            } catch (const SceneError& e) {
                b.error = e.what();
            }
        });
    }
    for (std::thread& t : threads) t.join();
    return out;
}

}  // namespace

TEST_CASE("a channel split into blocks of stations is the whole channel bit for bit") {
    // Every rule, an inflow of another grading, a fractional schedule (0.37 * 48 * 0.01
    // / 0.05 = 3.552 cells a step at the top): blocks of 1 to 5 stations.
    const Scene sc = parse_scene_text(
        "[lattice]\nnz = 10\nnx = 48\nseed = 11\n[time]\ndt = 0.01\nend = 0.4\n"
        "[initial]\n[comminution]\nk_b = 2.0\n[segregation]\n[mixing]\n"
        "[flow]\nstations = 5\ndx = 0.05\n[flow.inflow]\nkind = \"bidisperse\"\nsmall = 0.3\nlarge = 1.0\n");
    const std::vector<double> edges = {0.1, 0.3, 0.6, 1.0};
    Channel whole(sc, 1);
    whole.tally(edges);
    whole.run();
    REQUIRE(whole.steps() == 40);
    REQUIRE(whole.counters()["advected"] > 0);
    REQUIRE(whole.counters()["crushes"] > 0);
    for (const std::vector<Index>& sizes : std::vector<std::vector<Index>>{{5}, {2, 3}, {1, 2, 2}, {1, 1, 1, 1, 1}, {4, 1}}) {
        CAPTURE(sizes);
        const std::vector<Block> blocks = run_in_blocks(sc, sizes, whole.steps(), edges);
        Counters sum;
        for (const Block& b : blocks) {
            REQUIRE(b.ran);
            for (std::size_t c = 0; c < b.stations.size(); ++c)
                CHECK((b.stations[c] == whole.station(b.first + static_cast<Index>(c)).lattice()).all());
            for (std::size_t k = 0; k < sum.size(); ++k) sum[k] += b.counters[k];
        }
        // Block 0 draws the inflow and receives the last block's grains: the outflow.
        CHECK(blocks[0].outflow.counts == whole.outflow_tally().counts);
        CHECK(blocks[0].inflow.counts == whole.inflow_tally().counts);
        CHECK(sum == whole.counters());
    }
}

TEST_CASE("a station's error in a split channel is the first station's, on every block") {
    // Strict segregation: c passes 2 first on a station past the first block's (the
    // closed column alone, station 0, fails later or not at all), and every block stops
    // with the message the whole channel gives.
    const std::string base = "[lattice]\nnz = 23\nnx = 200\nseed = 7\n[time]\ndt = 0.03\nend = 6.0\n"
                             "[initial]\nkind = \"powerlaw\"\nalpha = -2.0\n[comminution]\nk_b = 1.0\nbeta = 0.2\n"
                             "[segregation]\nk_s = 1.0\nsubsteps = \"off\"\n[mixing]\nD = 0.005\n"
                             "[flow]\ndx = 0.1\nstations = ";
    const std::string inflow = "\n[flow.inflow]\nkind = \"layered\"\nsmall = 0.3\nlarge = 1.0\nfraction_small = 0.5\n";
    const Scene sc = parse_scene_text(base + "5" + inflow);
    std::string message;
    try {
        Channel(sc, 1).run();
    } catch (const ProbabilityError& e) {
        message = e.what();
    }
    REQUIRE(message.find("at step 27;") != std::string::npos);
    std::string alone;
    try {
        Channel(parse_scene_text(base + "1" + inflow), 1).run();
    } catch (const ProbabilityError& e) {
        alone = e.what();
    }
    REQUIRE(alone.find("at step 27;") == std::string::npos);  // not station 0's
    for (const Block& b : run_in_blocks(sc, {1, 2, 2}, 200, {})) {
        CHECK_FALSE(b.ran);
        CHECK(b.error == message);
    }
}
