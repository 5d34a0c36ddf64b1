// Philox4x32-10 on eight counters at once with x86 SIMD, bit-identical to
// r123::Philox4x32 (the tests compare them word for word). Random123's C++ API
// is scalar, and compilers do not vectorise its 32 x 32 -> 64-bit multiplies, so
// the rounds are written with _mm*_mul_epu32 (even lanes) on the even and odd
// lanes. The widest the CPU has is used (checked at run time, so the default build
// stays portable): AVX-512 (sixteen lanes), AVX2 (eight, or sixteen as two interleaved
// sets), SSE2 (the x86-64 baseline).
// Elsewhere: scalar Random123. GRAINCA_SIMD=sse2|avx2|avx512 in the environment caps
// the choice, so the tests can show that every path gives the same bits.
#pragma once

#include <cstddef>
#include <cstdio>
#include <cstdint>
#include <cstdlib>
#include <cstring>

#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__))
#define GRAINCA_X86_SIMD 1
#include <immintrin.h>
#endif

namespace grainca {
namespace simd {

constexpr std::uint32_t M0 = 0xD2511F53u, M1 = 0xCD9E8D57u, W0 = 0x9E3779B9u, W1 = 0xBB67AE85u;

#ifdef GRAINCA_X86_SIMD
// hi and lo 32-bit halves of m * x in every 32-bit lane.
__attribute__((target("avx2"))) inline void mulhilo8(__m256i m, __m256i x, __m256i& hi, __m256i& lo) {
    const __m256i even = _mm256_mul_epu32(x, m);
    const __m256i odd = _mm256_mul_epu32(_mm256_srli_epi64(x, 32), m);
    lo = _mm256_blend_epi32(even, _mm256_slli_epi64(odd, 32), 0xAA);
    hi = _mm256_blend_epi32(_mm256_srli_epi64(even, 32), odd, 0xAA);
}

__attribute__((target("avx2"))) inline void philox8_avx2(std::uint64_t seed, std::uint32_t c0, std::uint32_t c1,
                                                         std::uint32_t c2, std::uint32_t c3, std::uint32_t (&out)[4][8]) {
    __m256i x0 = _mm256_add_epi32(_mm256_set1_epi32(static_cast<int>(c0)), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
    __m256i x1 = _mm256_set1_epi32(static_cast<int>(c1));
    __m256i x2 = _mm256_set1_epi32(static_cast<int>(c2));
    __m256i x3 = _mm256_set1_epi32(static_cast<int>(c3));
    const __m256i m0 = _mm256_set1_epi32(static_cast<int>(M0)), m1 = _mm256_set1_epi32(static_cast<int>(M1));
    std::uint32_t k0 = static_cast<std::uint32_t>(seed), k1 = static_cast<std::uint32_t>(seed >> 32);
    for (int r = 0; r < 10; ++r) {
        __m256i hi0, lo0, hi1, lo1;
        mulhilo8(m0, x0, hi0, lo0);
        mulhilo8(m1, x2, hi1, lo1);
        x0 = _mm256_xor_si256(_mm256_xor_si256(hi1, x1), _mm256_set1_epi32(static_cast<int>(k0)));
        x1 = lo1;
        x2 = _mm256_xor_si256(_mm256_xor_si256(hi0, x3), _mm256_set1_epi32(static_cast<int>(k1)));
        x3 = lo0;
        k0 += W0;
        k1 += W1;
    }
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(out[0]), x0);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(out[1]), x1);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(out[2]), x2);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(out[3]), x3);
}

