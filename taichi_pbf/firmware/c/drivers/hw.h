/* Register access for the drivers. On the board a register is a volatile word at its address;
 * a host build with -DFW_FAKE_REGS routes every access through fake_read/fake_write
 * (test/fake_regs.c), which model the peripherals the tests need, so the drivers' register
 * sequences run unchanged on the PC. */
#ifndef FW_HW_H
#define FW_HW_H

#include <stdint.h>

#ifdef FW_FAKE_REGS
uint32_t fake_read(uint32_t addr);
void fake_write(uint32_t addr, uint32_t value);
#define REG_RD(addr) fake_read(addr)
#define REG_WR(addr, v) fake_write((addr), (uint32_t)(v))
#else
#define REG_RD(addr) (*(volatile uint32_t *)(uintptr_t)(addr))
#define REG_WR(addr, v) (*(volatile uint32_t *)(uintptr_t)(addr) = (uint32_t)(v))
#endif
#define REG_SET(addr, bits) REG_WR((addr), REG_RD(addr) | (uint32_t)(bits))
#define REG_CLR(addr, bits) REG_WR((addr), REG_RD(addr) & ~(uint32_t)(bits))

/* A wait on a hardware flag: at most `spins` reads (the callers size it from the clock). */
static inline int hw_wait_set(uint32_t addr, uint32_t mask, uint32_t spins)
{
    while (spins--) {
        if (REG_RD(addr) & mask)
            return 1;
    }
    return 0;
}

static inline int hw_wait_clear(uint32_t addr, uint32_t mask, uint32_t spins)
{
    while (spins--) {
        if (!(REG_RD(addr) & mask))
            return 1;
    }
    return 0;
}

#endif
