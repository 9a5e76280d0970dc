/*
 * hypersnn_runtime.h -- hand-written C shared by every model hypersnn-codegen exports.
 *
 * Header-only, C99 (and C++), no malloc, no stdio, no mutable globals, no libm.
 * Every function is `static inline`, so any number of translation units and models can
 * include it in one program.
 */
#ifndef HYPERSNN_RUNTIME_H
#define HYPERSNN_RUNTIME_H

#include <stdint.h>

#define HYPERSNN_RUNTIME_VERSION 5

/*
 * Constant tables stay in flash. On AVR, where flash and RAM are separate address spaces,
 * a `static const` table would be copied to RAM at start-up: the generated tables carry
 * HSNN_FLASH (PROGMEM) and are read through HSNN_RD_* (pgm_read_*). Everywhere else both
 * are no-ops, so the code is what it would be without them.
 */
#if defined(__AVR__)
#include <avr/pgmspace.h>
#define HSNN_FLASH PROGMEM
#define HSNN_RD_I8(x) ((int8_t)pgm_read_byte(&(x)))
#define HSNN_RD_U8(x) ((uint8_t)pgm_read_byte(&(x)))
#define HSNN_RD_I16(x) ((int16_t)pgm_read_word(&(x)))
#define HSNN_RD_U16(x) ((uint16_t)pgm_read_word(&(x)))
#define HSNN_RD_I32(x) ((int32_t)pgm_read_dword(&(x)))
#define HSNN_RD_U32(x) ((uint32_t)pgm_read_dword(&(x)))
#define HSNN_RD_I64(x) ((int64_t)(((uint64_t)pgm_read_dword((const uint32_t *)&(x) + 1) << 32) | \
                                  (uint64_t)pgm_read_dword((const uint32_t *)&(x))))
#define HSNN_RD_F32(x) pgm_read_float(&(x))
#else
#define HSNN_FLASH
#define HSNN_RD_I8(x) (x)
#define HSNN_RD_U8(x) (x)
#define HSNN_RD_I16(x) (x)
#define HSNN_RD_U16(x) (x)
#define HSNN_RD_I32(x) (x)
#define HSNN_RD_U32(x) (x)
#define HSNN_RD_I64(x) (x)
#define HSNN_RD_F32(x) (x)
#endif

/* The bits of a float: a 4-byte copy the compiler turns into a register move (the
 * builtin, so that it stays inline under -ffreestanding; memcpy elsewhere). */
#if defined(__GNUC__) || defined(__clang__)
#define HSNN_MEMCPY __builtin_memcpy
#else
#include <string.h>
#define HSNN_MEMCPY memcpy
#endif

/*
 * On Thumb-1 cores (ARMv6-M: Cortex-M0/M0+; ARMv8-M Baseline), the integer part below
 * stays out of line. There most instructions reach only r0-r7, and float multiplication
 * is a library call: inlined into the caller's loop, the part's constants are hoisted into
 * callee-saved registers that must survive the __aeabi_fmul call, and the loop's pointers
 * spill to the stack. On a Cortex-M0+ that took CartPole's float entry from 64 to 88 bytes
 * of stack for a few instructions saved. Elsewhere (Thumb-2, x86, AVR) inlining costs no
 * stack, and it is `static inline`. (GCC rejects `inline` with `noinline`, hence plain
 * `static`, marked unused.)
 */
#if defined(__ARM_ARCH_ISA_THUMB) && __ARM_ARCH_ISA_THUMB == 1 && \
    (defined(__GNUC__) || defined(__clang__))
#define HSNN_THUMB1_OUT_OF_LINE static __attribute__((noinline, unused))
#else
#define HSNN_THUMB1_OUT_OF_LINE static inline
#endif

/*
 * The layer functions of a model header (NAME_l0, ..., NAME_hdc / NAME_out): each has one
 * caller per entry family, so inlining it never duplicates code within a family, but
 * GCC's -Os size heuristics may keep it out of line anyway, paying a call and its saved
 * registers (avr-gcc: CartPole snn8-hdc 1,074 -> 1,128 B; arm-none-eabi-gcc too, once the
 * layer declares its working arrays itself). always_inline where the compiler has it.
 */
#if defined(__GNUC__) || defined(__clang__)
#define HSNN_INLINE static inline __attribute__((always_inline))
#else
#define HSNN_INLINE static inline
#endif

/*
 * The single float step of a HyperSNN model (Algorithm 1, step 1), bit-exact with the
 * Python reference `hypersnn_codegen.model.layers.quantize_input`:
 *   t = x * scale           one IEEE-754 single-precision multiplication
 *   t >= qmax     -> qmax   (also +inf)
 *   t <= -qmax    -> -qmax  (also -inf)
 *   t is NaN      -> 0
 *   otherwise     -> floor(t)
 * The multiplication is the only float operation. The rest (hsnn_quantize_bits) works on
 * the bits of t with integer instructions: no out-of-range float is ever converted to an
 * integer (undefined behaviour in C), a NaN test that -ffast-math cannot fold away, and no
 * soft-float comparisons or conversions on cores without an FPU. For |t| < qmax <= 2^31,
 * floor(t) is the significand shifted by the exponent, one less for a negative t with a
 * fraction. Requires single-precision float multiplication (FLT_EVAL_METHOD 0, as on
 * x86-64 SSE, ARM and AVR); qmax_f is (float)qmax.
 */
