// The open, flowing layer ([flow], docs/flow.md): the table's checks, exact volume
// conservation, bits independent of threads, and the residence-time distribution of a
// tracer against the exact one of the advection rule.
#include <grainca/grainca.hpp>

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

using namespace grainca;

static std::string lattice(int nz, int nx, double dt, double end) {
    return "[lattice]\nnz = " + std::to_string(nz) + "\nnx = " + std::to_string(nx) + "\nseed = 11\n[time]\ndt = " +
           std::to_string(dt) + "\nend = " + std::to_string(end) + "\n";
}
static const std::string small = lattice(8, 40, 0.01, 0.5) + "[initial]\nkind = \"powerlaw\"\n";

TEST_CASE("[flow] is read, printed in canonical form and read back the same") {
    const Scene sc = parse_scene_text(small + "[flow]\nstations = 3\ndx = 0.5\n[flow.inflow]\nkind = \"bidisperse\"\n");
    const FlowParams* p = sc.params<Advection>();
    REQUIRE(p);
    CHECK(p->stations == 3);
    CHECK(p->dx == 0.5);
    CHECK(p->velocity == VelocityKind::shear);
    REQUIRE(p->inflow);
    CHECK(p->inflow->kind == InitialKind::bidisperse);
    CHECK(sc.on<Advection>());
    const std::string text = to_toml_text(sc);
    CHECK(to_toml_text(parse_scene_text(text)) == text);
    // Plug flow and a profile per row read back too.
    for (const char* v : {"velocity = 0.25\n", "velocity = [0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7]\n"}) {
        const Scene s2 = parse_scene_text(small + "[flow]\n" + v);
        CHECK(to_toml_text(parse_scene_text(to_toml_text(s2))) == to_toml_text(s2));
    }
    // Velocity "shear" is the integral of the shear rate to the row centre: z_i for simple shear.
    const std::vector<double> u = flow_velocity(*p, sc);
    for (Index i = 0; i < sc.lattice.nz; ++i) CHECK(u[i] == Approx(row_centre(i, sc.lattice.nz)).epsilon(1e-14));
    // A scene without [flow] prints as before: no flow table.
    CHECK(to_toml_text(parse_scene_text(small)).find("flow") == std::string::npos);
}

TEST_CASE("bad [flow] tables are refused with one line naming the key") {
    const auto refused = [](const std::string& tables, const std::string& words) {
        CHECK_THROWS_WITH(parse_scene_text(small + tables), Catch::Contains(words));
    };
    refused("[flow]\nstattions = 3\n", "unknown key flow.stattions (did you mean flow.stations?)");
    refused("[flow]\nstations = 0\n", "flow.stations must be in 1..");
    refused("[flow]\ndx = 0\n", "flow.dx must be > 0");
    refused("[flow]\nvelocity = -1\n", "flow.velocity must be >= 0");
    refused("[flow]\nvelocity = [0, 0.1, 0.2, -0.3, 0.4, 0.5, 0.6, 0.7]\n", "flow.velocity must hold speeds >= 0 (row 3");
    refused("[flow]\nvelocity = [0.1, 0.2]\n", "flow.velocity must hold lattice.nz = 8 values (got 2)");
    refused("[flow]\nvelocity = \"fast\"\n", "flow.velocity must be \"shear\", a number or an array");
    refused("[flow]\nvelocity = 100.0\ndx = 0.5\n", "time.dt must be <= 0.005");
    refused("[flow]\n[flow.inflow]\nkind = \"array\"\n", "flow.inflow.kind = \"array\" is not a grading");
    refused("[flow]\n[flow.inflow]\nalpah = 1\n", "unknown key flow.inflow.alpah (did you mean flow.inflow.alpha?)");
    refused("[flow]\n[flow.inflow]\nkind = \"powerlaw\"\norder = \"sorted\"\n", "unknown key flow.inflow.order");
    refused("[flow]\ninflow = 3\n", "flow.inflow must be a table");
    CHECK_THROWS_WITH(parse_scene_text(lattice(8, 40, 0.01, 0.5) + "[initial]\n[comminution]\n[cycles]\ncount = 2\n[flow]\n"),
                      Catch::Contains("[cycles] is for closed systems: remove") && Catch::Contains("[flow]"));
    // A flow scene is a channel, never one Simulation.
    CHECK_THROWS_WITH(Simulation(parse_scene_text(small + "[flow]\n")), Catch::Contains("is a channel of stations"));
}