// Sixteen lanes on AVX2: two sets of eight through the same rounds, interleaved. One
// set's rounds are a chain of dependent multiplies (latency-bound: 0.95 G words/s on one
// Zen 3 core); two independent chains keep the multipliers busy (1.32 G words/s, the
// same bits).
__attribute__((target("avx2"))) inline void philox16_avx2(std::uint64_t seed, std::uint32_t c0, std::uint32_t c1,
                                                          std::uint32_t c2, std::uint32_t c3, std::uint32_t* out,
                                                          std::size_t stride) {
    __m256i a0 = _mm256_add_epi32(_mm256_set1_epi32(static_cast<int>(c0)), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
    __m256i b0 = _mm256_add_epi32(a0, _mm256_set1_epi32(8));
    __m256i a1 = _mm256_set1_epi32(static_cast<int>(c1)), b1 = a1;
    __m256i a2 = _mm256_set1_epi32(static_cast<int>(c2)), b2 = a2;
    __m256i a3 = _mm256_set1_epi32(static_cast<int>(c3)), b3 = a3;
    const __m256i m0 = _mm256_set1_epi32(static_cast<int>(M0)), m1 = _mm256_set1_epi32(static_cast<int>(M1));
    std::uint32_t k0 = static_cast<std::uint32_t>(seed), k1 = static_cast<std::uint32_t>(seed >> 32);
    for (int r = 0; r < 10; ++r) {
        __m256i ahi0, alo0, ahi1, alo1, bhi0, blo0, bhi1, blo1;
        mulhilo8(m0, a0, ahi0, alo0);
        mulhilo8(m0, b0, bhi0, blo0);
        mulhilo8(m1, a2, ahi1, alo1);
        mulhilo8(m1, b2, bhi1, blo1);
        const __m256i key0 = _mm256_set1_epi32(static_cast<int>(k0)), key1 = _mm256_set1_epi32(static_cast<int>(k1));
        a0 = _mm256_xor_si256(_mm256_xor_si256(ahi1, a1), key0);
        b0 = _mm256_xor_si256(_mm256_xor_si256(bhi1, b1), key0);
        a1 = alo1;
        b1 = blo1;
        a2 = _mm256_xor_si256(_mm256_xor_si256(ahi0, a3), key1);
        b2 = _mm256_xor_si256(_mm256_xor_si256(bhi0, b3), key1);
        a3 = alo0;
        b3 = blo0;
        k0 += W0;
        k1 += W1;
    }
    // Word k of lane l goes to out[k * stride + l].
    const __m256i a[4] = {a0, a1, a2, a3}, b[4] = {b0, b1, b2, b3};
    for (int k = 0; k < 4; ++k) {
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(out + k * stride), a[k]);
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(out + k * stride + 8), b[k]);
    }
}

// Sixteen lanes: the same rounds as philox8_avx2, with mask blends for the halves.
// GCC 12's avx512fintrin.h seeds results with an uninitialised _mm512_undefined_*
// and then warns about it (a false positive inside the intrinsics).
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
__attribute__((target("avx512f"))) inline void mulhilo16(__m512i m, __m512i x, __m512i& hi, __m512i& lo) {
    const __m512i even = _mm512_mul_epu32(x, m);
    const __m512i odd = _mm512_mul_epu32(_mm512_srli_epi64(x, 32), m);
    lo = _mm512_mask_blend_epi32(0xAAAA, even, _mm512_slli_epi64(odd, 32));
    hi = _mm512_mask_blend_epi32(0xAAAA, _mm512_srli_epi64(even, 32), odd);
}

__attribute__((target("avx512f"))) inline void philox16_avx512(std::uint64_t seed, std::uint32_t c0, std::uint32_t c1,
                                                               std::uint32_t c2, std::uint32_t c3,
                                                               std::uint32_t* out, std::size_t stride) {
    __m512i x0 = _mm512_add_epi32(_mm512_set1_epi32(static_cast<int>(c0)),
                                  _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15));
    __m512i x1 = _mm512_set1_epi32(static_cast<int>(c1));
    __m512i x2 = _mm512_set1_epi32(static_cast<int>(c2));
    __m512i x3 = _mm512_set1_epi32(static_cast<int>(c3));
    const __m512i m0 = _mm512_set1_epi32(static_cast<int>(M0)), m1 = _mm512_set1_epi32(static_cast<int>(M1));
    std::uint32_t k0 = static_cast<std::uint32_t>(seed), k1 = static_cast<std::uint32_t>(seed >> 32);
    for (int r = 0; r < 10; ++r) {
        __m512i hi0, lo0, hi1, lo1;
        mulhilo16(m0, x0, hi0, lo0);
        mulhilo16(m1, x2, hi1, lo1);
        x0 = _mm512_xor_si512(_mm512_xor_si512(hi1, x1), _mm512_set1_epi32(static_cast<int>(k0)));
        x1 = lo1;
        x2 = _mm512_xor_si512(_mm512_xor_si512(hi0, x3), _mm512_set1_epi32(static_cast<int>(k1)));
        x3 = lo0;
        k0 += W0;
        k1 += W1;
    }
    // Word k of lane l goes to out[k * stride + l].
    _mm512_storeu_si512(out, x0);
    _mm512_storeu_si512(out + stride, x1);
    _mm512_storeu_si512(out + 2 * stride, x2);
    _mm512_storeu_si512(out + 3 * stride, x3);
}
#pragma GCC diagnostic pop

