/* The golden test: run the C solver and LED stage from golden.h's start under its gravity and
 * check them against the Taichi run of the same config. Prints one line per check and ends
 * with "golden: PASS" or "golden: FAIL" (the exit status says the same on the host; under
 * QEMU's semihosting the line is what counts). On the target it also counts instructions per
 * step and per LED frame (cycles.h). */
#include <stdio.h>
#include <string.h>

#include "cycles.h"
#include "golden.h"
#include "led.h"
#include "pbf.h"

static double max_abs_diff(const pbf_vec2 *a, const pbf_vec2 *b)
{
    double m = 0.0;
    for (int i = 0; i < PBF_N; i++) {
        double dx = (double)a[i].x - (double)b[i].x, dy = (double)a[i].y - (double)b[i].y;
        dx = dx < 0 ? -dx : dx;
        dy = dy < 0 ? -dy : dy;
        if (dx > m)
            m = dx;
        if (dy > m)
            m = dy;
    }
    return m;
}

static int bytes_differing(const uint8_t *a, const uint8_t *b, int n)
{
    int d = 0;
    for (int k = 0; k < n; k++)
        d += a[k] != b[k];
    return d;
}

static uint8_t wire[LED_COUNT * 3];

/* The LED stage on the Taichi positions, per frame: the channels before gamma, and the raw
 * levels. */
static uint8_t ref_rounded[GOLDEN_FRAMES][LED_COUNT][3];
static double ref_raw[GOLDEN_FRAMES][LED_COUNT];
static uint8_t excused[LED_COUNT];

#if LED_MODE == LED_MODE_OCCUPANCY || LED_MODE == LED_MODE_COUNT
static int count_in(int cell, const pbf_vec2 *xy)
{
    int n = 0;
    for (int i = 0; i < PBF_N; i++)
        n += led_diag_cell(xy[i]) == cell;
    return n;
}
#endif

/* Positions that agree within GOLDEN_WIRE_TOL may still light a different byte where a level
 * sits on a discontinuity such a move can cross: a channel within GOLDEN_EDGE of a rounding
 * edge (density), a density within GOLDEN_EDGE_RATIO of a hysteresis threshold, a particle
 * changing cell (occupancy, count). Everything after the rounding is byte-exact (part 1), so
 * a frame passes when each LED whose rounded channels differ is explained so; with smoothing
 * or hysteresis an explained difference may persist. Returns the LEDs left unexplained. */
static int unexplained(int f, const pbf_vec2 *xy, const pbf_vec2 *ref_xy)
{
    int bad = 0, differing = 0;
    (void)xy;
    (void)ref_xy;
    for (int k = 0; k < LED_COUNT; k++) {
        int differs = memcmp(led_diag_rounded[k], ref_rounded[f][k], 3) != 0;
        differing += differs;
#if !(LED_SMOOTHING_ON || LED_MODE == LED_MODE_HYSTERESIS)
        excused[k] = 0;
#endif
#if LED_MODE == LED_MODE_DENSITY
        for (int c = 0; c < 3; c++) {
            double v = led_diag_value[k][c], frac = v - (double)(long)v;
            double edge = frac > 0.5 ? frac - 0.5 : 0.5 - frac;
            if (led_diag_rounded[k][c] != ref_rounded[f][k][c] && edge > GOLDEN_EDGE)
                bad++;
        }
        (void)ref_raw;
#else
#if LED_MODE == LED_MODE_HYSTERESIS
        double on = led_diag_raw[k] - LED_ON_LEVEL, off = led_diag_raw[k] - LED_OFF_LEVEL;
        if ((on < 0 ? -on : on) <= GOLDEN_EDGE_RATIO || (off < 0 ? -off : off) <= GOLDEN_EDGE_RATIO)
            excused[k] = 1;
#else
        if (count_in(LED_WIRE_CELL[k], xy) != count_in(LED_WIRE_CELL[k], ref_xy))
            excused[k] = 1;
#endif
        bad += differs && !excused[k];
#endif
    }
    return differing ? bad : 1; /* bytes differ but no channel does: a bug after rounding */
}

