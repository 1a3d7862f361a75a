/* The page's entry points around the firmware's own C (solver/pbf.c, led/led.c, app/frame.c,
 * used unchanged): the frame loop of app/main.c with the phone's accelerometer in place of
 * the MPU-6050, and the pointers the page reads the LED frame and the particles from. Built
 * to WebAssembly for the page and with the host cc for the byte-for-byte check
 * (taichi_pbf/web/build.py). Static memory only, like the firmware.
 *
 * Axes: the page hands accelerations in g along the patch's own x (right) and y (up), as the
 * phone reports them with its screen as the patch. They are placed on the IMU axes that
 * fluid_config.h maps to sim x and y (PBF_IMU_*_AXIS, with their signs), so the firmware's
 * pbf_gravity_from_accel and its low-pass (fw_gravity_reading) turn them into gravity exactly
 * as the board does with its MPU-6050. */
#include <stdint.h>

#include "board.h"
#include "frame.h"
#include "led.h"
#include "pbf.h"

static const pbf_vec2 scene[PBF_N] = PBF_SCENE_XY;
static uint8_t wire[LED_COUNT * 3];
static pbf_vec2 start_xy[PBF_N]; /* web_init_at's positions, written by the caller */
static fw_gravity gravity;
static uint32_t frame, steps;
static float accel[3];
static int have_accel;
static double current_ma;

static void restart(const pbf_vec2 *xy)
{
    fw_gravity_init(&gravity);
    pbf_init(xy, 0);
    led_reset();
    frame = 0;
    steps = 0;
    have_accel = 0;
    current_ma = 0.0;
}

/* The config's scene at rest, gravity the config's down until a reading (as on the board). */
void web_init(void)
{
    restart(scene);
}

/* Start from the PBF_N positions at web_start_xy() instead (the golden comparison). */
void web_init_at(void)
{
    restart(start_xy);
}

/* The accelerometer of this moment, in g along the patch's x and y. */
void web_set_accel(float ax_g, float ay_g)
{
    accel[0] = accel[1] = accel[2] = 0.0f;
    accel[PBF_IMU_X_AXIS] = (float)PBF_IMU_X_SIGN * ax_g;
    accel[PBF_IMU_Y_AXIS] = (float)PBF_IMU_Y_SIGN * ay_g;
    have_accel = 1;
}

/* One frame of app/main.c: the reading through the low-pass, the steps `taichi-pbf run`
 * takes before this frame, the LED frame. Returns the frame's index. */
uint32_t web_frame(void)
{
    if (have_accel)
        fw_gravity_reading(&gravity, frame, 1, accel[0], accel[1], accel[2]);
    for (uint32_t target = fw_frame_steps(frame); steps < target; steps++)
        pbf_step(gravity.gx, gravity.gy);
    current_ma = led_frame(pbf_positions(), wire);
    return frame++;
}

/* The golden comparison drives the solver step by step under given gravity (sim units/s^2)
 * and takes the LED frame of the current positions. */
void web_step(float gx, float gy)
{
    pbf_step(gx, gy);
    steps++;
}

void web_led_now(void)
{
    current_ma = led_frame(pbf_positions(), wire);
}

const uint8_t *web_wire(void) { return wire; }
const pbf_vec2 *web_positions(void) { return pbf_positions(); }
pbf_vec2 *web_start_xy(void) { return start_xy; }
uint32_t web_n(void) { return PBF_N; }
uint32_t web_led_count(void) { return LED_COUNT; }
uint32_t web_steps(void) { return steps; }
double web_current_ma(void) { return current_ma; }
float web_gravity_x(void) { return gravity.gx; }
float web_gravity_y(void) { return gravity.gy; }
