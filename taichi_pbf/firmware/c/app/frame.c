#include "frame.h"

#include "board.h"
#include "pbf.h"

/* round half to even of t >= 0, t < 2^32 */
static uint32_t round_even(double t)
{
    uint32_t i = (uint32_t)t;
    double f = t - (double)i;
    if (f > 0.5 || (f == 0.5 && (i & 1u)))
        i++;
    return i;
}

uint32_t fw_frame_steps_for(uint32_t frame, double fps, double dt)
{
    return round_even((double)frame / fps / dt);
}

uint32_t fw_frame_steps(uint32_t frame)
{
    return fw_frame_steps_for(frame, FW_FPS_D, FW_DT_D);
}

void fw_gravity_init(fw_gravity *g)
{
    g->gx = FW_GRAVITY_DEFAULT_X;
    g->gy = FW_GRAVITY_DEFAULT_Y;
    g->have_reading = 0;
    g->imu_ready = 0;
    g->faults = 0;
    g->next_try = 0;
    g->backoff = 0;
}

int fw_gravity_due(const fw_gravity *g, uint32_t frame)
{
    return frame >= g->next_try;
}

void fw_gravity_reading(fw_gravity *g, uint32_t frame, int ok, float ax, float ay, float az)
{
    if (!ok) {
        fw_gravity_fault(g, frame);
        return;
    }
    pbf_vec2 x = pbf_gravity_from_accel(ax, ay, az);
    if (!g->have_reading) {
        g->gx = x.x;
        g->gy = x.y;
        g->have_reading = 1;
    } else {
        g->gx += FW_IMU_ALPHA * (x.x - g->gx);
        g->gy += FW_IMU_ALPHA * (x.y - g->gy);
    }
    g->backoff = 0;
    g->next_try = frame + 1u;
}

void fw_gravity_fault(fw_gravity *g, uint32_t frame)
{
    g->faults++;
    g->backoff = g->backoff ? g->backoff * 2u : 1u;
    if (g->backoff > FW_IMU_RETRY_MAX)
        g->backoff = FW_IMU_RETRY_MAX;
    g->next_try = frame + g->backoff;
}
