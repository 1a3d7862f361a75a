/* Host tests of the drivers and the main loop's decisions against the register fakes
 * (fake_regs.c): the MPU-6050's transaction sequence, its NACK, timeout and wrong-ID paths, the
 * clock start-up with and without a crystal, the WS2812 bit timing of known bytes against the
 * datasheet, the DMA hand-off (finished and stuck), the gravity filter and retry schedule, and
 * the frame rule against the frames of the Taichi run in golden.h. Prints one line per check
 * and "drivers: PASS" or "drivers: FAIL" (the exit status says the same).
 *
 *   driver_test --frames FPS DT COUNT   prints the frame rule's steps of frames 0 .. COUNT-1
 *                                       for that fps and dt (the Python tests compare them)
 *   driver_test --gravity < READINGS    the gravity of each frame from one IMU reading a
 *                                       frame (the Python tests replay a trace through it) */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "board.h"
#include "clock.h"
#include "fake_regs.h"
#include "frame.h"
#include "golden.h"
#include "i2c.h"
#include "mpu6050.h"
#include "stm32f4.h"
#include "ws2812.h"

static int failures;

static void check(int ok, const char *what)
{
    printf("%s: %s\n", what, ok ? "ok" : "FAIL");
    failures += !ok;
}

static void check_log(const char *want, const char *what)
{
    const char *got = fake_i2c_log();
    int ok = strcmp(got, want) == 0;
    printf("%s: %s\n", what, ok ? "ok" : "FAIL");
    if (!ok)
        printf("  want: %s\n  got:  %s\n", want, got);
    failures += !ok;
}

static void test_mpu(void)
{
    fake_reset();
    i2c_init(42000000u, 1000u);
    check(fake_last_write(I2C_CCR) == (I2C_CCR_FS | 35u), "i2c: fast mode, 400 kHz from 42 MHz");
    fake_reset();
    check(mpu6050_init(3) == 0, "mpu6050: set-up answers");
    /* WHO_AM_I (read 0x75), wake (0x6B <- 01), +-2 g (0x1C <- 00), low-pass (0x1A <- 03). */
    check_log("S A68W W75 S A68R P R68 S A68W W6B W01 P S A68W W1C W00 P S A68W W1A W03 P",
              "mpu6050: set-up transactions (addresses, registers, order)");
    uint8_t *r = fake_mpu_regs();
    check(r[0x6B] == 0x01 && r[0x1C] == 0x00 && r[0x1A] == 0x03,
          "mpu6050: wake, +-2 g and the low-pass written");
    fake_reset();
    const uint8_t accel[6] = {0x40, 0x00, 0xE0, 0x00, 0x20, 0x00}; /* 1 g, -0.5 g, 0.5 g */
    memcpy(fake_mpu_regs() + 0x3B, accel, 6);
    float ax = 0, ay = 0, az = 0;
    check(mpu6050_read_g(&ax, &ay, &az) == 0 && ax == 1.0f && ay == -0.5f && az == 0.5f,
          "mpu6050: burst read, big-endian, 16384 LSB per g");
    check_log("S A68W W3B S A68R R40 R00 RE0 R00 R20 P R00",
              "mpu6050: burst read transaction (6 bytes from 0x3B, STOP before the last)");
}

static void test_faults(void)
{
    fake_reset();
    fake_i2c_mode(FAKE_I2C_NACK);
    check(mpu6050_init(3) == I2C_NACK, "mpu6050: NACK reported");
    check_log("S A68W P", "mpu6050: NACK ends the transaction with STOP");

    fake_reset();
    fake_i2c_mode(FAKE_I2C_DEAD);
    i2c_init(16000000u, 500u);
    uint32_t polls0 = fake_reads(I2C_SR1);
    float ax, ay, az;
    check(mpu6050_read_g(&ax, &ay, &az) == I2C_TIMEOUT, "mpu6050: dead bus times out");
    uint32_t polls = fake_reads(I2C_SR1) - polls0;
    printf("  %u polls of SR1 (bound %u)\n", (unsigned)polls, (unsigned)i2c_spins);
    check(polls <= i2c_spins, "i2c: the wait is bounded");
    check(strstr(fake_i2c_log(), "P RST") != NULL, "i2c: a timeout sends STOP, resets the peripheral");

    fake_reset();
    fake_i2c_mode(FAKE_I2C_WRONG_ID);
    check(mpu6050_init(3) == MPU_ERR_ID, "mpu6050: wrong WHO_AM_I refused");

    fake_reset();
    fake_i2c_mode(FAKE_I2C_STUCK);
    i2c_init(42000000u, 500u);
    check(mpu6050_init(3) == 0 && fake_writes(GPIO_BSRR(FW_I2C_SCL_PORT)) == 19u &&
              ((fake_peek(GPIO_MODER(FW_I2C_SCL_PORT)) >> (2 * FW_I2C_SCL_PIN)) & 3u) == 2u,
          "i2c: a bus held busy gets nine clocks on SCL, the pin back, and works");
}

