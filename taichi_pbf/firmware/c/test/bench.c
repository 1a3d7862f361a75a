/* Instructions per step for iterations 1..4 and per LED frame, from the scene in
 * fluid_config.h (run under QEMU; see cycles.h). Prints "bench N ITER INSTRUCTIONS_PER_STEP"
 * "bench N led INSTRUCTIONS_PER_FRAME" and "bench N wire INSTRUCTIONS_PER_SEND". */
#include <stdio.h>

#include "cycles.h"
#include "led.h"
#include "pbf.h"
#include "ws2812.h"

extern int pbf_iterations;

static const pbf_vec2 scene[PBF_N] = PBF_SCENE_XY;
static uint8_t wire[LED_COUNT * 3];

#define WARM_STEPS 2
#define TIMED_STEPS 4

int main(void)
{
    fw_cycles_start();
    double tpi = fw_ticks_per_instruction();
    for (int iters = 1; iters <= 4; iters++) {
        pbf_iterations = iters;
        pbf_init(scene, NULL);
        for (int s = 0; s < WARM_STEPS; s++)
            pbf_step(0.0f, -PBF_GRAVITY_SCALE);
        uint64_t t0 = fw_ticks();
        for (int s = 0; s < TIMED_STEPS; s++)
            pbf_step(0.0f, -PBF_GRAVITY_SCALE);
        uint64_t t1 = fw_ticks();
        printf("bench %d %d %.0f\n", PBF_N, iters, (double)(t1 - t0) / tpi / TIMED_STEPS);
    }
    led_reset();
    uint64_t t0 = fw_ticks();
    led_frame(pbf_positions(), wire);
    printf("bench %d led %.0f\n", PBF_N, (double)(fw_ticks() - t0) / tpi);
    /* The WS2812 hand-off of a frame (encoding and the DMA start; QEMU models no DMA, so the
     * transfer itself, which runs beside the next frame, is not in it). */
    ws2812_init(1000u);
    t0 = fw_ticks();
    (void)ws2812_send(wire);
    printf("bench %d wire %.0f\n", PBF_N, (double)(fw_ticks() - t0) / tpi);
    return 0;
}
