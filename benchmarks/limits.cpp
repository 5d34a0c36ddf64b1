// The limits a grainca kernel is measured against, on this machine, now.
//
//   bandwidth  STREAM-like kernels over three arrays much larger than the caches:
//              copy   c[k] = a[k]            16 bytes per element (read a, write c)
//              scale  a[k] = q a[k]          16 bytes per element (in place, as a swap pass)
//              triad  a[k] = b[k] + q c[k]   24 bytes per element
//              (write-allocate traffic is not counted, as in STREAM).
//   rng        Philox4x32-10 uniforms per second, all four words of every call used:
//              r123      Random123's r123::Philox4x32 called directly
//              grainca   grainca::philox (the engine's keyed wrapper)
//              batch     grainca::philox_batch, when the engine provides one with the
//                        signature below (found at compile time; absent otherwise)
//              lanes     for reference: the same Philox4x32-10 over 16 counters at a time in
//                        plain loops a compiler can vectorise (checked bit for bit against
//                        r123 first): what a SIMD generator can reach here. Not a bound.
// each on 1 thread and on every thread count asked for. Every figure is the median of
// `reps` repetitions, with the minimum and maximum. Output: one JSON object on stdout.
//
// Build: cmake -DGRAINCA_BENCHMARKS=ON (target grainca_limits), or what
// benchmarks/run.py does: g++ -O3 -fopenmp -std=c++17 -Icpp/include benchmarks/limits.cpp
//
// Usage: grainca_limits [--mb MB] [--reps R] [--rng-calls N] [--threads 1,2] [--no-rng]
#include <grainca/random.hpp>

#include <Random123/philox.h>

#ifdef _OPENMP
#include <omp.h>
#endif

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>
#include <type_traits>
#include <vector>

namespace bench {

// grainca::philox_batch, if it exists, is found by argument-dependent lookup (its
// Stream argument lives in namespace grainca); otherwise this fallback is chosen and
// its return type says so. The signature looked for:
//   void philox_batch(std::uint64_t seed, std::uint64_t step, grainca::Stream stream,
//                     std::uint32_t half, std::uint64_t i, std::uint64_t jblock0,
//                     std::size_t nblocks, std::uint32_t* out);   // 4 * nblocks words
struct NoBatch {};
template <class... A>
NoBatch philox_batch(A...);

template <class S>
auto call_batch(S stream, std::uint64_t i, std::uint64_t jblock0, std::size_t nblocks, std::uint32_t* out) {
    return philox_batch(std::uint64_t{1}, std::uint64_t{7}, stream, std::uint32_t{0}, i, jblock0, nblocks, out);
}

#ifdef GRAINCA_BENCH_NO_BATCH
constexpr bool have_batch = false;
#else
constexpr bool have_batch =
    !std::is_same_v<decltype(call_batch(grainca::Stream::mixing, 0, 0, 1, static_cast<std::uint32_t*>(nullptr))), NoBatch>;
#endif

double now() {
    using C = std::chrono::steady_clock;
    return std::chrono::duration<double>(C::now().time_since_epoch()).count();
}

struct Stats {
    double median, min, max;
};

Stats stats(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    const std::size_t n = v.size();
    const double med = n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
    return {med, v.front(), v.back()};
}

// Rates (per second) of `reps` runs of f, each doing `work` units.
template <class F>
Stats rates(int reps, double work, F&& f) {
    f();  // warm-up: page faults, thread start
    std::vector<double> r;
    for (int k = 0; k < reps; ++k) {
        const double t0 = now();
        f();
        r.push_back(work / (now() - t0));
    }
    return stats(r);
}

double u01(std::uint32_t x) { return (static_cast<double>(x) + 0.5) * 0x1p-32; }

// Philox4x32-10 on L counters at once, structure of arrays: x[w][l] is word w of lane l.
constexpr int L = 16;
inline void philox_lanes(std::uint32_t (&x)[4][L], std::uint32_t key0, std::uint32_t key1) {
    for (int l = 0; l < L; ++l) {  // lanes outermost: the rounds unroll, the lanes vectorise
        std::uint32_t a = x[0][l], b = x[1][l], c = x[2][l], d = x[3][l], k0 = key0, k1 = key1;
        for (int r = 0; r < 10; ++r) {
            const std::uint64_t p0 = std::uint64_t{0xD2511F53u} * a;
            const std::uint64_t p1 = std::uint64_t{0xCD9E8D57u} * c;
            a = static_cast<std::uint32_t>(p1 >> 32) ^ b ^ k0;
            b = static_cast<std::uint32_t>(p1);
            c = static_cast<std::uint32_t>(p0 >> 32) ^ d ^ k1;
            d = static_cast<std::uint32_t>(p0);
            k0 += 0x9E3779B9u;
            k1 += 0xBB67AE85u;
        }
        x[0][l] = a;
        x[1][l] = b;
        x[2][l] = c;
        x[3][l] = d;
    }
}

inline void lanes_block(std::uint64_t k, std::uint32_t (&x)[4][L]) {
    for (int l = 0; l < L; ++l) {
        const std::uint64_t c = k * L + l;
        x[0][l] = static_cast<std::uint32_t>(c);
        x[1][l] = static_cast<std::uint32_t>(c >> 32);
        x[2][l] = 7;
        x[3][l] = 0;
    }
    philox_lanes(x, 1, 0);
}

// The lanes must give r123's bits, or their rate means nothing.
bool lanes_match_r123() {
    using G = r123::Philox4x32;
    for (std::uint64_t k : {std::uint64_t{0}, std::uint64_t{12345}, std::uint64_t{1} << 33}) {
        std::uint32_t x[4][L];
        lanes_block(k, x);
        for (int l = 0; l < L; ++l) {
            const std::uint64_t c = k * L + l;
            const G::ctr_type ctr = {{static_cast<std::uint32_t>(c), static_cast<std::uint32_t>(c >> 32), 7, 0}};
            const G::ctr_type w = G()(ctr, G::key_type{{1, 0}});
            for (int q = 0; q < 4; ++q)
                if (w[q] != x[q][l]) return false;
        }
    }
    return true;
}

std::string json_stats(const Stats& s) {
    char buf[160];
    std::snprintf(buf, sizeof buf, "{\"median\": %.6g, \"min\": %.6g, \"max\": %.6g}", s.median, s.min, s.max);
    return buf;
}

}  // namespace bench

