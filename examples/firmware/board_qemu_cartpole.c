/*
 * board_qemu_cartpole.c -- a "board" for the emulator: the sensors read a simulated
 * CartPole (Gymnasium's CartPole-v1 equations: Euler steps of 20 ms, a 10 N push left or
 * right, failure beyond 2.4 m or 12 degrees), so the firmware runs the policy in closed
 * loop on the emulated core. Prints over semihosting (runtime/mcu/cortex_m/startup.c).
 * On hardware, read an encoder and an IMU instead and drive the motor.
 */
#include <stdint.h>

#include "board.h"

void hsnn_semihost_write0(const char *s);

#define STEPS 500

static float state[4]; /* x, x_dot, theta, theta_dot */
static int steps, pushes_right, failed;
static uint32_t rng = 12345u;

static float uniform(float lo, float hi) /* a small LCG: reproducible starts */
{
    rng = rng * 1664525u + 1013904223u;
    return lo + (hi - lo) * (float)(rng >> 8) / 16777216.0f;
}

void board_init(void)
{
    int i;
    for (i = 0; i < 4; ++i) {
        state[i] = uniform(-0.05f, 0.05f);
    }
}

int board_read_sensors(float *obs)
{
    int i;
    if (failed || steps >= STEPS) {
        return 0;
    }
    for (i = 0; i < 4; ++i) {
        obs[i] = state[i];
    }
    return 1;
}

/* sin and cos for |a| < 0.3 rad, where the pole stays (Taylor series; no libm) */
static float sin_small(float a) { float a2 = a * a; return a * (1.0f - a2 / 6.0f * (1.0f - a2 / 20.0f)); }
static float cos_small(float a) { float a2 = a * a; return 1.0f - a2 / 2.0f * (1.0f - a2 / 12.0f); }

void board_apply_action(int action)
{
    const float gravity = 9.8f, masspole = 0.1f, total_mass = 1.1f, length = 0.5f;
    const float polemass_length = masspole * length, tau = 0.02f;
    float force = action == 1 ? 10.0f : -10.0f;
    float c = cos_small(state[2]), s = sin_small(state[2]);
    float temp = (force + polemass_length * state[3] * state[3] * s) / total_mass;
    float thetaacc = (gravity * s - c * temp) /
                     (length * (4.0f / 3.0f - masspole * c * c / total_mass));
    float xacc = temp - polemass_length * thetaacc * c / total_mass;
    state[0] += tau * state[1];
    state[1] += tau * xacc;
    state[2] += tau * state[3];
    state[3] += tau * thetaacc;
    pushes_right += action == 1;
    ++steps;
    failed = state[0] < -2.4f || state[0] > 2.4f || state[2] < -0.2094395f || state[2] > 0.2094395f;
}

static char *put_uint(char *p, unsigned v)
{
    char digits[10];
    int n = 0;
    do {
        digits[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    while (n) {
        *p++ = digits[--n];
    }
    return p;
}

static char *put_str(char *p, const char *s)
{
    while (*s) {
        *p++ = *s++;
    }
    return p;
}

void board_finish(void)
{
    char line[96], *p = line;
    p = put_str(p, failed ? "cartpole: the pole fell at step " : "cartpole: the pole is up after step ");
    p = put_uint(p, (unsigned)steps);
    p = put_str(p, " of ");
    p = put_uint(p, STEPS);
    p = put_str(p, "; pushed right ");
    p = put_uint(p, (unsigned)pushes_right);
    p = put_str(p, " times\n");
    *p = 0;
    hsnn_semihost_write0(line);
}
