/* Counting what the code costs. Under QEMU (-icount shift=0: one instruction per nanosecond of
 * virtual time) SysTick ticks in proportion to executed instructions; fw_ticks() reads it, and
 * fw_ticks_per_instruction() measures that proportion on a loop of known length. On the host
 * both return 0: there is nothing meaningful to count. */
#ifndef FW_CYCLES_H
#define FW_CYCLES_H

#include <stdint.h>

void fw_cycles_start(void);
uint64_t fw_ticks(void);
double fw_ticks_per_instruction(void);

#endif