static void test_clock(void)
{
    fake_reset();
    check(fw_clock_start() == FW_CLOCK_OK && fw_clock.source == FW_CLOCK_PLL &&
              fw_clock.sysclk_hz == FW_SYSCLK_HZ,
          "clock: crystal and PLL up to the board's speed");
    uint32_t pll = fake_peek(RCC_PLLCFGR);
    check((pll & 0x3Fu) == FW_PLLM && ((pll >> 6) & 0x1FFu) == FW_PLLN &&
              ((pll >> 16) & 3u) == FW_PLLP / 2 - 1 && (pll & RCC_PLLCFGR_SRC_HSE),
          "clock: PLL M, N, P from the crystal");
    check((fake_peek(FLASH_ACR) & 0xFu) == FW_FLASH_LATENCY, "clock: flash wait states");
    fake_reset();
    fake_rcc_crystal(0);
    check(fw_clock_start() == FW_CLOCK_NO_HSE && fw_clock.source == FW_CLOCK_HSI &&
              fw_clock.sysclk_hz == FW_HSI_HZ,
          "clock: no crystal -> 16 MHz HSI, reported");
    check(fake_reads(RCC_CR) < 300000u, "clock: the wait for HSERDY is bounded");
}

/* Decode the SPI stream back into LED bits, checking each bit's timing. */
static void test_ws2812(void)
{
    static const uint8_t bytes[6] = {0x00, 0xFF, 0xA5, 0x5A, 0x01, 0x80};
    static uint8_t out[WS_FRAME_BYTES];
    const double spi_ns = 1e9 / FW_WS_SPI_HZ;
    int n = ws2812_encode(bytes, 6, out);
    check(n == FW_WS_LEAD_BYTES + (6 * 8 * FW_WS_BITS + 7) / 8 + FW_WS_RESET_BYTES,
          "ws2812: frame length");
    int ok = 1, bit = 0;
    double worst_t0h = 0, worst_t1h = 0;
    for (int k = 0; k < 6 * 8; k++, bit += FW_WS_BITS) {
        int high = 0, low = 0;
        for (int b = 0; b < FW_WS_BITS; b++) {
            int pos = FW_WS_LEAD_BYTES * 8 + bit + b;
            int v = (out[pos / 8] >> (7 - pos % 8)) & 1;
            if (v && low)
                ok = 0; /* high after low within one bit */
            high += v;
            low += !v;
        }
        int want = (bytes[k / 8] >> (7 - k % 8)) & 1;
        double th = high * spi_ns, tl = low * spi_ns;
        if (want) {
            ok &= th >= 650 && th <= 950 && tl >= 300 && tl <= 600; /* T1H 800, T1L 450 +-150 */
            worst_t1h = th;
        } else {
            ok &= th >= 250 && th <= 550 && tl >= 700 && tl <= 1000; /* T0H 400, T0L 850 */
            worst_t0h = th;
        }
        ok &= th + tl >= 650 && th + tl <= 1850; /* a bit 1.25 us +- 600 ns */
        ok &= (high == FW_WS_HIGH1) == (want == 1);
    }
    printf("  T0H %.0f ns, T1H %.0f ns, a bit %.0f ns\n", worst_t0h, worst_t1h,
           FW_WS_BITS * spi_ns);
    check(ok, "ws2812: known bytes, MSB first, within the datasheet's T0H/T1H/TH+TL");
    int zeros = 1;
    for (int k = n - FW_WS_RESET_BYTES; k < n; k++)
        zeros &= out[k] == 0;
    check(zeros && FW_WS_RESET_BYTES * 8 * spi_ns >= 280e3 && out[0] == 0,
          "ws2812: low lead-in and a reset/latch gap >= 280 us");
}

static void test_dma(void)
{
    static uint8_t wire[LED_COUNT * 3];
    fake_reset();
    ws2812_init(1000u);
    check(ws2812_send(wire) == 0, "ws2812: a frame starts when the line is idle");
    uint32_t scr = fake_last_write(DMA_SCR(FW_DMA_STREAM));
    check((scr & DMA_SCR_EN) && ((scr >> DMA_SCR_CHSEL_SHIFT) & 7u) == FW_DMA_CHANNEL &&
              (scr & DMA_SCR_DIR_M2P) && (scr & DMA_SCR_MINC) &&
              fake_peek(DMA_SNDTR(FW_DMA_STREAM)) == WS_FRAME_BYTES &&
              fake_peek(DMA_SPAR(FW_DMA_STREAM)) == SPI_DR &&
              (fake_peek(SPI_CR2) & SPI_CR2_TXDMAEN),
          "ws2812: DMA2 stream, channel, memory to SPI1_DR, the frame's length");
    fake_dma_stuck(1);
    (void)ws2812_send(wire);
    check(ws2812_send(wire) == -1, "ws2812: a transfer that never ends is stopped, reported");
}

