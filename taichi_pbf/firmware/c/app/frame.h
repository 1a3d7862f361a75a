/* What the main loop decides each frame, kept free of hardware so the host tests run it:
 *
 * - the frame rule of `taichi-pbf run`: frame f shows the state after
 *   round(f / render.fps / sim.dt) steps (round half to even, in double precision, as Python's
 *   round does), so frame f runs fw_frame_steps(f) - fw_frame_steps(f - 1) steps;
 * - the gravity: the IMU reading of the frame through a causal first-order low-pass
 *   y += FW_IMU_ALPHA (x - y), FW_IMU_ALPHA = 1 - exp(-1 / (fps tau)) for gravity.imu_tau,
 *   starting at the first good reading; before that, the config's "down"
 *   (gravity.angle, gravity.magnitude). A failed read keeps the last gravity and is retried
 *   after 1, 2, 4, ... frames, at most FW_IMU_RETRY_MAX apart; the faults are counted. */
#ifndef FW_FRAME_H
#define FW_FRAME_H

#include <stdint.h>

uint32_t fw_frame_steps(uint32_t frame);
/* The same rule for any fps and dt (the host tests). */
uint32_t fw_frame_steps_for(uint32_t frame, double fps, double dt);

typedef struct {
    float gx, gy;        /* gravity of the frame's steps, sim units/s^2 */
    int have_reading;    /* a good reading has set the filter */
    int imu_ready;       /* the MPU-6050 answered its set-up */
    uint32_t faults;     /* failed set-ups and reads */
    uint32_t next_try;   /* the frame of the next attempt */
    uint32_t backoff;    /* frames between attempts after the last fault */
} fw_gravity;

void fw_gravity_init(fw_gravity *g);
/* Whether frame `frame` tries the IMU. */
int fw_gravity_due(const fw_gravity *g, uint32_t frame);
/* The outcome of frame `frame`'s attempt: ok with the reading in g (IMU axes), or a fault. */
void fw_gravity_reading(fw_gravity *g, uint32_t frame, int ok, float ax, float ay, float az);
void fw_gravity_fault(fw_gravity *g, uint32_t frame);

#endif
