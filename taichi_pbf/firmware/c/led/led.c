/* LED stage; see led.h. Where the Python stage (numpy) computes in float64 this code does too,
 * and where it computes in float32 (the kernel-density stencil) so does this: a byte that
 * differs from leds.npz is a bug, not rounding. On a Cortex-M4F the float64 steps run in
 * software; they are a few per particle and per LED, not per pair. No libm: floor and
 * round-half-even are written out below for the small values they see. */
#include "led.h"

#include <stddef.h>

#define LED_NCELL (LED_ROWS * LED_COLS)
#define LR(x) ((LED_REAL)(x)) /* a literal in the stage's precision */

static LED_REAL level_prev[LED_COUNT]; /* smoothing state */
static uint8_t lit_state[LED_COUNT]; /* hysteresis state */
static int have_prev;
static LED_REAL cell_level[LED_NCELL];
#if LED_MODE == LED_MODE_DENSITY || LED_MODE == LED_MODE_HYSTERESIS
#if LED_SPLAT == LED_SPLAT_BILINEAR
static LED_REAL cell_part[LED_NCELL];
#else
static int16_t base_col[PBF_N], base_row[PBF_N];
static float frac_col[PBF_N], frac_row[PBF_N];
#endif
#endif

void led_reset(void)
{
    have_prev = 0;
    for (int k = 0; k < LED_COUNT; k++) {
        level_prev[k] = LR(0.0);
        lit_state[k] = 0;
    }
}

/* floor for the small values seen here (grid coordinates, colour channels): |v| < 2^31. */
static LED_REAL floor_d(LED_REAL v)
{
    LED_REAL t = (LED_REAL)(int)v;
    return t > v ? t - LR(1.0) : t;
}

