/* Start-up for an STM32F405 (QEMU's netduinoplus2): vector table, reset handler, SysTick.
 * The reset handler copies .data from flash, enables the FPU (code is built hard-float), then
 * hands over to newlib's _mainCRTStartup (which clears .bss, sets up semihosting and calls
 * main; returning from main ends QEMU). */
#include <stdint.h>

#include "cycles.h"

extern uint32_t __data_load__, __data_start__, __data_end__, __stack_top__;
extern void _mainCRTStartup(void);

#define SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)
#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define SYST_MAX 0x00FFFFFFu

void Reset_Handler(void)
{
    uint32_t *src = &__data_load__;
    for (uint32_t *dst = &__data_start__; dst < &__data_end__;)
        *dst++ = *src++;
    SCB_CPACR |= 0xFu << 20; /* CP10 and CP11: full access */
    __asm volatile("dsb\n\tisb");
    _mainCRTStartup();
    for (;;) {
    }
}

static void Default_Handler(void)
{
    for (;;) {
    }
}

static volatile uint32_t systick_wraps;

static void SysTick_Handler(void)
{
    systick_wraps++;
}

__attribute__((section(".isr_vector"), used)) static void (*const vectors[16])(void) = {
    (void (*)(void))&__stack_top__, Reset_Handler, Default_Handler, Default_Handler,
    Default_Handler, Default_Handler, Default_Handler, 0, 0, 0, 0, Default_Handler,
    Default_Handler, 0, Default_Handler, SysTick_Handler,
};

void fw_cycles_start(void)
{
    SYST_RVR = SYST_MAX;
    SYST_CVR = 0;
    SYST_CSR = 7; /* processor clock, interrupt on wrap, enabled */
}

uint64_t fw_ticks(void)
{
    uint32_t wraps, value;
    do {
        wraps = systick_wraps;
        value = SYST_CVR;
    } while (wraps != systick_wraps);
    return (uint64_t)wraps * (SYST_MAX + 1u) + (SYST_MAX - value);
}

/* A loop of exactly 2 instructions per round (subs, bne); the difference of two lengths
 * cancels the fixed cost around it. */
static void spin(uint32_t rounds)
{
    __asm volatile("1: subs %0, %0, #1\n\tbne 1b" : "+r"(rounds) : : "cc");
}

double fw_ticks_per_instruction(void)
{
    uint64_t t0 = fw_ticks();
    spin(100000);
    uint64_t t1 = fw_ticks();
    spin(300000);
    uint64_t t2 = fw_ticks();
    return (double)((t2 - t1) - (t1 - t0)) / (2.0 * 200000.0);
}
