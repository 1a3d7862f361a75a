/* The board's main loop: SysTick frames at render.fps. The solver runs ahead of the display
 * into FW_AHEAD snapshots of the wire bytes: for each frame it reads the IMU (bounded: a fault
 * keeps the last gravity, app/frame.h), runs exactly the steps `taichi-pbf run` runs before
 * that frame and builds the LED frame into a free snapshot; the SysTick interrupt hands the
 * next ready snapshot to the WS2812 DMA at every frame tick. So the LED transfer never waits
 * on the solver, and a costly frame (the start's dense block, a shake) borrows the time the
 * cheap ones leave: what must fit is the work of any run of frames in that many periods plus
 * FW_AHEAD - 1 (frame f is shown at frame tick f + FW_AHEAD and its IMU reading is taken when
 * the solver starts it, at the earliest at tick f: at 60 fps and FW_AHEAD 3, up to 50 ms from
 * the reading to the light, against 17 ms for the plain loop). A tick with no snapshot
 * ready is counted (an overrun: the last frame stays lit, that frame is shown at the next
 * tick); nothing is skipped, so the fluid is the same whatever the timing, only later. What it
 * counts is in fw_status, for a debugger (`print fw_status` in arm-none-eabi-gdb) and, in the
 * board test, on the serial line.
 *
 * -DFW_BOARD_TEST (make board-test): the same image, for QEMU's netduinoplus2, also writes
 * each frame's wire bytes and positions to USART1, stops after FW_BOARD_TEST_FRAMES frames
 * with a trailer of the counters and ends the emulator through semihosting. */
#include <stdint.h>

#include "board.h"
#include "clock.h"
#include "frame.h"
#include "hw.h"
#include "i2c.h"
#include "led.h"
#include "mpu6050.h"
#include "pbf.h"
#include "stm32f4.h"
#include "usart.h"
#include "ws2812.h"

/* Snapshots the solver may run ahead: 1 is the plain loop (compute a frame, show it). */
#ifndef FW_AHEAD
#define FW_AHEAD 3
#endif
#if FW_AHEAD < 1
#error "FW_AHEAD: at least 1 snapshot"
#endif

typedef struct {
    uint32_t frames;         /* frames computed */
    uint32_t overruns;       /* frame ticks that found no new snapshot ready */
    uint32_t imu_faults;     /* failed IMU set-ups and reads */
    uint32_t led_late;       /* frames whose previous DMA transfer had not finished */
    uint32_t worst_cycles;   /* the longest frame, core cycles */
    uint32_t last_cycles;    /* the last frame */
    uint64_t total_cycles;   /* all frames (mean = total / frames) */
    uint32_t sysclk_hz;      /* what the clock start-up reached */
    uint8_t clock_source;    /* FW_CLOCK_PLL, or FW_CLOCK_HSI after a timeout */
    uint8_t clock_fault;     /* which wait timed out (drivers/clock.h) */
} fw_status_t;

volatile fw_status_t fw_status;

static const pbf_vec2 scene[PBF_N] = PBF_SCENE_XY;
static uint8_t wire[FW_AHEAD][LED_COUNT * 3]; /* frame f in wire[f % FW_AHEAD] */
static fw_gravity gravity;
/* Frames 0 .. frames_ready - 1 are computed, 0 .. frames_shown - 1 handed to the LEDs. */
static volatile uint32_t frames_ready, frames_shown;

/* SysTick: FW ticks of `reload + 1` cycles each, `div` of them a frame. */
static volatile uint32_t ticks;
static uint32_t reload, div_ticks, tick_in_frame, frame_ticks;

/* At a frame tick: the next snapshot to the LEDs (the DMA moves it while the solver goes on;
 * ws2812_send encodes it first, about 15 k instructions, inside this interrupt). Frame tick k
 * shows frame k - FW_AHEAD: the first FW_AHEAD - 1 ticks show nothing, so the solver starts
 * with all its snapshots to fill (measure.ahead_period models this schedule). */
static void show_next(void)
{
    if (++frame_ticks < FW_AHEAD)
        return;
    if (frames_ready == frames_shown) {
        fw_status.overruns++;
        return;
    }
    if (ws2812_send(wire[frames_shown % FW_AHEAD]))
        fw_status.led_late++;
    frames_shown++;
}

void SysTick_Handler(void)
{
    ticks++;
    if (++tick_in_frame >= div_ticks) {
        tick_in_frame = 0;
        show_next();
    }
}

