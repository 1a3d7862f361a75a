/* The LED stage of taichi-pbf in C: particles -> level per LED (density or occupancy onto the
 * grid) -> colour -> gamma table -> brightness -> current limit -> colour order -> the bytes
 * down the WS2812 data line, in wire order. Produces the same bytes as taichi-pbf's leds.npz
 * `wire` for the same positions: the float32 and float64 steps are those of the Python
 * stage, in the same order (see led.c). The tables come from fluid_config.h. */
#ifndef LED_H
#define LED_H

#include <stdint.h>

#include "pbf.h"

/* Forget hysteresis and smoothing state (the first frame after this starts afresh). */
void led_reset(void);

/* One frame from PBF_N positions: writes LED_COUNT * 3 wire bytes and returns the modelled
 * current in mA after the current limit. */
double led_frame(const pbf_vec2 *positions, uint8_t *wire);

#ifdef LED_DIAGNOSTICS
/* What the golden test needs to tell an honest rounding-edge flip from a bug (not in a
 * firmware build): of the last frame, per wire LED, the raw level (rho/rho0 in the density
 * modes, before hysteresis and smoothing), each channel before rounding and after it (before
 * gamma), and the grid cell of a position. */
extern double led_diag_raw[LED_COUNT];
extern double led_diag_value[LED_COUNT][3];
extern uint8_t led_diag_rounded[LED_COUNT][3];
int led_diag_cell(pbf_vec2 p);
#endif

#endif
