/* Instructions per step for iterations 1..4 and per LED frame, from the scene in
 * fluid_config.h (run under QEMU; see cycles.h). Prints "bench N ITER INSTRUCTIONS_PER_STEP"
 * "bench N led INSTRUCTIONS_PER_FRAME" and "bench N wire INSTRUCTIONS_PER_SEND".
 *
 * -DFW_WORST_FRAMES=F (make bench EXTRA_CFLAGS=...): instead, the worst frame over five
 * scenarios of F frames each, the main loop's work frame by frame (the frame rule's steps, the
 * LED frame, the WS2812 hand-off) at the config's iterations:
 *   0 start   the config's own scene under its down;
 *   1 packed  every particle in one square block at 4 x rest density (spacing half the rest
 *             spacing sqrt(m / rho0)), centred on the floor, under its down;
 *   2 shake   at rest density on the floor, shaken sideways at 3 g (3 Hz) under 1 g down;
 *   3 tilt    at rest density on the floor, the down turned through 360 degrees in F frames;
 *   4 corner  at rest density in the lower-left corner, the down pointing into it.
 * One line a scenario: "worst NAME FRAMES frame F steps S solver I led L wire W total T
 * step_max M window3 W3 pairs_max P hash H" (instructions; total = solver + led + wire of the worst
 * frame F, which ran S steps; step_max: the costliest single step; window3: the costliest
 * three consecutive frames together, what a solver running ahead into snapshots must fit in
 * three frame periods; pairs_max: the most pairs within h a particle had at a frame, counted
 * outside the timed sections; hash: FNV-1a of the final positions' bits), then
 * "frames NAME T0 T1 ..." (every frame's instructions, for the schedule of a solver that runs
 * ahead: measure.py) and "steps NAME I:P ..." (every step's instructions and the pairs within
 * h of the positions it started from, for the cost per pair). */
#include <math.h>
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

#ifdef FW_WORST_FRAMES
#include "board.h"

static pbf_vec2 start[PBF_N];

/* N particles in a square-ish block of `cols` columns at `spacing`, its lower-left at (x0, y0),
 * each centred in its lattice cell and clamped into the box. */
static void lattice(float spacing, int cols, float x0, float y0)
{
    for (int i = 0; i < PBF_N; i++) {
        float x = x0 + ((float)(i % cols) + 0.5f) * spacing;
        float y = y0 + ((float)(i / cols) + 0.5f) * spacing;
        start[i].x = x < PBF_BOX_W ? x : PBF_BOX_W;
        start[i].y = y < PBF_BOX_H ? y : PBF_BOX_H;
    }
}

/* The scenario's start and the gravity of its frame f of `frames`. */
static void scenario_start(int s)
{
    const float rest = sqrtf(PBF_MASS / PBF_REST_DENSITY);
    int cols = (int)(PBF_BOX_W / rest);
    int square = (int)ceilf(sqrtf((float)PBF_N));
    switch (s) {
    case 0:
        for (int i = 0; i < PBF_N; i++)
            start[i] = scene[i];
        break;
    case 1: {
        float side = (float)square * rest * 0.5f;
        lattice(rest * 0.5f, square, (PBF_BOX_W - side) * 0.5f, 0.0f);
        break;
    }
    case 4:
        lattice(rest, square, 0.0f, 0.0f);
        break;
    default:
        lattice(rest, cols, 0.0f, 0.0f);
        break;
    }
}

static pbf_vec2 scenario_gravity(int s, int f, int frames)
{
    const float g = PBF_GRAVITY_SCALE, t = (float)f / (float)FW_FPS_D;
    const float two_pi = 6.28318531f;
    pbf_vec2 down = {FW_GRAVITY_DEFAULT_X, FW_GRAVITY_DEFAULT_Y};
    switch (s) {
    case 2:
        down.x = 3.0f * g * sinf(two_pi * 3.0f * t);
        down.y = -g;
        break;
    case 3: {
        float a = -0.25f * two_pi + two_pi * (float)f / (float)frames;
        down.x = g * cosf(a);
        down.y = g * sinf(a);
        break;
    }
    case 4:
        down.x = down.y = -g * 0.70710678f;
        break;
    default:
        break;
    }
    return down;
}

/* The most pairs within h of one particle (itself excluded), brute force; *all: the pairs
 * within h (each once). */