// Every cell's size, sorted: the multiset of a set of lattices and extra grains.
static std::vector<double> sorted_sizes(const std::vector<const Lattice*>& ls, const std::vector<double>& extra) {
    std::vector<double> all(extra);
    for (const Lattice* l : ls) all.insert(all.end(), l->data(), l->data() + l->size());
    std::sort(all.begin(), all.end());
    return all;
}

TEST_CASE("advection conserves volume exactly: what leaves a station enters the next or the outflow") {
    // Segregation and mixing permute cells within a station, so every grain keeps its
    // size: the grains in the stations and the outflow are exactly those that started
    // there and came in with the inflow.
    const Scene sc = parse_scene_text(lattice(16, 64, 0.01, 2.0) +
                                      "[initial]\nkind = \"powerlaw\"\n[segregation]\nk_s = 2.0\n[mixing]\nD = 0.005\n"
                                      "[flow]\nstations = 3\ndx = 0.1\n[flow.inflow]\nkind = \"powerlaw\"\nalpha = 1.0\n");
    Channel ch(sc, 1);
    const std::vector<double> edges = {0.01, 0.1, 0.3, 0.5, 0.7, 0.9, 1.0};
    ch.tally(edges);
    std::vector<const Lattice*> start_ptrs;
    std::vector<Lattice> start;
    for (Index c = 0; c < ch.stations(); ++c) start.push_back(ch.station(c).lattice());
    for (const Lattice& l : start) start_ptrs.push_back(&l);
    std::vector<double> inflow, outflow;
    std::vector<std::int64_t> in_rows(16, 0), out_rows(16, 0);
    for (int n = 0; n < 200; ++n) {
        REQUIRE(ch.step());
        for (Index i = 0; i < 16; ++i) {
            const auto& a = ch.last_inflow()[static_cast<std::size_t>(i)];
            const auto& b = ch.last_outflow()[static_cast<std::size_t>(i)];
            REQUIRE(a.size() == b.size());  // row by row, as many in as out, every step
            inflow.insert(inflow.end(), a.begin(), a.end());
            outflow.insert(outflow.end(), b.begin(), b.end());
            in_rows[static_cast<std::size_t>(i)] += static_cast<std::int64_t>(a.size());
            out_rows[static_cast<std::size_t>(i)] += static_cast<std::int64_t>(b.size());
        }
    }
    for (Index i = 0; i < 16; ++i) CHECK(out_rows[static_cast<std::size_t>(i)] == ch.outflow_cells(i));
    // The tallies (the record of the deposit and of the feed) bin the same grains: per
    // row and bin, what the grains that moved were.
    Tally out(edges, 16), in(edges, 16);
    {
        std::vector<std::vector<double>> o(16), n(16);
        o[0] = outflow;  // all in row 0's slot: compare totals per bin below
        n[0] = inflow;
        out.add(o);
        in.add(n);
    }
    for (std::size_t k = 0; k < edges.size(); ++k) {
        std::int64_t o = 0, n = 0;
        for (Index i = 0; i < 16; ++i) {
            o += ch.outflow_tally().counts[static_cast<std::size_t>(i) * edges.size() + k];
            n += ch.inflow_tally().counts[static_cast<std::size_t>(i) * edges.size() + k];
        }
        CHECK(o == out.counts[k]);
        CHECK(n == in.counts[k]);
    }
    for (Index i = 0; i < 16; ++i) {
        std::int64_t o = 0;
        for (std::size_t k = 0; k < edges.size(); ++k) o += ch.outflow_tally().counts[static_cast<std::size_t>(i) * edges.size() + k];
        CHECK(o == ch.outflow_cells(i));
    }
    CHECK(ch.counters()["advected"] == 3 * static_cast<std::uint64_t>(outflow.size()));
    CHECK(outflow.size() > 1000);  // the shear profile's rows moved most of a station
    CHECK(ch.counters()["segregation_swaps"] > 0);
    std::vector<const Lattice*> now;
    for (Index c = 0; c < ch.stations(); ++c) now.push_back(&ch.station(c).lattice());
    CHECK(sorted_sizes(now, outflow) == sorted_sizes(start_ptrs, inflow));
    // and something did change: the inflow's grading is another than the stations'
    CHECK(sorted_sizes(now, {}) != sorted_sizes(start_ptrs, {}));
}