inline void mulhilo4(__m128i m, __m128i x, __m128i& hi, __m128i& lo) {
    const __m128i even = _mm_mul_epu32(x, m);
    const __m128i odd = _mm_mul_epu32(_mm_srli_epi64(x, 32), m);
    const __m128i low32 = _mm_set_epi32(0, -1, 0, -1);
    lo = _mm_or_si128(_mm_and_si128(even, low32), _mm_slli_epi64(odd, 32));
    hi = _mm_or_si128(_mm_srli_epi64(even, 32), _mm_andnot_si128(low32, odd));
}

inline void philox4_sse2(std::uint64_t seed, __m128i x0, std::uint32_t c1, std::uint32_t c2, std::uint32_t c3,
                         __m128i& o0, __m128i& o1, __m128i& o2, __m128i& o3) {
    __m128i x1 = _mm_set1_epi32(static_cast<int>(c1));
    __m128i x2 = _mm_set1_epi32(static_cast<int>(c2));
    __m128i x3 = _mm_set1_epi32(static_cast<int>(c3));
    const __m128i m0 = _mm_set1_epi32(static_cast<int>(M0)), m1 = _mm_set1_epi32(static_cast<int>(M1));
    std::uint32_t k0 = static_cast<std::uint32_t>(seed), k1 = static_cast<std::uint32_t>(seed >> 32);
    for (int r = 0; r < 10; ++r) {
        __m128i hi0, lo0, hi1, lo1;
        mulhilo4(m0, x0, hi0, lo0);
        mulhilo4(m1, x2, hi1, lo1);
        x0 = _mm_xor_si128(_mm_xor_si128(hi1, x1), _mm_set1_epi32(static_cast<int>(k0)));
        x1 = lo1;
        x2 = _mm_xor_si128(_mm_xor_si128(hi0, x3), _mm_set1_epi32(static_cast<int>(k1)));
        x3 = lo0;
        k0 += W0;
        k1 += W1;
    }
    o0 = x0, o1 = x1, o2 = x2, o3 = x3;
}

inline void philox8_sse2(std::uint64_t seed, std::uint32_t c0, std::uint32_t c1, std::uint32_t c2, std::uint32_t c3,
                         std::uint32_t (&out)[4][8]) {
    for (int half = 0; half < 2; ++half) {
        const std::uint32_t b = c0 + 4u * static_cast<std::uint32_t>(half);
        const __m128i x0 = _mm_add_epi32(_mm_set1_epi32(static_cast<int>(b)), _mm_setr_epi32(0, 1, 2, 3));
        __m128i o[4];
        philox4_sse2(seed, x0, c1, c2, c3, o[0], o[1], o[2], o[3]);
        for (int k = 0; k < 4; ++k) _mm_storeu_si128(reinterpret_cast<__m128i*>(out[k] + 4 * half), o[k]);
    }
}

enum class Width { sse2 = 0, avx2 = 1, avx512 = 2 };

// The widest path this CPU runs, capped by GRAINCA_SIMD (read once). An unknown
// value caps nothing, since a typo must not slow a run down, but it says so once on
// stderr (as libgomp does for a bad OMP_ variable): whoever set it meant to test a path.
// The bits are the same on every path, so this is never an error.
inline Width detect_width() {
    // __builtin_cpu_supports reads libgcc's CPU model, filled once at start-up.
    Width w = __builtin_cpu_supports("avx512f") ? Width::avx512
              : __builtin_cpu_supports("avx2") ? Width::avx2 : Width::sse2;
    const char* cap = std::getenv("GRAINCA_SIMD");
    if (cap && *cap) {
        Width c = w;
        if (!std::strcmp(cap, "sse2")) c = Width::sse2;
        else if (!std::strcmp(cap, "avx2")) c = Width::avx2;
        else if (std::strcmp(cap, "avx512") != 0)
            std::fprintf(stderr, "grainca: warning: GRAINCA_SIMD=%s is not one of sse2, avx2, avx512: ignored\n", cap);
        if (static_cast<int>(c) < static_cast<int>(w)) w = c;
    }
    return w;
}

inline Width width() {
    static const Width w = detect_width();
    return w;
}

inline bool have_avx2() { return width() >= Width::avx2; }
inline bool have_avx512() { return width() == Width::avx512; }

// Every path's name, by Width (grainca --version lists them all: each is compiled).
constexpr const char* width_names[] = {"sse2", "avx2", "avx512"};

inline const char* width_name() { return width_names[static_cast<int>(width())]; }
#endif

}  // namespace simd
}  // namespace grainca
