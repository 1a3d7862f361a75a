/* Clock start-up: the crystal (HSE) through the PLL to the board's speed (board.h), every wait
 * on a ready bit bounded; where one times out the core stays on (or goes back to) the 16 MHz
 * internal oscillator with undivided buses, and fw_clock says so instead of hanging. */
#ifndef FW_CLOCK_START_H
#define FW_CLOCK_START_H

#include <stdint.h>

enum { FW_CLOCK_PLL = 0, FW_CLOCK_HSI = 1 };
/* Which wait timed out (0: none). */
enum { FW_CLOCK_OK = 0, FW_CLOCK_NO_HSE = 1, FW_CLOCK_NO_PLL = 2, FW_CLOCK_NO_SWITCH = 3 };

typedef struct {
    uint32_t sysclk_hz, pclk1_hz, pclk2_hz;
    uint8_t source; /* FW_CLOCK_PLL or FW_CLOCK_HSI */
    uint8_t fault;  /* FW_CLOCK_OK or the wait that timed out */
} fw_clock_info;

extern fw_clock_info fw_clock;

/* Start the clocks; returns fw_clock.fault. */
int fw_clock_start(void);

#endif
