/* The smallest complete program on the patch: the README's example, built by the tests for
 * the board (`make example`). app/main.c is the firmware proper: the same loop with the
 * overrun counters, the retry schedule of the IMU and the board test's mirror. */
#include "board.h"
#include "clock.h"
#include "frame.h"
#include "i2c.h"
#include "led.h"
#include "mpu6050.h"
#include "pbf.h"
#include "ws2812.h"

static const pbf_vec2 scene[PBF_N] = PBF_SCENE_XY;
static uint8_t wire[LED_COUNT * 3];

int main(void)
{
    fw_clock_start(); /* crystal -> PLL, or 16 MHz HSI if it times out */
    i2c_init(fw_clock.pclk1_hz, FW_I2C_TIMEOUT_US);
    ws2812_init(fw_clock.sysclk_hz / 250u);
    int imu = mpu6050_init(FW_MPU_DLPF) == 0;
    fw_gravity g;
    fw_gravity_init(&g); /* the config's down until a reading */
    pbf_init(scene, 0);
    led_reset();
    uint32_t steps = 0;
    for (uint32_t frame = 0;; frame++) {
        float ax, ay, az;
        if (imu)
            fw_gravity_reading(&g, frame, mpu6050_read_g(&ax, &ay, &az) == 0, ax, ay, az);
        for (uint32_t target = fw_frame_steps(frame); steps < target; steps++)
            pbf_step(g.gx, g.gy); /* the steps taichi-pbf run takes before this frame */
        led_frame(pbf_positions(), wire);
        ws2812_send(wire); /* DMA: the bytes go out while the next frame is computed */
        /* no SysTick here: this example runs as fast as it can (main.c paces the frames) */
    }
}
