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

/* Bytes of SPI data a frame of LED_COUNT LEDs takes: the lead-in, the bits, the gap. */
#define WS_DATA_BYTES ((LED_COUNT * 24 * FW_WS_BITS + 7) / 8)
#define WS_FRAME_BYTES (FW_WS_LEAD_BYTES + WS_DATA_BYTES + FW_WS_RESET_BYTES)

/* The SPI bytes of `n` wire bytes (colour order and wire order already applied) into `out`
 * (WS_FRAME_BYTES for a frame); returns how many it wrote. */
int ws2812_encode(const uint8_t *wire, int n, uint8_t *out);

/* SPI1 and its DMA stream, the data pin; `spins` bounds the wait for a previous frame. */
void ws2812_init(uint32_t spins);

/* Encode a frame and start its DMA transfer. Waits (bounded) for the previous one to finish;
 * returns 0, or -1 if it had not (it is stopped, and this frame is sent). */
int ws2812_send(const uint8_t *wire);

/* Whether the last transfer has finished (the DMA stream disables itself at the end). */
int ws2812_idle(void);

#endif
