/*
 * Minimal bare-metal startup for the QEMU mps2-an500 machine (Cortex-M7).
 *
 * Used by tests/pil.py to run generated controller code under emulation:
 * vector table, C runtime initialisation (FPU, .data, .bss, newlib
 * semihosting handles, constructors), then main() and a semihosting exit
 * that forwards main's return value as the QEMU process exit code.
 *
 * Any exception other than reset prints a one-line diagnostic on the
 * semihosting console and exits with status 128 + exception number
 * (HardFault -> 131, UsageFault -> 134, ...).
 */
#include <stdint.h>
#include <stdlib.h>
#include <unistd.h>

/* Semihosting operations and reason codes (Arm semihosting spec v2). */
#define SYS_WRITE0 0x04u
#define SYS_EXIT 0x18u
#define SYS_EXIT_EXTENDED 0x20u
#define ADP_STOPPED_APPLICATION_EXIT 0x20026u
#define ADP_STOPPED_RUNTIME_ERROR_UNKNOWN 0x20023u

/* System control block registers. */
#define SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)
#define SCB_CFSR (*(volatile uint32_t *)0xE000ED28u)
#define SCB_HFSR (*(volatile uint32_t *)0xE000ED2Cu)
#define CPACR_CP10_CP11_FULL (0xFu << 20)

#define VECTOR_COUNT 16

/* Symbols provided by mps2_an500.ld. */
extern uint32_t __stack_top;
extern uint32_t __data_load;
extern uint32_t __data_start;
extern uint32_t __data_end;
extern uint32_t __bss_start;
extern uint32_t __bss_end;

/* Provided by newlib (libc / librdimon). */
extern void __libc_init_array(void);
extern void initialise_monitor_handles(void);
extern int main(void);

void Reset_Handler(void);
void Default_Handler(void);
void _init(void);
void _fini(void);

typedef void (*handler_t)(void);

/* A vector slot holds either the initial stack pointer or a handler. */
union vector {
    void *stack;
    handler_t handler;
};

__attribute__((section(".vectors"), used))
static const union vector vector_table[VECTOR_COUNT] = {
    {.stack = &__stack_top},
    {.handler = Reset_Handler},
    {.handler = Default_Handler}, /* NMI */
    {.handler = Default_Handler}, /* HardFault */
    {.handler = Default_Handler}, /* MemManage */
    {.handler = Default_Handler}, /* BusFault */
    {.handler = Default_Handler}, /* UsageFault */
    {.handler = 0},
    {.handler = 0},
    {.handler = 0},
    {.handler = 0},
    {.handler = Default_Handler}, /* SVCall */
    {.handler = Default_Handler}, /* DebugMonitor */
    {.handler = 0},
    {.handler = Default_Handler}, /* PendSV */
    {.handler = Default_Handler}, /* SysTick */
};

/* Issue semihosting call `op` with parameter `arg`; returns r0. */
static uint32_t semihost(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

/* Enable CP10/CP11 (the FPU); must run before any floating-point insn. */
static void enable_fpu(void)
{
    SCB_CPACR |= CPACR_CP10_CP11_FULL;
    __asm__ volatile("dsb\n\tisb" ::: "memory");
}

/* Copy initialised data from its load address and zero .bss. */
static void init_ram(void)
{
    const volatile uint32_t *src = &__data_load;
    volatile uint32_t *dst = &__data_start;
    while (dst < &__data_end) {
        *dst++ = *src++;
    }
    for (dst = &__bss_start; dst < &__bss_end; ++dst) {
        *dst = 0;
    }
}

void Reset_Handler(void)
{
    enable_fpu();
    init_ram();
    initialise_monitor_handles();
    __libc_init_array();
    exit(main());
}

/* Called by __libc_init_array / exit(); no crti.o is linked. */
void _init(void) {}
void _fini(void) {}

/* Terminate QEMU with `status` as its exit code (overrides librdimon). */
void _exit(int status)
{
    const uint32_t block[2] = {ADP_STOPPED_APPLICATION_EXIT, (uint32_t)status};
    semihost(SYS_EXIT_EXTENDED, block);
    /* Only reached on semihosts without SYS_EXIT_EXTENDED. */
    semihost(SYS_EXIT, (const void *)(status == 0
                                          ? ADP_STOPPED_APPLICATION_EXIT
                                          : ADP_STOPPED_RUNTIME_ERROR_UNKNOWN));
    for (;;) {
    }
}

/* Write a NUL-terminated string to the semihosting console. */
static void write_console(const char *text)
{
    semihost(SYS_WRITE0, text);
}

/* Write `value` as 8 hex digits to the semihosting console. */
static void write_hex(uint32_t value)
{
    static const char digits[] = "0123456789abcdef";
    char text[9];
    int i;
    for (i = 7; i >= 0; --i) {
        text[i] = digits[value & 0xFu];
        value >>= 4;
    }
    text[8] = '\0';
    write_console(text);
}

void Default_Handler(void)
{
    uint32_t ipsr;
    __asm__ volatile("mrs %0, ipsr" : "=r"(ipsr));
    write_console("pil: fatal exception 0x");
    write_hex(ipsr);
    write_console(" CFSR=0x");
    write_hex(SCB_CFSR);
    write_console(" HFSR=0x");
    write_hex(SCB_HFSR);
    write_console("\n");
    _exit(128 + (int)(ipsr & 0x1FFu));
}