TEST_CASE("a channel's bits do not depend on the thread count") {
    // Lattices below 2^16 cells run on one thread whatever is asked, so these are larger.
    const Scene sc = parse_scene_text(lattice(64, 1100, 0.002, 0.02) +
                                      "[initial]\n[comminution]\nk_b = 5.0\n[segregation]\n[mixing]\n"
                                      "[flow]\nstations = 3\ndx = 0.01\n");
    Channel one(sc, 1), two(sc, 2);
    one.run();
    two.run();
    REQUIRE(one.steps() == 10);
    for (Index c = 0; c < one.stations(); ++c) CHECK((one.station(c).lattice() == two.station(c).lattice()).all());
    CHECK(one.counters() == two.counters());
    CHECK(one.counters()["advected"] > 0);
    CHECK(one.counters()["crushes"] > 0);
}

TEST_CASE("a channel restored from its state goes on bit for bit") {
    const Scene sc = parse_scene_text(lattice(10, 48, 0.01, 0.4) +
                                      "[initial]\n[comminution]\nk_b = 2.0\n[segregation]\n[mixing]\n"
                                      "[flow]\nstations = 3\ndx = 0.05\nvelocity = 0.37\n");
    Channel whole(sc, 1), first(sc, 1);
    const std::vector<double> edges = {0.1, 0.3, 0.6, 1.0};
    whole.tally(edges);
    first.tally(edges);
    whole.run();
    first.run_to_step(17);
    std::vector<Lattice> state;
    for (Index c = 0; c < first.stations(); ++c) state.push_back(first.station(c).lattice());
    Channel again(sc, 2);
    again.restore(state, first.progress());
    again.tally(edges, first.outflow_tally(), first.inflow_tally());
    again.run();
    REQUIRE(again.steps() == whole.steps());
    for (Index c = 0; c < whole.stations(); ++c) CHECK((again.station(c).lattice() == whole.station(c).lattice()).all());
    CHECK(again.counters() == whole.counters());
    CHECK(whole.counters()["advected"] > 0);
    // The schedule is fractional (0.37 * 48 * 0.01 / 0.05 = 3.552 cells a step): the
    // restored run moves the same cells in each step as the whole one did.
    CHECK(again.outflow_cells(0) == whole.outflow_cells(0));
    CHECK(again.outflow_tally().counts == whole.outflow_tally().counts);
    CHECK(again.inflow_tally().counts == whole.inflow_tally().counts);
}

TEST_CASE("station 0 of a channel whose grains stand still is the closed column of its scene") {
    const std::string rules = "[initial]\n[comminution]\nk_b = 2.0\n[segregation]\n[mixing]\n";
    const Scene closed = parse_scene_text(lattice(12, 50, 0.01, 0.3) + rules);
    const Scene still = parse_scene_text(lattice(12, 50, 0.01, 0.3) + rules + "[flow]\nstations = 2\nvelocity = 0\n");
    CHECK(!still.on<Advection>());
    Simulation col(closed, std::nullopt, 1);
    Channel ch(still, 1);
    col.run();
    ch.run();
    CHECK((ch.station(0).lattice() == col.lattice()).all());
    CHECK(!(ch.station(1).lattice() == col.lattice()).all());  // station 1 draws its own
}

// The exact expected tracer fraction in the outflow of each step (docs/flow.md): with
// q(n) = m(n) / N_x, f_c(n + 1) = (1 - q(n)) f_c(n) + q(n) f_{c-1}(n), f_{-1} = 1,
// f_c(0) = 0; the outflow of step n is a uniform sample of the last station: f_last(n).
static std::vector<double> exact_step_response(const Advection& a, Index row, Index nx, Index stations, int steps) {
    std::vector<double> f(static_cast<std::size_t>(stations), 0.0), out;
    for (int n = 0; n < steps; ++n) {
        out.push_back(f.back());
        const double q = static_cast<double>(a.moving(row, static_cast<std::uint64_t>(n))) / static_cast<double>(nx);
        for (Index c = stations - 1; c >= 0; --c) {
            const double upstream = c == 0 ? 1.0 : f[static_cast<std::size_t>(c - 1)];
            f[static_cast<std::size_t>(c)] = (1 - q) * f[static_cast<std::size_t>(c)] + q * upstream;
        }
    }
    return out;
}