static void systick_start(uint32_t hz)
{
    uint32_t per_frame = (uint32_t)((double)hz / FW_FPS_D + 0.5);
    div_ticks = per_frame / 0x1000000u + 1u; /* SysTick counts 24 bits */
    reload = per_frame / div_ticks - 1u;
    REG_WR(SYST_RVR, reload);
    REG_WR(SYST_CVR, 0);
    REG_WR(SYST_CSR, SYST_CSR_ENABLE | SYST_CSR_TICKINT | SYST_CSR_CLKSOURCE);
}

static uint64_t cycles_now(void)
{
    uint32_t t, v;
    do {
        t = ticks;
        v = REG_RD(SYST_CVR);
    } while (t != ticks);
    return (uint64_t)t * (reload + 1u) + (reload - v);
}

#ifdef FW_BOARD_TEST
/* Semihosting (the emulator's; a board without a debugger would stop here: test build only). */
static int semihost(int op, const void *arg)
{
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

static void put32(uint32_t v)
{
    uint8_t b[4] = {(uint8_t)v, (uint8_t)(v >> 8), (uint8_t)(v >> 16), (uint8_t)(v >> 24)};
    (void)usart_write(b, 4);
}

static void mirror_frame(uint32_t frame)
{
    (void)usart_write("WIRE", 4);
    put32(frame);
    (void)usart_write(wire[frame % FW_AHEAD], sizeof wire[0]);
    (void)usart_write(pbf_positions(), (int)(PBF_N * sizeof(pbf_vec2)));
}

static void finish(void)
{
    (void)usart_write("DONE", 4);
    put32(fw_status.frames);
    put32(fw_status.overruns);
    put32(fw_status.imu_faults);
    put32(fw_status.led_late);
    put32(fw_status.worst_cycles);
    put32((uint32_t)(fw_status.total_cycles / (fw_status.frames ? fw_status.frames : 1u)));
    put32(fw_status.sysclk_hz);
    put32(fw_status.clock_source | ((uint32_t)fw_status.clock_fault << 8));
    (void)semihost(0x04, "board-test: frames done, trailer written to USART1\n");
    (void)semihost(0x18, (const void *)0x20026); /* ADP_Stopped_ApplicationExit */
}
#endif

static void read_imu(uint32_t frame)
{
    if (!fw_gravity_due(&gravity, frame))
        return;
    if (!gravity.imu_ready) {
        if (mpu6050_init(FW_MPU_DLPF) != 0) {
            fw_gravity_fault(&gravity, frame);
            return;
        }
        gravity.imu_ready = 1;
    }
    float ax = 0.0f, ay = 0.0f, az = 0.0f;
    int err = mpu6050_read_g(&ax, &ay, &az);
    if (err)
        gravity.imu_ready = 0; /* set it up again at the next attempt */
    fw_gravity_reading(&gravity, frame, err == 0, ax, ay, az);
}

int main(void)
{
    fw_clock_start();
    fw_status.sysclk_hz = fw_clock.sysclk_hz;
    fw_status.clock_source = fw_clock.source;
    fw_status.clock_fault = fw_clock.fault;
    i2c_init(fw_clock.pclk1_hz, FW_I2C_TIMEOUT_US);
    (void)ws2812_clock(fw_clock.pclk2_hz); /* the SPI timing of the clock reached */
    ws2812_init(fw_clock.sysclk_hz / 1000u * 4u); /* 4 ms: twice a frame's wire time */
#ifdef FW_BOARD_TEST
    usart_init(fw_clock.pclk2_hz, 115200u);
#endif
    fw_gravity_init(&gravity);
    pbf_init(scene, (const pbf_vec2 *)0);
    led_reset();
    systick_start(fw_clock.sysclk_hz);
    uint32_t steps_done = 0;
    for (uint32_t frame = 0;; frame++) {
        while (frame - frames_shown >= FW_AHEAD) { /* every snapshot waits for its tick */
#ifndef FW_BOARD_TEST
            __asm__ volatile("wfi");
#endif
        }
        uint64_t t0 = cycles_now();
        read_imu(frame);
        for (uint32_t target = fw_frame_steps(frame); steps_done != target; steps_done++)
            pbf_step(gravity.gx, gravity.gy);
        led_frame(pbf_positions(), wire[frame % FW_AHEAD]);
        __asm__ volatile("dmb" ::: "memory"); /* the bytes before the count that publishes them */
        frames_ready = frame + 1u;
        uint32_t spent = (uint32_t)(cycles_now() - t0);
        fw_status.last_cycles = spent;
        if (spent > fw_status.worst_cycles)
            fw_status.worst_cycles = spent;
        fw_status.total_cycles += spent;
        fw_status.imu_faults = gravity.faults;
        fw_status.frames = frame + 1u;
#ifdef FW_BOARD_TEST
        mirror_frame(frame);
        if (frame + 1u == FW_BOARD_TEST_FRAMES)
            finish();
#endif
    }
}