static LED_REAL clip_d(LED_REAL v, LED_REAL lo, LED_REAL hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

/* numpy.rint: round half to even, for 0 <= v <= 255. */
static uint8_t rint_u8(LED_REAL v)
{
    int i = (int)v;
    LED_REAL f = v - (LED_REAL)i;
    if (f > LR(0.5) || (f == LR(0.5) && (i & 1)))
        i++;
    return (uint8_t)i;
}

#if LED_MODE == LED_MODE_OCCUPANCY || LED_MODE == LED_MODE_COUNT || defined(LED_DIAGNOSTICS)
static int cell_of_position(pbf_vec2 p)
{
    int col = (int)floor_d(((LED_REAL)p.x - LED_GX0) / LED_CW);
    int row = (int)floor_d((LED_GY1 - (LED_REAL)p.y) / LED_CH);
    col = col < 0 ? 0 : (col > LED_COLS - 1 ? LED_COLS - 1 : col);
    row = row < 0 ? 0 : (row > LED_ROWS - 1 ? LED_ROWS - 1 : row);
    return row * LED_COLS + col;
}
#endif

#ifdef LED_DIAGNOSTICS
double led_diag_raw[LED_COUNT];
double led_diag_value[LED_COUNT][3];
uint8_t led_diag_rounded[LED_COUNT][3];

int led_diag_cell(pbf_vec2 p)
{
    return cell_of_position(p);
}
#endif

#if LED_MODE == LED_MODE_DENSITY || LED_MODE == LED_MODE_HYSTERESIS
#if LED_SPLAT == LED_SPLAT_KERNEL
/* rho/rho0 at every cell centre by poly6: each particle's stencil is the (2k+2)^2 centres
 * around it, of which LED_OFF_* keep those that can weigh (the outer ring lies h or more away
 * wherever the float32 distance says so: sampler.stencil_offsets). The sums run over (stencil
 * row, stencil column, particle) in that order, the order numpy's bincount adds them in. */
static void density_cells(const pbf_vec2 *p)
{
    for (int c = 0; c < LED_NCELL; c++)
        cell_level[c] = LR(0.0);
    for (int i = 0; i < PBF_N; i++) {
        LED_REAL x = (LED_REAL)p[i].x, y = (LED_REAL)p[i].y;
        base_col[i] = INT16_MIN; /* marks a particle too far from the grid to matter */
#if !LED_KEEP_ALL /* else every position in the box reaches the grid */
        if (!(x > LED_KEEP_X0 && x < LED_KEEP_X1 && y < LED_KEEP_Y1 && y > LED_KEEP_Y0))
            continue;
#endif
        LED_REAL u = (x - LED_GX0) / LED_CW - LR(0.5);
        LED_REAL b = floor_d(u);
        base_col[i] = (int16_t)b;
        frac_col[i] = (float)(u - b);
        u = (LED_GY1 - y) / LED_CH - LR(0.5);
        b = floor_d(u);
        base_row[i] = (int16_t)b;
        frac_row[i] = (float)(u - b);
    }
    for (int a = LED_OFF_Y0; a <= LED_OFF_Y1; a++) { /* the offsets that can weigh */
        const float fa = (float)a;
        for (int b = LED_OFF_X0; b <= LED_OFF_X1; b++) {
            const float fb = (float)b;
            for (int i = 0; i < PBF_N; i++) {
                /* A centre off the grid weighs nothing (the Python stage gives it h^2); the
                 * marked particles' INT16_MIN column is off it too. */
                const int row = base_row[i] + a, col = base_col[i] + b;
                if ((unsigned)row >= LED_ROWS || (unsigned)col >= LED_COLS)
                    continue;
                const float dy = (fa - frac_row[i]) * LED_CH_F, dy2 = dy * dy;
                if (dy2 >= LED_H2) /* then w <= 0 whatever dx2 >= 0 is, rounding included */
                    continue;
                const float dx = (fb - frac_col[i]) * LED_CW_F;
                const float w = LED_H2 - (dy2 + dx * dx);
                if (w > 0.0f) /* adding 0 changes no sum */
                    cell_level[row * LED_COLS + col] += (LED_REAL)(w * (w * w));
            }
        }
    }
    for (int c = 0; c < LED_NCELL; c++)
        cell_level[c] *= LED_DENSITY_SCALE;
}
#else
static int clip_i(int v, int n)
{
    return v < 0 ? 0 : (v > n - 1 ? n - 1 : v);
}

/* Bilinear 2x2 splat of particle mass onto cell centres; the four corner weights are summed
 * one corner at a time over all particles, then added, as the Python stage does. */
static void density_cells(const pbf_vec2 *p)
{
    for (int c = 0; c < LED_NCELL; c++)
        cell_level[c] = LR(0.0);
    for (int a = 0; a < 2; a++) {
        for (int b = 0; b < 2; b++) {
            for (int c = 0; c < LED_NCELL; c++)
                cell_part[c] = LR(0.0);
            for (int i = 0; i < PBF_N; i++) {
                LED_REAL u = ((LED_REAL)p[i].x - LED_GX0) / LED_CW - LR(0.5);
                LED_REAL v = (LED_GY1 - (LED_REAL)p[i].y) / LED_CH - LR(0.5);
                LED_REAL c0 = floor_d(u), r0 = floor_d(v);
                LED_REAL fx = u - c0, fy = v - r0;
                int col = clip_i((int)c0 + b, LED_COLS), row = clip_i((int)r0 + a, LED_ROWS);
                LED_REAL wx = b ? fx : LR(1.0) - fx, wy = a ? fy : LR(1.0) - fy;
                cell_part[row * LED_COLS + col] += wy * wx;
            }
            for (int c = 0; c < LED_NCELL; c++)
                cell_level[c] += cell_part[c];
        }
    }
    for (int c = 0; c < LED_NCELL; c++)
        cell_level[c] *= LED_BILINEAR_SCALE;
}
#endif
#endif

/* Level of every grid cell: occupancy or count in [0, 1], density clamped to [0, 1], or the raw
 * rho/rho0 for hysteresis. */
static void levels(const pbf_vec2 *p)
{
#if LED_MODE == LED_MODE_OCCUPANCY || LED_MODE == LED_MODE_COUNT
    for (int c = 0; c < LED_NCELL; c++)
        cell_level[c] = LR(0.0);
    for (int i = 0; i < PBF_N; i++)
        cell_level[cell_of_position(p[i])] += LR(1.0);
    for (int c = 0; c < LED_NCELL; c++) {
#if LED_MODE == LED_MODE_OCCUPANCY
        cell_level[c] = cell_level[c] > LR(0.0) ? LR(1.0) : LR(0.0);
#else
        cell_level[c] = clip_d(cell_level[c] / LED_COUNT_FULL, LR(0.0), LR(1.0));
#endif
    }
#else
    density_cells(p);
#if LED_MODE == LED_MODE_DENSITY
    for (int c = 0; c < LED_NCELL; c++)
        cell_level[c] = clip_d(cell_level[c], LR(0.0), LR(1.0));
#endif
#endif
}

static void colour(LED_REAL level, LED_REAL rgb[3])
{
#if LED_PALETTE == LED_PALETTE_SOLID
    for (int c = 0; c < 3; c++)
        rgb[c] = level * LED_COLOR[c];
#else
    /* Piecewise-linear ramp through LED_COLORS. */
    LED_REAL t = clip_d(level, LR(0.0), LR(1.0));
#if LED_NCOLORS == 1
    (void)t;
    for (int c = 0; c < 3; c++)
        rgb[c] = LED_COLORS[0][c];
#else
    LED_REAL x = t * (LED_NCOLORS - 1);
    int i0 = (int)floor_d(x);
    if (i0 > LED_NCOLORS - 2)
        i0 = LED_NCOLORS - 2;
    LED_REAL f = x - i0;
    for (int c = 0; c < 3; c++)
        rgb[c] = LED_COLORS[i0][c] * (LR(1.0) - f) + LED_COLORS[i0 + 1][c] * f;
#endif
#endif
}

double led_frame(const pbf_vec2 *positions, uint8_t *wire)
{
    static uint8_t rgb8[LED_COUNT][3];
    unsigned long channel_sum = 0;
    levels(positions);
    for (int k = 0; k < LED_COUNT; k++) {
        LED_REAL lv = cell_level[LED_WIRE_CELL[k]];
#ifdef LED_DIAGNOSTICS
        led_diag_raw[k] = lv;
#endif
#if LED_MODE == LED_MODE_HYSTERESIS
        if (lv > LED_ON_LEVEL)
            lit_state[k] = 1;
        else if (lv < LED_OFF_LEVEL)
            lit_state[k] = 0;
        lv = lit_state[k] ? LR(1.0) : LR(0.0);
#endif
#if LED_SMOOTHING_ON
        if (have_prev)
            lv = LED_SMOOTHING * level_prev[k] + (LR(1.0) - LED_SMOOTHING) * lv;
        level_prev[k] = lv;
#endif
        LED_REAL rgb[3];
        colour(lv, rgb);
        for (int c = 0; c < 3; c++) {
            uint8_t rounded = rint_u8(clip_d(rgb[c], LR(0.0), LR(255.0)));
#ifdef LED_DIAGNOSTICS
            led_diag_value[k][c] = rgb[c];
            led_diag_rounded[k][c] = rounded;
#endif
            unsigned v = LED_GAMMA[rounded];
#if LED_BRIGHTNESS < 255
            v = (v * LED_BRIGHTNESS + 127) / 255;
#endif
            rgb8[k][c] = (uint8_t)v;
            channel_sum += v;
        }
    }
    have_prev = 1;
    /* Current model: idle current per LED plus current per channel value; frames over the
     * budget are scaled down, each channel rounded down, so the budget holds. */
    double requested = LED_IDLE_MA * LED_COUNT + LED_MA_PER_CHANNEL * (double)channel_sum / 255.0;
    double current = requested;
    if (LED_MAX_MA > 0.0 && requested > LED_MAX_MA) {
        double idle_total = LED_IDLE_MA * LED_COUNT;
        double controllable = requested - idle_total, headroom = LED_MAX_MA - idle_total;
        double scale = 0.0;
        if (controllable > 0.0 && headroom > 0.0)
            scale = headroom / controllable < 1.0 ? headroom / controllable : 1.0;
        if (scale < 1.0) {
            double s = scale * (1.0 - 1e-12);
            channel_sum = 0;
            for (int k = 0; k < LED_COUNT; k++) {
                for (int c = 0; c < 3; c++) {
                    rgb8[k][c] = (uint8_t)floor_d((double)rgb8[k][c] * s);
                    channel_sum += rgb8[k][c];
                }
            }
            current = LED_IDLE_MA * LED_COUNT + LED_MA_PER_CHANNEL * (double)channel_sum / 255.0;
        }
    }
    for (int k = 0; k < LED_COUNT; k++)
        for (int c = 0; c < 3; c++)
            wire[3 * k + c] = rgb8[k][LED_ORDER[c]];
    return current;
}
