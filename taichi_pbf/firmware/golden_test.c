/* The golden test: run the C solver and LED stage from golden.h's start under its gravity and
 * check them against the Taichi run of the same config. Prints one line per check and ends
 * with "golden: PASS" or "golden: FAIL" (the exit status says the same on the host; under
 * QEMU's semihosting the line is what counts). On the target it also counts instructions per
 * step and per LED frame (clock.h). */
#include <stdio.h>
#include <string.h>

#include "clock.h"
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

int main(void)
{
    int failures = 0;
    fw_clock_start();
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
            double tol = s <= 5 ? GOLDEN_TOL_5 : GOLDEN_TOL_10;
            int ok = diff <= tol;
            printf("step %d: positions within %.3g of the Taichi run (allowed %.0e): %s\n", s,
                   diff, tol, ok ? "ok" : "FAIL");
            failures += !ok;
            check++;
        }
        if (frame < GOLDEN_FRAMES && GOLDEN_FRAME_STEP[frame] == s) {
            led_frame(pbf_positions(), wire);
            int d = bytes_differing(wire, GOLDEN_WIRE[frame], LED_COUNT * 3);
            if (diff <= GOLDEN_WIRE_TOL) {
                printf("leds frame %d (step %d) from the C positions: %s\n", frame, s,
                       d ? "FAIL" : "identical");
                failures += d != 0;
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
