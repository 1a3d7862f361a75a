#include "cycles.h"

void fw_cycles_start(void)
{
}

uint64_t fw_ticks(void)
{
    return 0;
}

double fw_ticks_per_instruction(void)
{
    return 0.0;
}