static int pairs_max(const pbf_vec2 *p, int *all)
{
    int most = 0, sum = 0;
    for (int i = 0; i < PBF_N; i++) {
        int n = 0;
        for (int j = 0; j < PBF_N; j++) {
            float dx = p[i].x - p[j].x, dy = p[i].y - p[j].y;
            n += j != i && dx * dx + dy * dy < PBF_H * PBF_H;
        }
        most = n > most ? n : most;
        sum += n;
    }
    *all = sum / 2;
    return most;
}

/* FNV-1a of the positions' bits: whether two builds computed the same fluid. */
static uint32_t positions_hash(const pbf_vec2 *p)
{
    const unsigned char *b = (const unsigned char *)p;
    uint32_t h = 2166136261u;
    for (unsigned k = 0; k < PBF_N * sizeof(pbf_vec2); k++)
        h = (h ^ b[k]) * 16777619u;
    return h;
}

static uint32_t frame_steps(int f)
{
    return (uint32_t)nearbyint((double)f / FW_FPS_D / FW_DT_D); /* half to even, as run.py */
}

static void worst_case(double tpi)
{
    static const char *const names[5] = {"start", "packed", "shake", "tilt", "corner"};
    static uint64_t total[FW_WORST_FRAMES];
    static uint32_t step_cost[2 * FW_WORST_FRAMES], step_pairs[2 * FW_WORST_FRAMES];
    const int frames = FW_WORST_FRAMES;
    ws2812_init(1000u);
    for (int s = 0; s < 5; s++) {
        uint64_t best_total = 0, step_max = 0, window = 0, solver = 0, led = 0, send = 0;
        int worst_f = 0, worst_steps = 0, pairs = 0;
        uint32_t done = 0;
        scenario_start(s);
        pbf_init(start, NULL);
        led_reset();
        for (int f = 0; f < frames; f++) {
            pbf_vec2 g = scenario_gravity(s, f, frames);
            uint64_t t0 = fw_ticks();
            int steps = 0;
            uint64_t untimed = 0; /* the pair counts between the steps */
            for (uint32_t target = frame_steps(f); done < target; done++, steps++) {
                uint64_t c0 = fw_ticks();
                int all = 0;
                (void)pairs_max(pbf_positions(), &all);
                uint64_t a = fw_ticks();
                pbf_step(g.x, g.y);
                uint64_t b = fw_ticks() - a;
                untimed += a - c0;
                step_max = b > step_max ? b : step_max;
                if (done < 2u * FW_WORST_FRAMES) {
                    step_cost[done] = (uint32_t)((double)b / tpi);
                    step_pairs[done] = (uint32_t)all;
                }
            }
            uint64_t t1 = fw_ticks() - untimed;
            (void)led_frame(pbf_positions(), wire);
            uint64_t t2 = fw_ticks();
            (void)ws2812_send(wire);
            uint64_t t3 = fw_ticks() - untimed;
            t2 -= untimed;
            total[f] = t3 - t0;
            if (total[f] > best_total) {
                best_total = total[f];
                worst_f = f;
                worst_steps = steps;
                solver = t1 - t0;
                led = t2 - t1;
                send = t3 - t2;
            }
            if (f >= 2 && total[f] + total[f - 1] + total[f - 2] > window)
                window = total[f] + total[f - 1] + total[f - 2];
            int all = 0, pm = pairs_max(pbf_positions(), &all);
            pairs = pm > pairs ? pm : pairs;
        }
        printf("worst %s %d frame %d steps %d solver %.0f led %.0f wire %.0f total %.0f "
               "step_max %.0f window3 %.0f pairs_max %d hash %08lx\n",
               names[s], frames, worst_f, worst_steps, (double)solver / tpi, (double)led / tpi,
               (double)send / tpi, (double)best_total / tpi, (double)step_max / tpi,
               (double)window / tpi, pairs, (unsigned long)positions_hash(pbf_positions()));
        printf("frames %s", names[s]);
        for (int f = 0; f < frames; f++)
            printf(" %.0f", (double)total[f] / tpi);
        printf("\nsteps %s", names[s]);
        for (uint32_t k = 0; k < done && k < 2u * FW_WORST_FRAMES; k++)
            printf(" %lu:%lu", (unsigned long)step_cost[k], (unsigned long)step_pairs[k]);
        printf("\n");
    }
}
#endif

int main(void)
{
    fw_cycles_start();
    double tpi = fw_ticks_per_instruction();
#ifdef FW_WORST_FRAMES
    worst_case(tpi);
    return 0;
#endif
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