int main(int argc, char** argv) {
    using namespace bench;
    double mb = 400;
    int reps = 5;
    std::uint64_t rng_calls = std::uint64_t{1} << 25;
    std::vector<int> threads;
    bool rng = true;
    for (int a = 1; a < argc; ++a) {
        const std::string arg = argv[a];
        if (arg == "--no-rng") {
            rng = false;
            continue;
        }
        const char* val = a + 1 < argc ? argv[a + 1] : nullptr;
        if (!val) {
            std::fprintf(stderr, "limits: %s needs a value\n", arg.c_str());
            return 2;
        }
        if (arg == "--mb") mb = std::atof(val);
        else if (arg == "--reps") reps = std::atoi(val);
        else if (arg == "--rng-calls") rng_calls = std::strtoull(val, nullptr, 10);
        else if (arg == "--threads") {
            for (const char* p = val; *p;) {
                threads.push_back(std::atoi(p));
                while (*p && *p != ',') ++p;
                if (*p == ',') ++p;
            }
        } else {
            std::fprintf(stderr, "limits: unknown argument %s\n", arg.c_str());
            return 2;
        }
        ++a;
    }
#ifdef _OPENMP
    const int max_threads = omp_get_max_threads();
    const bool openmp = true;
#else
    const int max_threads = 1;
    const bool openmp = false;
#endif
    if (threads.empty()) {
        threads.push_back(1);
        if (max_threads > 1) threads.push_back(max_threads);
    }
    if (mb <= 0 || reps < 1 || rng_calls < 1) {
        std::fprintf(stderr, "limits: --mb, --reps and --rng-calls must be positive\n");
        return 2;
    }

    const std::size_t n = static_cast<std::size_t>(mb * 1e6 / sizeof(double));
    std::unique_ptr<double[]> A(new double[n]), B(new double[n]), C(new double[n]);
    double *a = A.get(), *b = B.get(), *c = C.get();
    const double q = 1.0000001;  // scale stays finite over any number of passes
    // First touch in parallel, statically, so pages sit where the threads run.
#pragma omp parallel for schedule(static) num_threads(max_threads)
    for (std::size_t k = 0; k < n; ++k) {
        a[k] = 1.0;
        b[k] = 2.0;
        c[k] = 0.5;
    }

    // Small (cache-resident) arrays: enough passes per timing to move about 1.2 GB.
    const int passes = static_cast<int>(std::max<double>(1, 1.2e9 / (3.0 * static_cast<double>(n) * sizeof(double))));
    std::string out = "{\n  \"array_bytes\": " + std::to_string(n * sizeof(double)) +
                      ",\n  \"passes\": " + std::to_string(passes) + ",\n  \"reps\": " + std::to_string(reps) + ",\n  \"openmp\": " +
                      (openmp ? "true" : "false") +
                      ",\n  \"philox_batch\": " + (have_batch ? "true" : "false") + ",\n  \"bandwidth\": {";
    bool first = true;
    for (int t : threads) {
        const double bytes = static_cast<double>(n) * sizeof(double) * passes;
        const Stats copy = rates(reps, 2 * bytes, [&] {
            for (int r = 0; r < passes; ++r) {
#pragma omp parallel for schedule(static) num_threads(t)
                for (std::size_t k = 0; k < n; ++k) c[k] = a[k];
            }
        });
        const Stats scale = rates(reps, 2 * bytes, [&] {
            for (int r = 0; r < passes; ++r) {
#pragma omp parallel for schedule(static) num_threads(t)
                for (std::size_t k = 0; k < n; ++k) a[k] = q * a[k];
            }
        });
        const Stats triad = rates(reps, 3 * bytes, [&] {
            for (int r = 0; r < passes; ++r) {
#pragma omp parallel for schedule(static) num_threads(t)
                for (std::size_t k = 0; k < n; ++k) a[k] = b[k] + q * c[k];
            }
        });
        out += std::string(first ? "" : ",") + "\n    \"" + std::to_string(t) + "\": {\"copy\": " + json_stats(copy) +
               ", \"scale\": " + json_stats(scale) + ", \"triad\": " + json_stats(triad) + "}";
        first = false;
    }
    out += "\n  },\n  \"rng\": {";

    // Something every draw feeds, so no loop is optimised away.
    double sink = 0;
    first = true;
    const bool lanes_ok = lanes_match_r123();
    if (!lanes_ok) std::fprintf(stderr, "limits: the 16-lane Philox does not match r123; not measured\n");
    for (int t : threads) {
        if (!rng) break;
        const double uniforms = 4.0 * static_cast<double>(rng_calls);
        const Stats r123 = rates(reps, uniforms, [&] {
            double sum = 0;
#pragma omp parallel for schedule(static) reduction(+ : sum) num_threads(t)
            for (std::uint64_t k = 0; k < rng_calls; ++k) {
                using G = r123::Philox4x32;
                const G::ctr_type ctr = {{static_cast<std::uint32_t>(k), static_cast<std::uint32_t>(k >> 32), 7, 0}};
                const G::key_type key = {{1, 0}};
                const G::ctr_type w = G()(ctr, key);
                sum += (u01(w[0]) + u01(w[1])) + (u01(w[2]) + u01(w[3]));
            }
            sink += sum;
        });
        const Stats wrapped = rates(reps, uniforms, [&] {
            double sum = 0;
#pragma omp parallel for schedule(static) reduction(+ : sum) num_threads(t)
            for (std::uint64_t k = 0; k < rng_calls; ++k) {
                const grainca::Words w = grainca::philox(1, 7, grainca::Stream::mixing, 0, k >> 16, k & 0xFFFF);
                sum += (grainca::u01(w[0]) + grainca::u01(w[1])) + (grainca::u01(w[2]) + grainca::u01(w[3]));
            }
            sink += sum;
        });
        out += std::string(first ? "" : ",") + "\n    \"" + std::to_string(t) + "\": {\"r123\": " + json_stats(r123) +
               ", \"grainca\": " + json_stats(wrapped);
        if (lanes_ok) {
            const std::uint64_t blocks = std::max<std::uint64_t>(1, rng_calls / L);
            const Stats lanes = rates(reps, 4.0 * static_cast<double>(blocks * L), [&] {
                double sum = 0;
#pragma omp parallel num_threads(t) reduction(+ : sum)
                {
                    double part[L] = {};  // one sum per lane, so the adds vectorise too
#pragma omp for schedule(static)
                    for (std::uint64_t k = 0; k < blocks; ++k) {
                        std::uint32_t x[4][L];
                        lanes_block(k, x);
                        for (int q = 0; q < 4; ++q)
                            for (int l = 0; l < L; ++l) part[l] += u01(x[q][l]);
                    }
                    for (int l = 0; l < L; ++l) sum += part[l];
                }
                sink += sum;
            });
            out += ", \"lanes\": " + json_stats(lanes);
        }
        if constexpr (have_batch) {
            // Rows of 4096 blocks (16384 words), as a kernel would draw a stretch of a row.
            constexpr std::size_t nb = 4096;
            const std::uint64_t rows = std::max<std::uint64_t>(1, rng_calls / nb);
            const Stats batch = rates(reps, 4.0 * static_cast<double>(rows * nb), [&] {
                double sum = 0;
#pragma omp parallel num_threads(t) reduction(+ : sum)
                {
                    std::vector<std::uint32_t> w(4 * nb);
#pragma omp for schedule(static)
                    for (std::uint64_t i = 0; i < rows; ++i) {
                        call_batch(grainca::Stream::mixing, i, 0, nb, w.data());
                        for (std::size_t k = 0; k < 4 * nb; ++k) sum += grainca::u01(w[k]);
                    }
                }
                sink += sum;
            });
            out += ", \"batch\": " + json_stats(batch);
        }
        out += "}";
        first = false;
    }
    double check = 0;
    for (std::size_t k = 0; k < n; k += 4096) check += a[k] + c[k];
    char tail[96];
    std::snprintf(tail, sizeof tail, "\n  },\n  \"checksum\": %.6g\n}\n", check + sink * 1e-30);
    out += tail;
    std::fputs(out.c_str(), stdout);
    return 0;
}