HSNN_THUMB1_OUT_OF_LINE int32_t hsnn_quantize_bits(uint32_t u, uint32_t limit, int32_t qmax)
{
    uint32_t a, mant;
    int32_t e, v;
    a = u & UINT32_C(0x7FFFFFFF); /* |t|: ordered like the magnitudes it encodes */
    if (a > UINT32_C(0x7F800000)) {
        return 0; /* NaN */
    }
    if (a >= limit) {
        return (u >> 31) ? -qmax : qmax; /* |t| >= qmax, infinities included */
    }
    e = (int32_t)(a >> 23) - 127; /* |t| = 1.mant * 2^e */
    if (e < 0) {                  /* |t| < 1, denormals and zeros included */
        return ((u >> 31) && a != 0u) ? -1 : 0;
    }
    mant = (a & UINT32_C(0x7FFFFF)) | UINT32_C(0x800000);
    if (e >= 23) { /* an integer already: 2^23 <= |t| < 2^31 */
        v = (int32_t)(mant << (e - 23));
        return (u >> 31) ? -v : v;
    }
    v = (int32_t)(mant >> (23 - e));
    if (u >> 31) {
        return ((mant & ((UINT32_C(1) << (23 - e)) - 1u)) != 0u) ? -v - 1 : -v;
    }
    return v;
}

static inline int32_t hsnn_quantize_input(float x, float scale, float qmax_f, int32_t qmax)
{
    float t = x * scale;
    uint32_t u, limit;
    HSNN_MEMCPY(&u, &t, sizeof u);
    HSNN_MEMCPY(&limit, &qmax_f, sizeof limit);
    return hsnn_quantize_bits(u, limit, qmax);
}

/* Population count without compiler builtins or lookup tables (portable to 8-bit AVR,
 * where `int` is 16 bits and __builtin_popcount would take 16-bit arguments). */
static inline uint32_t hsnn_popcount32(uint32_t v)
{
    v = v - ((v >> 1) & UINT32_C(0x55555555));
    v = (v & UINT32_C(0x33333333)) + ((v >> 2) & UINT32_C(0x33333333));
    v = (v + (v >> 4)) & UINT32_C(0x0F0F0F0F);
    v = v + (v >> 8);
    v = v + (v >> 16);
    return v & UINT32_C(0x3F);
}

/*
 * Packed 16-bit multiply-accumulate, for layers whose weights and inputs fit 16 bits and
 * whose accumulator is 32 bits. On cores with the DSP extension (__ARM_FEATURE_DSP:
 * Cortex-M4, M7, M33, M55) HSNN_DSP is 1 and hsnn_smlad is the SMLAD instruction through
 * ACLE: acc + lo(a) * lo(b) + hi(a) * hi(b), the halves signed, in one instruction; the
 * model headers then hold such layers' weights in 16-bit pairs. Elsewhere HSNN_DSP is 0
 * and they use their plain tables, unless HSNN_DSP_PORTABLE is defined: the same packed
 * code in portable C, so that a host test runs the DSP path against the reference.
 * Define HSNN_NO_DSP to use the plain code on a DSP core. Exact: every partial sum of a
 * layer is within its proven 32-bit bound, so SMLAD never wraps.
 */
#if defined(__ARM_FEATURE_DSP) && !defined(HSNN_NO_DSP)
#include <arm_acle.h>
#define HSNN_DSP 1
#define hsnn_smlad(a, b, acc) __smlad((a), (b), (acc))
#elif defined(HSNN_DSP_PORTABLE)
#define HSNN_DSP 1
static inline int32_t hsnn_smlad(uint32_t a, uint32_t b, int32_t acc)
{
    return acc + (int32_t)(int16_t)(a & 0xFFFFu) * (int32_t)(int16_t)(b & 0xFFFFu)
           + (int32_t)(int16_t)(a >> 16) * (int32_t)(int16_t)(b >> 16);
}
#else
#define HSNN_DSP 0
#endif

/*
 * Layers with 64-bit accumulators (snn32) can do their sums in 32-bit pieces: spike input
 * in 8-bit digit planes of the weights (the model header's _paired tables, two neurons per
 * 32-bit multiply-add), the embedding layer with each input in 16-bit halves (two 32-bit
 * multiply-adds per weight). Or in 64-bit multiply-adds of their plain weights. The pieces
 * win where that multiply is a library call: Thumb-1 cores (Cortex-M0/M0+), where
 * HSNN_SPLIT_WIDE is 1. Define it to 0 or 1 to choose (the tests run both forms on the host).
 */
#ifndef HSNN_SPLIT_WIDE
#if defined(__ARM_ARCH_ISA_THUMB) && __ARM_ARCH_ISA_THUMB == 1
#define HSNN_SPLIT_WIDE 1
#else
#define HSNN_SPLIT_WIDE 0
#endif
#endif

/* Two signed 16-bit values in one word, lo in the low half (the operand of hsnn_smlad). */
static inline uint32_t hsnn_pack16(int32_t lo, int32_t hi)
{
    return ((uint32_t)lo & 0xFFFFu) | ((uint32_t)hi << 16);
}

#endif /* HYPERSNN_RUNTIME_H */