static void test_gravity(void)
{
    fw_gravity g;
    fw_gravity_init(&g);
    check(g.gx == FW_GRAVITY_DEFAULT_X && g.gy == FW_GRAVITY_DEFAULT_Y && fw_gravity_due(&g, 0),
          "gravity: the config's down until a reading");
    /* Faults at frames 0, 1, 3, 7, ...: attempts 1, 2, 4, ... frames apart, capped. */
    uint32_t frame = 0, tries = 0, last_gap = 0, ok = 1;
    for (uint32_t f = 0; f < 4000u; f++) {
        if (!fw_gravity_due(&g, f))
            continue;
        if (tries)
            last_gap = f - frame;
        ok &= !tries || last_gap == (tries < 7 ? (1u << (tries - 1)) : 64u) ||
              last_gap == FW_IMU_RETRY_MAX;
        frame = f;
        tries++;
        fw_gravity_fault(&g, f);
    }
    check(ok && g.faults == tries && last_gap == FW_IMU_RETRY_MAX &&
              g.gx == FW_GRAVITY_DEFAULT_X && g.gy == FW_GRAVITY_DEFAULT_Y,
          "gravity: faults keep the last gravity, retry 1, 2, 4, ... frames apart, counted");
    fw_gravity_init(&g);
    fw_gravity_reading(&g, 0, 1, 0.0f, 0.0f, 1.0f); /* the first reading sets the filter */
    pbf_vec2 x0 = pbf_gravity_from_accel(0.0f, 0.0f, 1.0f);
    check(g.gx == x0.x && g.gy == x0.y, "gravity: the first reading starts the filter");
    fw_gravity_reading(&g, 1, 1, 1.0f, 0.0f, 0.0f);
    pbf_vec2 x1 = pbf_gravity_from_accel(1.0f, 0.0f, 0.0f);
    float ex = x0.x + FW_IMU_ALPHA * (x1.x - x0.x), ey = x0.y + FW_IMU_ALPHA * (x1.y - x0.y);
    check(g.gx == ex && g.gy == ey && fw_gravity_due(&g, 2),
          "gravity: first-order low-pass y += alpha (x - y), read every frame");
}

static void test_frames(void)
{
    int ok = 1;
    for (int f = 0; f < GOLDEN_FRAMES; f++)
        ok &= fw_frame_steps((uint32_t)f) == (uint32_t)GOLDEN_FRAME_STEP[f];
    check(ok, "frame rule: the frames of the Taichi run in golden.h");
    for (int p = 0; p < GOLDEN_RULE_PAIRS; p++) {
        double fps = GOLDEN_RULE_FPS_DT[p][0], dt = GOLDEN_RULE_FPS_DT[p][1];
        int same = 1;
        for (int f = 0; f < GOLDEN_RULE_FRAMES; f++)
            same &= fw_frame_steps_for((uint32_t)f, fps, dt) == GOLDEN_RULE_STEPS[p][f];
        if (p == 0)
            same &= fw_frame_steps_for(7u, fps, dt) == fw_frame_steps(7u);
        printf("frame rule at %g fps, dt %g s: %d frames as taichi-pbf run takes them: %s\n",
               fps, dt, GOLDEN_RULE_FRAMES, same ? "ok" : "FAIL");
        failures += !same;
    }
}

int main(int argc, char **argv)
{
    if (argc == 2 && strcmp(argv[1], "--gravity") == 0) {
        /* One IMU reading a frame on stdin ("ax ay az" in g, or "fault"): the gravity the
         * frame's steps use, as hexadecimal floats. */
        fw_gravity g;
        char line[256];
        fw_gravity_init(&g);
        for (uint32_t f = 0; fgets(line, sizeof line, stdin); f++) {
            float ax = 0, ay = 0, az = 0;
            int ok = sscanf(line, "%f %f %f", &ax, &ay, &az) == 3;
            if (fw_gravity_due(&g, f))
                fw_gravity_reading(&g, f, ok, ax, ay, az);
            printf("%a %a\n", (double)g.gx, (double)g.gy);
        }
        return 0;
    }
    if (argc == 5 && strcmp(argv[1], "--frames") == 0) {
        double fps = strtod(argv[2], NULL), dt = strtod(argv[3], NULL);
        long count = strtol(argv[4], NULL, 10);
        for (long f = 0; f < count; f++)
            printf("%u\n", (unsigned)fw_frame_steps_for((uint32_t)f, fps, dt));
        return 0;
    }
    test_mpu();
    test_faults();
    test_clock();
    test_ws2812();
    test_dma();
    test_gravity();
    test_frames();
    printf("drivers: %s\n", failures ? "FAIL" : "PASS");
    return failures ? 1 : 0;
}
