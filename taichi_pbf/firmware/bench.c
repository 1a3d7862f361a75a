/* Instructions per step for iterations 1..4 and per LED frame, from the scene in
 * fluid_config.h (run under QEMU; see clock.h). Prints "bench N ITER INSTRUCTIONS_PER_STEP"
 * and "bench N led INSTRUCTIONS_PER_FRAME". */
#include <stdio.h>

#include "clock.h"
#include "led.h"
#include "pbf.h"

extern int pbf_iterations;

static const pbf_vec2 scene[PBF_N] = PBF_SCENE_XY;
static uint8_t wire[LED_COUNT * 3];

#define WARM_STEPS 2
#define TIMED_STEPS 4

int main(void)
{
    fw_clock_start();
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
    return 0;
}
