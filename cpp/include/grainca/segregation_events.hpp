// Segregation by events (row means, sub-steps on; scene segregation.draws = "auto").
// A pair of rows (lo, hi) swaps in column j with probability p(c_j), c_j = r_j dt
// (segregation.hpp). Each c_j is at most the pair-row bound
//     c_B = k_lo max(s_max,lo / m_lo - 1, 0) + k_hi max(1 - s_min,hi / m_hi, 0)
// (every operation is monotone, rounding included), s_max,lo an upper bound of row lo's
// sizes and s_min,hi a lower bound of row hi's. Where p_B = p(c_B) < events_below, the
// candidate swaps are the events of a Bernoulli(p_B) process along the pair (geometric
// gaps, random.hpp: for_each_event, stream segregation_events), and a candidate swaps
// when u p_B < p(c_j), u from the event's own 53-bit uniform: exactly probability
// p(c_j) for each column, independently (thinning), at a cost that follows the number
// of candidates. A pair-row above the bound's threshold takes one word per pair as in
// the dense layout (streams segregation / segregation_substep).
// Row statistics: at the start of the rule each row's sum (row_sum), largest and
// smallest size are taken once; each swap then adds its difference to both rows' sums
// (in increasing j: a pair-row is one thread's, and a row is in one pair per half-step)
// and widens the bounds (the row gaining the larger size may raise its largest, the row
// gaining the smaller may lower its smallest), so no half-step re-reads the lattice.
// The row mean of a half-step is sum / N_x. Split across processes, a halo row changed
// by its owner is brought up to date by the same additions, found by comparing it with
// its copy from before the exchange (in increasing j), so every holder of a row has the
// same sums and bounds bit for bit.
#pragma once

#include "lattice.hpp"
#include "random.hpp"

#include <cstdint>
#include <vector>

namespace grainca {

// Below this pair-row bound p_B the candidates are drawn as events. Measured on a Zen 3
// (AVX2, one thread, wall time; docs/performance.md): at p_B near 0.05 the events take
// 0.75 of the dense layout's time, near 0.09 1.2 of it (a candidate costs about 160
// instructions and more cycles, a word-per-pair decision about 25 instructions at an
// IPC near 4), so the crossover is near 0.07.
constexpr double segregation_events_below = 1.0 / 16.0;

// Per local row: sum of sizes, an upper bound of the largest, a lower bound of the smallest.
struct RowStats {
    std::vector<double> sum, top, bottom;

    // One swap in column j of the pair (lo, lo + 1): x (lower row's) and y (upper's), x > y.
    static void swap_update(double x, double y, double& sum_lo, double& sum_hi, double& bottom_lo, double& top_hi) {
        const double d = y - x;
        sum_lo = sum_lo + d;
        sum_hi = sum_hi - d;
        bottom_lo = y < bottom_lo ? y : bottom_lo;
        top_hi = x > top_hi ? x : top_hi;
    }

    // Row i changed from `before` to `now` by swaps made elsewhere: the same additions,
    // in increasing j (a changed cell's old value left, its new one came).
    void absorb(Index i, const double* before, const double* now, Index nx) {
        double sm = sum[i], tp = top[i], bt = bottom[i];
        for (Index j = 0; j < nx; ++j)
            if (now[j] != before[j]) {
                sm = sm + (now[j] - before[j]);
                tp = now[j] > tp ? now[j] : tp;
                bt = now[j] < bt ? now[j] : bt;
            }
        sum[i] = sm, top[i] = tp, bottom[i] = bt;
    }
};

}  // namespace grainca