int main(void)
{
    int failures = 0;
    fw_cycles_start();
    double tpi = fw_ticks_per_instruction();

    /* 1. The LED stage alone, on the Taichi run's own positions: must be byte-exact. */
    led_reset();
    uint64_t led_ticks = 0;
    for (int f = 0; f < GOLDEN_FRAMES; f++) {
        const pbf_vec2 *xy = GOLDEN_FRAME_CHECK[f] < 0 ? GOLDEN_INIT_XY
                                                       : GOLDEN_XY[GOLDEN_FRAME_CHECK[f]];
        uint64_t t0 = fw_ticks();
        led_frame(xy, wire);
        led_ticks += fw_ticks() - t0;
        memcpy(ref_rounded[f], led_diag_rounded, sizeof ref_rounded[f]);
        memcpy(ref_raw[f], led_diag_raw, sizeof ref_raw[f]);
        int d = bytes_differing(wire, GOLDEN_WIRE[f], LED_COUNT * 3);
        printf("leds frame %d (step %d) from the Taichi positions: %s", f, GOLDEN_FRAME_STEP[f],
               d ? "FAIL" : "identical");
        if (d)
            printf(", %d of %d bytes differ", d, LED_COUNT * 3);
        printf("\n");
        failures += d != 0;
    }

    /* 2. The solver, and the LED stage on the solver's positions. */
    pbf_init(GOLDEN_INIT_XY, NULL);
    led_reset();
    uint64_t step_ticks = 0;
    int check = 0, frame = 0;
    for (int s = 0; s <= GOLDEN_STEPS; s++) {
        if (s > 0) {
            uint64_t t0 = fw_ticks();
            pbf_step(GOLDEN_GRAVITY[s - 1].x, GOLDEN_GRAVITY[s - 1].y);
            step_ticks += fw_ticks() - t0;
        }
        double diff = 0.0;
        if (check < GOLDEN_CHECKS && GOLDEN_CHECK_STEP[check] == s) {
            diff = max_abs_diff(pbf_positions(), GOLDEN_XY[check]);
            double tol = GOLDEN_CHECK_TOL[check];
            int ok = diff <= tol;
            printf("step %d: positions within %.3g of the Taichi run (allowed %.0e): %s\n", s,
                   diff, tol, ok ? "ok" : "FAIL");
            failures += !ok;
            check++;
        }
        if (frame < GOLDEN_FRAMES && GOLDEN_FRAME_STEP[frame] == s) {
            led_frame(pbf_positions(), wire);
            int d = bytes_differing(wire, GOLDEN_WIRE[frame], LED_COUNT * 3);
            if (diff <= GOLDEN_WIRE_TOL && d == 0) {
                printf("leds frame %d (step %d) from the C positions: identical\n", frame, s);
            } else if (diff <= GOLDEN_WIRE_TOL) {
                const pbf_vec2 *ref = GOLDEN_FRAME_CHECK[frame] < 0
                                          ? GOLDEN_INIT_XY
                                          : GOLDEN_XY[GOLDEN_FRAME_CHECK[frame]];
                int bad = unexplained(frame, pbf_positions(), ref);
                printf("leds frame %d (step %d) from the C positions: %d bytes differ, %s\n",
                       frame, s, d,
                       bad ? "FAIL: not explained by a rounding edge, threshold or cell line "
                             "within reach of the position difference"
                           : "each on a rounding edge, threshold or cell line within reach of "
                             "the position difference");
                failures += bad != 0;
            } else {
                printf("leds frame %d (step %d) from the C positions: %d bytes differ (not "
                       "compared: positions differ by %.3g > %.0e)\n",
                       frame, s, d, diff, GOLDEN_WIRE_TOL);
            }
            frame++;
        }
    }
    if (tpi > 0.0) {
        double per_step = (double)step_ticks / tpi / GOLDEN_STEPS;
        double per_led = (double)led_ticks / tpi / GOLDEN_FRAMES;
        printf("instructions: %.0f per step, %.0f per LED frame, %.0f per frame "
               "(%.4g steps a frame) [%.4f SysTick ticks an instruction]\n",
               per_step, per_led, per_step * GOLDEN_STEPS_PER_FRAME + per_led,
               GOLDEN_STEPS_PER_FRAME, tpi);
    }
    printf("golden: %s\n", failures ? "FAIL" : "PASS");
    return failures ? 1 : 0;
}
