/* WS2812B data line from SPI1 MOSI, fed by DMA: every LED bit is FW_WS_BITS SPI bits, the first
 * FW_WS_HIGH0 (a 0) or FW_WS_HIGH1 (a 1) of them high, at the SPI clock board.h chose so that
 * the high times and the bit period sit inside the datasheet's tolerances (taichi-pbf checks
 * them when it writes board.h). The frame is followed by at least FW_WS_RESET_US of low line:
 * the reset/latch gap. */
#ifndef FW_WS2812_H
#define FW_WS2812_H

#include <stdint.h>

#include "board.h"
#include "fluid_config.h"

/* Bytes of SPI data a frame of LED_COUNT LEDs takes at the board's clock: the lead-in, the
 * bits, the gap; and at the HSI fallback's (ws2812_clock), and the larger of the two. */
#define WS_DATA_BYTES ((LED_COUNT * 24 * FW_WS_BITS + 7) / 8)
#define WS_FRAME_BYTES (FW_WS_LEAD_BYTES + WS_DATA_BYTES + FW_WS_RESET_BYTES)
#define WS_HSI_FRAME_BYTES \
    (FW_WS_LEAD_BYTES + (LED_COUNT * 24 * FW_WS_HSI_BITS + 7) / 8 + FW_WS_HSI_RESET_BYTES)
#define WS_FRAME_BYTES_MAX \
    (WS_FRAME_BYTES > WS_HSI_FRAME_BYTES ? WS_FRAME_BYTES : WS_HSI_FRAME_BYTES)

/* The SPI bytes of `n` wire bytes (colour order and wire order already applied) into `out`
 * (WS_FRAME_BYTES_MAX for a frame) in the chosen encoding; returns how many it wrote. */
int ws2812_encode(const uint8_t *wire, int n, uint8_t *out);

/* The SPI prescaler and encoding for the APB2 clock the start-up reached (board.h lists one
 * for the board's clock and one for the HSI fallback); before ws2812_init. Without a call, the
 * board's clock. Returns 0, or -1 for a clock neither encoding was made for (the board's is
 * kept). */
int ws2812_clock(uint32_t pclk2_hz);

/* SPI1 and its DMA stream, the data pin; `spins` bounds the wait for a previous frame. */
void ws2812_init(uint32_t spins);

/* Encode a frame and start its DMA transfer. Waits (bounded) for the previous one to finish;
 * returns 0, or -1 if it had not (it is stopped, and this frame is sent). */
int ws2812_send(const uint8_t *wire);

/* Whether the last transfer has finished (the DMA stream disables itself at the end). */
int ws2812_idle(void);

#endif
