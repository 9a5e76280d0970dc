/*
 * startup.c -- minimal Cortex-M startup for the emulated test firmware (hypersnn-codegen mcu).
 *
 * Vector table, reset handler (copy .data, zero .bss, enable the FPU where there is one),
 * and a fault handler that reports over semihosting and ends the run, so a crash stops
 * QEMU instead of hanging it. No libc: the harness prints with semihosting directly.
 */
#include <stdint.h>

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);
void hsnn_semihost_exit(int code);
void hsnn_semihost_write0(const char *s);

void Reset_Handler(void);
void *memcpy(void *dst, const void *src, unsigned n);
void *memset(void *dst, int c, unsigned n);

/* The compiler may call these for struct copies and zeroed arrays; there is no libc. */
__attribute__((weak)) void *memcpy(void *dst, const void *src, unsigned n)
{
    unsigned char *d = dst;
    const unsigned char *s = src;
    while (n--) {
        *d++ = *s++;
    }
    return dst;
}

__attribute__((weak)) void *memset(void *dst, int c, unsigned n)
{
    unsigned char *d = dst;
    while (n--) {
        *d++ = (unsigned char)c;
    }
    return dst;
}
void Fault_Handler(void);

#define VEC(f) ((uintptr_t)(f))
__attribute__((section(".isr_vector"), used))
static const uintptr_t vectors[16] = {
    VEC(&_estack), VEC(Reset_Handler), VEC(Fault_Handler), VEC(Fault_Handler),
    VEC(Fault_Handler), VEC(Fault_Handler), VEC(Fault_Handler), 0, 0, 0, 0,
    VEC(Fault_Handler), VEC(Fault_Handler), 0, VEC(Fault_Handler), VEC(Fault_Handler),
};

void Reset_Handler(void)
{
    uint32_t *src = &_sidata, *dst;
    for (dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0;
    }
#if defined(__ARM_FP)
    /* CPACR: full access to CP10 and CP11 before any float instruction */
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
    __asm volatile("dsb\n\tisb" ::: "memory");
#endif
    hsnn_semihost_exit(main());
}

void Fault_Handler(void)
{
    hsnn_semihost_write0("FAULT\n");
    hsnn_semihost_exit(3);
}

static int semihost(int op, const void *arg)
{
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void hsnn_semihost_write0(const char *s)
{
    (void)semihost(0x04, s); /* SYS_WRITE0 */
}

void hsnn_semihost_exit(int code)
{
    /* SYS_EXIT with ADP_Stopped_ApplicationExit; QEMU exits with status 0. The harness
     * prints its own END line with the result, which the host checks. */
    (void)code;
    for (;;) {
        (void)semihost(0x18, (const void *)0x20026);
    }
}
