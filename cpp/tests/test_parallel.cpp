// ThreadChoice (parallel.hpp): the default threads, chosen by measuring. Fed made-up
// step times, so the choices are exact: it settles on the faster candidate, spends a
// bounded share of windows on the slower one, follows a change of load, and a
// Simulation that chooses gives the bits of one that does not.
#include <grainca/scene.hpp>
#include <grainca/simulation.hpp>

#include <catch2/catch.hpp>

#include <functional>

using namespace grainca;

namespace {

// Runs `steps` steps of a machine where a step on n threads takes cost(n, step) seconds;
// returns the steps that ran on all threads.
long run(ThreadChoice& c, long steps, const std::function<double(int, long)>& cost) {
    long on_all = 0;
    for (long s = 0; s < steps; ++s) {
        const int n = c.threads();
        on_all += n > 1;
        c.took(cost(n, s));
    }
    return on_all;
}

}  // namespace

TEST_CASE("the thread choice settles on the faster candidate and seldom tries the other", "[parallel]") {
    // A window is 0.05 s: 50 steps of 1 ms.
    SECTION("cores free: all threads, 0.6 of one thread's time") {
        ThreadChoice c(2);
        const long all = run(c, 100000, [](int n, long) { return n > 1 ? 0.6e-3 : 1e-3; });
        REQUIRE(c.threads() == 2);
        // A trial is a quarter window (at most 13 steps of 1 ms) after 1, 2, 4, 8, 16,
        // then every 32 windows on all threads: at most 5 + windows / 32 trials.
        REQUIRE(100000 - all <= 13 * (5 + c.windows()[0] / 32));
        REQUIRE(c.windows()[1] >= 2);  // it did look again, more than once
    }
    SECTION("a core busy: one thread, all threads 2.7 times slower") {
        ThreadChoice c(2);
        const long all = run(c, 100000, [](int n, long) { return n > 1 ? 2.7e-3 : 1e-3; });
        REQUIRE(c.threads() == 1);
        // The trials cost: a quarter window (at most 5 steps of 2.7 ms) after 1, 2, 4, 8,
        // 16, then every 32 windows, plus the first window and the windows' rounding: at
        // most 7 + 2000 / 33 = 67 trials, 335 steps, 335 * 1.7e-3 s = 0.56 s extra in about 100 s: under 1 % (a trial as
        // long as a window, as before issue 22's second pass, cost up to 6 %).
        REQUIRE(all <= 5 * (7 + 100000 / 50 / 33));
        const double extra = static_cast<double>(all) * (2.7e-3 - 1e-3);
        const double total = static_cast<double>(100000 - all) * 1e-3 + static_cast<double>(all) * 2.7e-3;
        REQUIRE(extra / total < 0.01);
    }
    SECTION("within 3 %: the first choice stays") {
        ThreadChoice c(2);
        run(c, 20000, [](int n, long) { return n > 1 ? 1.0e-3 : 1.02e-3; });
        REQUIRE(c.threads() == 2);
    }
    SECTION("the load changes: the choice follows within a few windows") {
        for (const long change : {20000L, 20030L, 20070L, 31234L}) {  // anywhere in a window
            ThreadChoice c(2);
            // Free, then a core is taken: a step on all threads slows from 0.6 ms to 3 ms.
            auto cost = [change](int n, long s) { return n > 1 ? (s < change ? 0.6e-3 : 3e-3) : 1e-3; };
            run(c, change, cost);
            REQUIRE(c.threads() == 2);
            long switched = -1, all = 0;
            for (long s = change; s < change + 20000; ++s) {
                if (c.threads() == 1 && switched < 0) switched = s - change;
                all += c.threads() > 1;
                c.took(cost(c.threads(), s));
            }
            // At worst the window of the change ends at 0.05 s having mixed 0.6 ms and 3 ms
            // steps (at most 17 of them, not yet a quarter slower), then one window of 3 ms
            // steps (17) is a quarter slower than the chosen cost: it looks again at once.
            REQUIRE(switched >= 0);
            REQUIRE(switched <= 17 + 17);
            // Then trials of a quarter window (5 steps of 3 ms) after 1, 2, 4, 8, 16, then
            // every 32 windows of 50 steps: at most 6 + 20000 / 50 / 33 of them, and the
            // two windows of the change.
            REQUIRE(all <= 5 * (6 + 20000 / 50 / 33) + 2 * 17);
        }
    }
    SECTION("one thread only: nothing to choose") {
        ThreadChoice c(1);
        REQUIRE_FALSE(c.choosing());
        run(c, 1000, [](int, long) { return 1e-3; });
        REQUIRE(c.threads() == 1);
    }
}

TEST_CASE("a simulation that chooses its threads gives the bits of one that does not", "[parallel]") {
    // 2^16 cells and more, so the threads are used.
    const Scene sc = parse_scene_text(R"(
[lattice]
nz = 64
nx = 1100
seed = 9
[time]
dt = 0.002
end = 0.1
[initial]
kind = "powerlaw"
alpha = -2
[comminution]
beta = 0.3
[segregation]
k_s = 1.0
[mixing]
D = 0.01
)", "test");
    Simulation chosen(sc, std::nullopt, 0), fixed(sc, std::nullopt, 1);
    REQUIRE(fixed.threads_auto() == false);
    REQUIRE(chosen.threads_auto() == (default_threads() > 1));
    chosen.run();
    fixed.run();
    REQUIRE(chosen.steps() == fixed.steps());
    REQUIRE((chosen.lattice().array() == fixed.lattice().array()).all());
    REQUIRE(chosen.counters() == fixed.counters());
}
