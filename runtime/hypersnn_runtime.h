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

#define HYPERSNN_RUNTIME_VERSION 1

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
