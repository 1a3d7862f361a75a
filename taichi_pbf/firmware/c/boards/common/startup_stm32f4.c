/* Start-up shared by the STM32F4 boards; each board's startup.c defines FW_IRQ_COUNT (the
 * chip's interrupt lines, the size of its vector table) and includes this. The reset handler copies .data, clears .bss,
 * enables the FPU (the code is built hard-float) and calls main; no newlib start-up, no heap.
 * A fault resets the chip (the test build ends the emulator instead). */
#include <stdint.h>

extern uint32_t __data_load__, __data_start__, __data_end__, __bss_start__, __bss_end__;
extern uint32_t __stack_top__;
extern int main(void);
void Reset_Handler(void);

#define SCB_CPACR_REG (*(volatile uint32_t *)0xE000ED88u)
#define SCB_AIRCR_REG (*(volatile uint32_t *)0xE000ED0Cu)

void Reset_Handler(void)
{
    uint32_t *src = &__data_load__;
    for (uint32_t *dst = &__data_start__; dst < &__data_end__;)
        *dst++ = *src++;
    for (uint32_t *dst = &__bss_start__; dst < &__bss_end__;)
        *dst++ = 0;
    SCB_CPACR_REG |= 0xFu << 20; /* CP10 and CP11: full access */
    __asm__ volatile("dsb\n\tisb");
    (void)main();
    for (;;) {
    }
}

static void Fault_Handler(void)
{
#ifdef FW_BOARD_TEST
    register int r0 __asm__("r0") = 0x18;
    register uint32_t r1 __asm__("r1") = 0x20023u; /* ADP_Stopped_RunTimeErrorUnknown */
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
#endif
    SCB_AIRCR_REG = 0x05FA0004u; /* SYSRESETREQ */
    for (;;) {
    }
}

void Default_Handler(void);
void Default_Handler(void)
{
    for (;;) {
    }
}

/* The main loop's SysTick handler; a program without one gets the default. */
void SysTick_Handler(void) __attribute__((weak, alias("Default_Handler")));

__attribute__((section(".isr_vector"), used)) static void (*const vectors[16 + FW_IRQ_COUNT])(
    void) = {
    (void (*)(void))&__stack_top__, /* initial stack pointer */
    Reset_Handler,   Fault_Handler, /* NMI */
    Fault_Handler,                  /* HardFault */
    Fault_Handler,                  /* MemManage */
    Fault_Handler,                  /* BusFault */
    Fault_Handler,                  /* UsageFault */
    0, 0, 0, 0,      Default_Handler, /* SVCall */
    Default_Handler,                /* DebugMonitor */
    0,               Default_Handler, /* PendSV */
    SysTick_Handler,
    /* The interrupt lines stay 0: the firmware enables none of them in the NVIC. */
};
