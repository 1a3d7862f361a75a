/* make board-test's judge (host): reads what the board image wrote to USART1 under QEMU
 * (board-test/wire.bin: per frame "WIRE", the frame number, its wire bytes and positions; then
 * "DONE" and the counters) and compares it with board_expect.h, a taichi-pbf run of the config
 * under the constant gravity the board falls back to when its IMU times out:
 *
 * - the wire bytes are the LED stage's for the board's own positions (run here on the host:
 *   the same bytes, bit for bit);
 * - the positions follow the Taichi run: frame 0 exactly, then within BE_POS_TOL while the
 *   steps are at most BE_POS_STEPS (board_expect.h says why no closer);
 * - where they agree within BE_COMPARE_TOL the wire bytes agree too, bar channels that close
 *   to a rounding edge (as in the golden test).
 *
 * Prints one line, "board-test: N frames, O overruns, ... PASS|FAIL", and exits 0 on PASS. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "board.h"
#include "board_expect.h"
#include "led.h"
#include "pbf.h"

#define MAX_FRAMES 64
#define WIRE_BYTES (LED_COUNT * 3)

static uint8_t got_wire[MAX_FRAMES][WIRE_BYTES];
static pbf_vec2 got_xy[MAX_FRAMES][PBF_N];
static uint8_t host_wire[WIRE_BYTES];
static double ref_value[MAX_FRAMES][LED_COUNT][3];

static uint32_t u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

int main(int argc, char **argv)
{
    static uint8_t buf[1 << 20];
    FILE *fp = argc > 1 ? fopen(argv[1], "rb") : NULL;
    if (!fp) {
        printf("board-test: no capture (%s) - FAIL\n", argc > 1 ? argv[1] : "no file given");
        return 1;
    }
    size_t n = fread(buf, 1, sizeof buf, fp);
    fclose(fp);
    const size_t frame_len = 8 + WIRE_BYTES + PBF_N * sizeof(pbf_vec2);
    int frames = 0, trailer = 0;
    uint32_t t[8] = {0};
    size_t at = 0;
    while (at + 4 <= n) {
        if (!memcmp(buf + at, "WIRE", 4) && at + frame_len <= n && frames < MAX_FRAMES &&
            u32(buf + at + 4) == (uint32_t)frames) {
            memcpy(got_wire[frames], buf + at + 8, WIRE_BYTES);
            memcpy(got_xy[frames], buf + at + 8 + WIRE_BYTES, PBF_N * sizeof(pbf_vec2));
            frames++;
            at += frame_len;
        } else if (!memcmp(buf + at, "DONE", 4) && at + 36 <= n) {
            for (int k = 0; k < 8; k++)
                t[k] = u32(buf + at + 4 + 4 * k);
            trailer = 1;
            break;
        } else {
            break;
        }
    }
    int ok = trailer && frames == (int)FW_BOARD_TEST_FRAMES && (int)t[0] == frames;
    /* 1. The board's wire bytes are the LED stage's for its positions. */
    int own = 1;
    led_reset();
    for (int f = 0; f < frames; f++) {
        led_frame(got_xy[f], host_wire);
        own &= memcmp(host_wire, got_wire[f], WIRE_BYTES) == 0;
    }
    /* 2. The Taichi run's positions through the same stage: its wire bytes, and the channels
     * before rounding (to tell a rounding edge from a bug). */
    int ref_ok = 1;
    led_reset();
    for (int f = 0; f < BE_FRAMES; f++) {
        led_frame(BE_XY[f], host_wire);
        ref_ok &= memcmp(host_wire, BE_WIRE[f], WIRE_BYTES) == 0;
        memcpy(ref_value[f], led_diag_value, sizeof ref_value[f]);
    }
    /* 3. Positions and wire bytes against the Taichi run. */
    int compared = 0, excused = 0, unexplained = 0, pos_ok = 1, checked = 0;
    double worst = 0.0, judged = 0.0;
    for (int f = 0; f < frames && f < BE_FRAMES; f++) {
        double diff = 0.0;
        for (int i = 0; i < PBF_N; i++) {
            double dx = (double)got_xy[f][i].x - BE_XY[f][i].x;
            double dy = (double)got_xy[f][i].y - BE_XY[f][i].y;
            dx = dx < 0 ? -dx : dx;
            dy = dy < 0 ? -dy : dy;
            diff = dx > diff ? dx : diff;
            diff = dy > diff ? dy : diff;
        }
        worst = diff > worst ? diff : worst;
        if (BE_FRAME_STEP[f] <= BE_POS_STEPS) {
            checked++;
            judged = diff > judged ? diff : judged;
            pos_ok &= diff <= BE_POS_TOL && (f > 0 || diff == 0.0);
        }
        if (diff > BE_COMPARE_TOL)
            continue;
        compared++;
        for (int k = 0; k < LED_COUNT; k++) {
            for (int c = 0; c < 3; c++) {
                int b = 3 * k + c;
                if (got_wire[f][b] == BE_WIRE[f][b])
                    continue;
                double v = ref_value[f][k][LED_ORDER[c]]; /* the channel of this wire byte */
                double frac = v - (double)(long)v;
                double edge = frac > 0.5 ? frac - 0.5 : 0.5 - frac;
                if (LED_MODE == LED_MODE_DENSITY && edge <= BE_EDGE_PER_UNIT * diff)
                    excused++;
                else
                    unexplained++;
            }
        }
    }
    ok &= own && ref_ok && pos_ok && unexplained == 0 && compared > 0;
    const char *clock = (t[7] & 0xFFu) ? "HSI" : "PLL";
    const char *why[] = {"", ", no crystal", ", PLL not locked", ", switch failed"};
    printf("board-test: %d frames, %u overruns, wire bytes %s (%d frames compared with the "
           "taichi-pbf run, %d rounding-edge bytes excused, %d unexplained; the board's bytes "
           "%s its LED stage; positions within %.3g, %s, for the %d frames within %d steps, "
           "%.3g by frame %d); "
           "IMU faults %u (gravity held at the config's down); clock %s %.0f MHz%s; worst "
           "frame %u cycles, mean %u - %s\n",
           frames, (unsigned)t[1], unexplained ? "DISAGREE" : "agree", compared, excused,
           unexplained, own ? "are" : "are NOT", judged, pos_ok ? "ok" : "FAIL", checked,
           BE_POS_STEPS, worst, frames - 1,
           (unsigned)t[2], clock, t[6] / 1e6, why[(t[7] >> 8) & 3u], (unsigned)t[4],
           (unsigned)t[5], ok ? "PASS" : "FAIL");
    return ok ? 0 : 1;
}