TEST_CASE("the tracer's residence-time distribution is the exact one of the advection rule") {
    // Every other rule off: rows are independent replicas of one row's chain of tanks.
    // The stations start small (0.5) and the inflow is large (1): the large fraction of
    // each step's outflow estimates F(n), the cumulative residence-time distribution.
    // Two speeds, each on 200 rows: 5 cells per step (q = 0.05, a negative binomial
    // chain), and 2.5 cells per step (m alternates 2 and 3: the recurrence, not a closed form).
    const int nz = 400, nx = 100, stations = 4, steps = 600;
    std::string v = "velocity = [";
    for (int i = 0; i < nz; ++i) v += std::string(i ? ", " : "") + (i < 200 ? "0.5" : "0.25");
    v += "]\n";
    const Scene sc = parse_scene_text(lattice(nz, nx, 0.01, 6.0) +
                                      "[initial]\nkind = \"bidisperse\"\nfraction_small = 1.0\n[flow]\nstations = 4\ndx = 0.1\n" + v +
                                      "[flow.inflow]\nkind = \"bidisperse\"\nfraction_small = 0.0\n");
    Channel ch(sc, 1);
    const Advection a(*sc.params<Advection>(), RuleSetup{sc, shear_rate(sc), Band::whole(nz), false});
    CHECK(a.moving(0, 7) == 5);
    CHECK(a.moving(200, 0) + a.moving(200, 1) == 5);
    // x[i][n]: the large fraction of row i's outflow in step n; old[i]: the small (first)
    // grains that have left row i.
    std::vector<std::vector<double>> x(nz);
    std::vector<std::int64_t> old(nz, 0);
    for (int n = 0; n < steps; ++n) {
        REQUIRE(ch.step());
        for (int i = 0; i < nz; ++i) {
            const auto& out = ch.last_outflow()[static_cast<std::size_t>(i)];
            REQUIRE(!out.empty());
            x[i].push_back(static_cast<double>(std::count(out.begin(), out.end(), 1.0)) / static_cast<double>(out.size()));
            old[i] += std::count(out.begin(), out.end(), 0.5);
        }
    }
    for (int group = 0; group < 2; ++group) {
        const int first = 200 * group, rows = 200;
        const std::vector<double> F = exact_step_response(a, first, nx, stations, steps);
        // F at nine steps across its rise, from half the mean residence time (80 steps,
        // 160 for the slower rows) to 2.5 times it. (The mean residence time itself is no
        // test: volume conservation fixes it, Little's law, which the identity below checks.)
        double tau_exact = 0;
        for (int n = 0; n < steps; ++n) tau_exact += 1 - F[n];
        // Tolerance: the rows are independent and identically distributed, so the mean of
        // 200 rows has standard error sd / sqrt(200), sd the rows' sample deviation. Each
        // check allows 4.5 standard errors: 9 checks per group, 18 in all, any fails with
        // probability below 18 * 6.8e-6 = 1.2e-4 if the engine is right (normal
        // approximation; a mean of 200 bounded replicas).
        const auto within = [&](const std::vector<double>& per_row, double exact, const std::string& what) {
            double mean = 0, var = 0;
            for (double t : per_row) mean += t;
            mean /= rows;
            for (double t : per_row) var += (t - mean) * (t - mean);
            const double se = std::sqrt(var / (rows - 1) / rows);
            INFO(what << ": measured " << mean << ", exact " << exact << ", standard error " << se);
            CHECK(se > 0);
            CHECK(std::abs(mean - exact) <= 4.5 * se);
        };
        const int mean_steps = group == 0 ? 80 : 160;
        for (int k = 0; k <= 8; ++k) {
            const int n = mean_steps * (2 + k) / 4;
            std::vector<double> at(rows);
            for (int r = 0; r < rows; ++r) at[r] = x[first + r][n];
            within(at, F[n], "F(" + std::to_string(n) + "), speed group " + std::to_string(group));
        }
        // The window holds the whole distribution (F near 1 at its end), so tau_exact is
        // the mean residence time itself: a sum of N_c geometric waits, N_c / q = 80 steps
        // at q = 0.05; about 160 for the schedule 2, 3, 2, 3, ... (mean q 0.025).
        CHECK(F.back() > 0.999);
        CHECK(tau_exact == Approx(group == 0 ? 80.0 : 160.0).epsilon(0.01));
    }
    // Exactly: every first grain of a row has left it or is still in one of its stations.
    for (int i = 0; i < nz; ++i) {
        std::int64_t still = 0;
        for (Index c = 0; c < stations; ++c) still += (ch.station(c).lattice().row(i) == 0.5).count();
        CHECK(old[i] + still == static_cast<std::int64_t>(stations) * nx);
    }
}
