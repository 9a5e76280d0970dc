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

#define HYPERSNN_RUNTIME_VERSION 2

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

/*
 * The single float step of a HyperSNN model (Algorithm 1, step 1), bit-exact with the
 * Python reference `hypersnn_codegen.layers.quantize_input`:
 *   t = x * scale           one IEEE-754 single-precision multiplication
 *   t >= qmax     -> qmax   (also +inf)
 *   t <= -qmax    -> -qmax  (also -inf)
 *   t is NaN      -> 0
 *   otherwise     -> floor(t)
 * The range checks come before the conversion, so no out-of-range float is ever
 * converted to an integer (undefined behaviour in C). floor is done without libm:
 * truncate, then step down for negative non-integers.
 * Requires float arithmetic in single precision (FLT_EVAL_METHOD 0, as on x86-64 SSE,
 * ARM and AVR) and no -ffast-math (which would fold the NaN test away).
 */
static inline int32_t hsnn_quantize_input(float x, float scale, float qmax_f, int32_t qmax)
{
    float t = x * scale;
    int32_t i;
    if (t >= qmax_f) {
        return qmax;
    }
    if (t <= -qmax_f) {
        return -qmax;
    }
    if (t != t) {
        return 0;
    }
    i = (int32_t)t;
    if ((float)i > t) {
        i -= 1;
    }
    return i;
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

#endif /* HYPERSNN_RUNTIME_H */
