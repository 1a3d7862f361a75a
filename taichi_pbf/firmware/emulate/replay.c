/* The host C build of the board's frames, replayed from what the emulated bus carried: for
 * each frame, whether the MPU-6050's set-up and its burst read succeeded on the bus and the
 * six bytes read (taichi_pbf/firmware/emulate writes them, one line a frame:
 * "frame setup_ok read_ok xh xl yh yl zh zl"). The gravity goes through the firmware's own
 * frame logic (app/frame.c) as the main loop drives it, the solver and the LED stage run as on
 * the board, and each frame's wire bytes and gravity are written to stdout:
 * LED_COUNT * 3 bytes, then two floats. Built with cc against the firmware folder. */
#include <stdint.h>
#include <stdio.h>

#include "board.h"
#include "fluid_config.h"
#include "frame.h"
#include "led.h"
#include "pbf.h"

static const pbf_vec2 scene[PBF_N] = PBF_SCENE_XY;

static float axis(int hi, int lo)
{
    int16_t v = (int16_t)(uint16_t)(((unsigned)hi << 8) | (unsigned)lo);
    return (float)v * (1.0f / 16384.0f); /* +-2 g: 16,384 LSB per g (MPU-6050 datasheet) */
}

int main(void)
{
    static uint8_t wire[LED_COUNT * 3];
    fw_gravity g;
    fw_gravity_init(&g);
    pbf_init(scene, (const pbf_vec2 *)0);
    led_reset();
    uint32_t steps = 0;
    unsigned f;
    int setup_ok, read_ok, b[6];
    while (scanf("%u %d %d %d %d %d %d %d %d", &f, &setup_ok, &read_ok, &b[0], &b[1], &b[2],
                 &b[3], &b[4], &b[5]) == 9) {
        if (fw_gravity_due(&g, f)) {
            int go = 1;
            if (!g.imu_ready) {
                if (!setup_ok) {
                    fw_gravity_fault(&g, f);
                    go = 0;
                } else {
                    g.imu_ready = 1;
                }
            }
            if (go) {
                if (!read_ok)
                    g.imu_ready = 0;
                fw_gravity_reading(&g, f, read_ok, axis(b[0], b[1]), axis(b[2], b[3]),
                                   axis(b[4], b[5]));
            }
        }
        for (uint32_t target = fw_frame_steps(f); steps != target; steps++)
            pbf_step(g.gx, g.gy);
        led_frame(pbf_positions(), wire);
        fwrite(wire, 1, sizeof wire, stdout);
        fwrite(&g.gx, sizeof g.gx, 1, stdout);
        fwrite(&g.gy, sizeof g.gy, 1, stdout);
    }
    return 0;
}
