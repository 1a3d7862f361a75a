/* PBF solver for a microcontroller; see pbf.h for the step. Every constant comes from
 * fluid_config.h, generated from a resolved taichi-pbf config. The arithmetic mirrors the
 * Taichi solver's expression by expression (the same operand order, a division where it
 * divides and a multiplication by 1/dt where it multiplies, the tensile power by squaring), so
 * that float32 results stay close to the Taichi run; only the order of the neighbour sums
 * differs (the Taichi list is ordered by cells of h + skin). Build with -ffp-contract=off:
 * fused multiply-adds would round differently on each target. */
#include "pbf.h"

#include <math.h>
#include <stddef.h>

#define PBF_NCELL (PBF_NX * PBF_NY)

/* The pair loops are the step's cost: their helpers must be inlined whatever the call count. */
#if defined(__GNUC__)
#define PBF_INLINE static inline __attribute__((always_inline))
#else
#define PBF_INLINE static inline
#endif

#if PBF_N <= 65535 && PBF_NCELL < 65535
typedef uint16_t pbf_index; /* halves the binning tables: RAM is the scarce resource */
#else
typedef uint32_t pbf_index;
#endif

int pbf_iterations = PBF_ITERATIONS;

static pbf_vec2 pos[PBF_N];      /* x */
static pbf_vec2 prev[PBF_N];     /* x_prev */
static pbf_vec2 pred[2][PBF_N];  /* x*: ping-pong between Jacobi passes */
#if PBF_XSPH_ON || PBF_VORTICITY_ON
static pbf_vec2 vel[PBF_N];
#endif
#if PBF_VORTICITY_ON
static float omega[PBF_N];
#endif
/* Counting sort: particles of cell c are order[cell_start[c] .. cell_start[c + 1]), each cell
 * in increasing particle index (a stable scatter), so sums run in a fixed order. */
static pbf_index cell_of[PBF_N];
static pbf_index order[PBF_N];
static pbf_index cell_start[PBF_NCELL + 1];
static const float m_rho0 = PBF_MASS / PBF_REST_DENSITY;

/* Scripted pushes: {t0, t1, centre x, centre y, radius, strength}. */
#if PBF_NPUSHES > 0
static const float pbf_pushes[PBF_NPUSHES][6] = PBF_PUSHES;
#endif
static int32_t steps_done; /* the pushes' clock: time = steps_done * dt */

#if PBF_NOBSTACLES > 0
static const pbf_box pbf_obstacles[PBF_NOBSTACLES] = PBF_OBSTACLES;
#else
static const pbf_box pbf_obstacles[1] = {{{0.0f, 0.0f}, {0.0f, 0.0f}}};
#endif

/* poly6 where r2 < h^2 is already known (the pair loops' own test): no second test, no
 * branch out of line in the pair path. */
PBF_INLINE float poly6_inside(float r2)
{
    float q = PBF_H * PBF_H - r2;
    return PBF_POLY6 * q * q * q;
}

static float poly6(float r2)
{
    return r2 < PBF_H * PBF_H ? poly6_inside(r2) : 0.0f;
}

#if PBF_VORTICITY_ON
static pbf_vec2 spiky_grad(pbf_vec2 d, float r, float coef)
{
    pbf_vec2 g = {0.0f, 0.0f};
    if (0.0f < r && r < PBF_H) {
        float q = PBF_H - r;
        float s = coef * q * q / r;
        g.x = d.x * s;
        g.y = d.y * s;
    }
    return g;
}
#endif

/* x^n for 1 <= n <= 15 by squaring, the same products in the same order as the Taichi solver. */
static float ipow(float x, int n)
{
    float r = 1.0f, sq = x;
    for (int bit = 0; bit < 4; bit++) {
        r *= ((n >> bit) & 1) ? sq : 1.0f;
        sq *= sq;
    }
    return r;
}

static float clampf(float v, float lo, float hi)
{
    return v <= lo ? lo : (v >= hi ? hi : v);
}

static int cell_index(pbf_vec2 p, int *cx, int *cy)
{
    const float inv = PBF_CELL_INV; /* cells of h / PBF_CELL_DIV, never narrower */
    int x = (int)(p.x * inv), y = (int)(p.y * inv);
    x = x < 0 ? 0 : (x > PBF_NX - 1 ? PBF_NX - 1 : x);
    y = y < 0 ? 0 : (y > PBF_NY - 1 ? PBF_NY - 1 : y);
    *cx = x;
    *cy = y;
    return y * PBF_NX + x;
}

static void bin(const pbf_vec2 *p)
{
    int cx, cy;
    for (int c = 0; c <= PBF_NCELL; c++)
        cell_start[c] = 0;
    for (int i = 0; i < PBF_N; i++) {
        int c = cell_index(p[i], &cx, &cy);
        cell_of[i] = (pbf_index)c;
        cell_start[c + 1]++;
    }
    for (int c = 0; c < PBF_NCELL; c++)
        cell_start[c + 1] += cell_start[c];
    /* cell_start[c] is advanced while scattering and ends at the old cell_start[c + 1]; the
     * shift below restores the starts without a second table. */
    for (int i = 0; i < PBF_N; i++)
        order[cell_start[cell_of[i]]++] = (pbf_index)i;
    for (int c = PBF_NCELL; c > 0; c--)
        cell_start[c] = cell_start[c - 1];
    cell_start[0] = 0;
}

/* Calls body(j, d, r2) for every particle j (i itself included) within h of p[i]; cells are
 * visited row by row, as the Taichi solver's neighbour search does. */
#define FOR_NEIGHBOURS(p, i, BODY)                                                             \
    do {                                                                                       \
        const int R_ = PBF_CELL_DIV;                                                           \
        int cx_, cy_;                                                                          \
        (void)cell_index((p)[i], &cx_, &cy_);                                                  \
        int x0_ = cx_ > R_ ? cx_ - R_ : 0, x1_ = cx_ + R_ + 1 < PBF_NX ? cx_ + R_ + 1 : PBF_NX;\
        int y0_ = cy_ > R_ ? cy_ - R_ : 0, y1_ = cy_ + R_ + 1 < PBF_NY ? cy_ + R_ + 1 : PBF_NY;\
        for (int yy_ = y0_; yy_ < y1_; yy_++) {                                                \
            int row_ = yy_ * PBF_NX;                                                           \
            for (int k_ = cell_start[row_ + x0_]; k_ < cell_start[row_ + x1_]; k_++) {         \
                int j = order[k_];                                                             \
                pbf_vec2 d = {(p)[i].x - (p)[j].x, (p)[i].y - (p)[j].y};                       \
                float r2 = d.x * d.x + d.y * d.y;                                              \
                if (r2 < PBF_H * PBF_H) {                                                      \
                    BODY                                                                       \
                }                                                                              \
            }                                                                                  \
        }                                                                                      \
    } while (0)

float pbf_asinf(float q)
{
    /* asin(s) = s + s^3 P(s^2) on [0, 1/2], P a degree-4 Chebyshev fit of (asin(s)/s - 1)/s^2
     * (max error 1.6e-7 over [0, 1] in float32); above 1/2, asin(q) = pi/2 - 2 asin(s) with
     * s = sqrt((1 - q)/2). */
    int big = q > 0.5f;
    float z = big ? (1.0f - q) * 0.5f : q * q;
    float s = big ? sqrtf(z) : q;
    float p = 0x1.39011cp-5f;
    p = p * z + 0x1.b210b8p-6f;
    p = p * z + 0x1.70baa2p-5f;
    p = p * z + 0x1.3326b4p-4f;
    p = p * z + 0x1.55555ep-3f;
    float r = s + s * z * p;
    return big ? 1.57079637f - 2.0f * r : r;
}

#if PBF_WALL_DENSITY
/* Poly6 density (rho/rho0) of a half-plane of fluid at rest density whose edge is d away, and
 * its derivative in d: 1/2 - 128/(35 pi) F(asin(d/h)), F = int cos^8. The sines of multiples
 * of theta come from sin/cos of theta by the double-angle formulas (no sinf in libm's place). */
static float half_plane(float d, float *dphi)
{
    float phi = 0.0f;
    *dphi = 0.0f;
    if (d < PBF_H) {
        float q = (d > 0.0f ? d : 0.0f) / PBF_H;
        float th = pbf_asinf(q);
        float c1 = sqrtf(1.0f - q * q);
        float s2 = 2.0f * q * c1, c2 = 1.0f - 2.0f * q * q;
        float s4 = 2.0f * s2 * c2, c4 = 1.0f - 2.0f * s2 * s2;
        float s6 = s4 * c2 + c4 * s2, s8 = 2.0f * s4 * c4;
        float f = (35.0f * th / 128.0f + 7.0f / 32.0f * s2 + 7.0f / 128.0f * s4 + s6 / 96.0f
                   + s8 / 1024.0f);
        phi = 0.5f - (float)(128.0 / (35.0 * 3.14159265358979323846)) * f;
        float c = 1.0f - q * q;
        *dphi = -(float)(128.0 / (35.0 * 3.14159265358979323846)) * c * c * c * sqrtf(c) / PBF_H;
    }
    return phi;
}
#endif

float pbf_wall_density(pbf_vec2 p, pbf_vec2 *grad)
{
    float dphi, rho = 0.0f;
    grad->x = grad->y = 0.0f;
#if PBF_WALL_DENSITY
    /* Each wall acts as fluid at rest density filling the half-plane beyond it; the gradient
     * points along the wall's inward normal. */
    rho += half_plane(p.x, &dphi);
    grad->x += dphi;
    rho += half_plane(PBF_BOX_W - p.x, &dphi);
    grad->x -= dphi;
    rho += half_plane(p.y, &dphi);
    grad->y += dphi;
    rho += half_plane(PBF_BOX_H - p.y, &dphi);
    grad->y -= dphi;
    /* An obstacle lends through the face the particle is in front of (within its span). */
    for (int o = 0; o < PBF_NOBSTACLES; o++) {
        const pbf_box *b = &pbf_obstacles[o];
        float d = 3.0e38f, nx = 0.0f, ny = 0.0f;
        if (b->lo.y <= p.y && p.y <= b->hi.y) {
            if (p.x <= b->lo.x) {
                d = b->lo.x - p.x;
                nx = -1.0f;
            } else if (p.x >= b->hi.x) {
                d = p.x - b->hi.x;
                nx = 1.0f;
            }
        } else if (b->lo.x <= p.x && p.x <= b->hi.x) {
            if (p.y <= b->lo.y) {
                d = b->lo.y - p.y;
                ny = -1.0f;
            } else if (p.y >= b->hi.y) {
                d = p.y - b->hi.y;
                ny = 1.0f;
            }
        }
        if (d < PBF_H) {
            rho += half_plane(d, &dphi);
            grad->x += dphi * nx;
            grad->y += dphi * ny;
        }
    }
#else
    (void)p;
    (void)dphi;
#endif
    return rho;
}

/* Clamp into the box per axis, then out of any obstacle through its nearest face that opens
 * into the tank (a face lying on a wall would push the particle out of the box). */
static pbf_vec2 project(pbf_vec2 p)
{
    p.x = clampf(p.x, 0.0f, PBF_BOX_W);
    p.y = clampf(p.y, 0.0f, PBF_BOX_H);
    for (int o = 0; o < PBF_NOBSTACLES; o++) {
        const pbf_box *b = &pbf_obstacles[o];
        if (b->lo.x < p.x && p.x < b->hi.x && b->lo.y < p.y && p.y < b->hi.y) {
            const float inf = 3.0e38f;
            float dl = b->lo.x > 0.0f ? p.x - b->lo.x : inf;
            float dr = b->hi.x < PBF_BOX_W ? b->hi.x - p.x : inf;
            float dd = b->lo.y > 0.0f ? p.y - b->lo.y : inf;
            float du = b->hi.y < PBF_BOX_H ? b->hi.y - p.y : inf;
            float m = dl < dr ? dl : dr, m2 = dd < du ? dd : du;
            m = m < m2 ? m : m2;
            if (m < inf) {
                if (m == du)
                    p.y = b->hi.y;
                else if (m == dd)
                    p.y = b->lo.y;
                else if (m == dl)
                    p.x = b->lo.x;
                else
                    p.x = b->hi.x;
            }
        }
    }
    return p;
}

/* --- the Jacobi pass ------------------------------------------------------------------------
 * Each pass works on a copy of the positions in cell order (sx, sy: particle order[k] at slot
 * k), so a cell's particles and a row of three cells are contiguous, and visits every pair
 * once: from slot k, the rest of its own cell and the next cell of its row, and the three
 * cells above it (a half stencil). A pair's terms go to both particles (the gradient with
 * opposite signs), and since every partner of k found from k has a higher slot, slot k's sums
 * are complete when its own pairs are done: lambda comes out of the same loop. The pairs within
 * h are kept with their spiky gradient and tensile term for the position deltas, which then
 * cost a multiply-add per pair. Coincident pairs (r = 0: no gradient) are kept apart, at the
 * far end of the same pool. A pass whose pairs do not fit the pool keeps those of the slots
 * before the first that overflowed and recomputes the others' pairs from the cells: the pool
 * bounds RAM, never the answer. The sums run in another order than the Taichi solver's, which
 * the golden test's tolerances allow for. */
typedef struct {
    float rho, g2, gx, gy; /* lambda's sums; then gx, gy: the deltas, rho: the +x pushes, */
} pbf_slot;                /* g2: lambda (one base address for a pair's partner) */
#define LAMBDA(k) (slot[k].g2)
typedef struct {
    float gx, gy, scorr; /* spiky gradient times m / rho0, and the tensile term */
    uint32_t j;
} pbf_pair;
static pbf_vec2 spos[PBF_N]; /* positions of the pass, cell order */
static pbf_slot slot[PBF_N];
#if PBF_WALL_DENSITY
static pbf_vec2 s_gwall[PBF_N];
#endif
/* From the front: pairs; from the back: coincident pairs as (k, j) in `j` of two entries. */
static pbf_pair pairs[PBF_NB_POOL];
static uint32_t pair_end[PBF_N]; /* slot k's pairs end here (start: slot k-1's end) */

/* -DPBF_NB_CAP=K bounds the pair work of a slot: from slot k, at most K partners within h
 * (coincident ones included) are taken, the first K in the half stencil's order (its own
 * cell's rest, the cells to its right, the rows above), in both loops alike. It bounds a pass
 * at N K pair evaluations whatever the packing, and changes the fluid wherever a slot has more
 * than K partners (a fluid at rest density has about 6 in its half stencil, a block 4 times
 * denser about 25): off (0) by default, as the Taichi solver has no cap to agree with. */
#ifndef PBF_NB_CAP
#define PBF_NB_CAP 0
#endif
#if PBF_NB_CAP > 0
#define CAP_TAKE(left) if (--*(left) == 0) { break; }
#else
#define CAP_TAKE(left) (void)(left)
#endif

/* The half stencil of cell (cx, cy): the slots [lo[u], hi[u]) of the PBF_CELL_DIV rows above
 * it, cells cx - PBF_CELL_DIV .. cx + PBF_CELL_DIV (clipped to the grid); returns how many rows,
 * and in *same_hi the end of the cells to its right in its own row. */
static int half_stencil(int cx, int cy, int *lo, int *hi, int *same_hi)
{
    const int R = PBF_CELL_DIV;
    int x0 = cx > R ? cx - R : 0, x1 = cx + R + 1 < PBF_NX ? cx + R + 1 : PBF_NX, n = 0;
    *same_hi = cell_start[cy * PBF_NX + x1];
    for (int yy = cy + 1; yy <= cy + R && yy < PBF_NY; yy++, n++) {
        lo[n] = cell_start[yy * PBF_NX + x0];
        hi[n] = cell_start[yy * PBF_NX + x1];
    }
    return n;
}

/* The spiky gradient times m / rho0 (lambda's gradient, the same operations as the Taichi
 * solver's) and the tensile term of a pair within h, r > 0. The deltas sum the pair terms
 * times this gradient, where the Taichi solver sums them times the plain gradient and then
 * multiplies by m / rho0: the same value, rounded once more or less (bit for bit the same
 * where m / rho0 is a power of two, as on the patch). */
PBF_INLINE void pair_terms(float dx, float dy, float r2, pbf_pair *p)
{
    const float cs = PBF_SPIKY * (PBF_MASS / PBF_REST_DENSITY);
    /* r2 < h^2, so the correctly rounded r <= h and q >= 0: the Taichi solver's r < h test
     * would only turn s = 0 (at q = 0) into 0, and is left out with its branch. */
    float r = sqrtf(r2);
    float q = PBF_H - r;
    float s = cs * q * q / r;
    p->gx = dx * s;
    p->gy = dy * s;
    p->scorr = -PBF_TENSILE_K * ipow(poly6_inside(r2) * PBF_TENSILE_INV_WDQ, PBF_TENSILE_N);
}

/* The pool's state while the pairs are found. */
typedef struct {
    uint32_t fill, back; /* [0, fill): pairs; [back, PBF_NB_POOL): coincident pairs */
    int stored;          /* slots from here on keep no pairs */
} pbf_pool;

/* Lambda's sums over slot k's pairs with the slots [lo, hi), scattered to both; `keep`: the
 * pairs go to the pool (while it has room). */
PBF_INLINE void lambda_pairs(int k, int lo, int hi, pbf_slot *a, pbf_pool *pool, int keep,
                             int *left)
{
    if (PBF_NB_CAP > 0 && *left == 0)
        return;
    const float h2 = PBF_H * PBF_H, xk = spos[k].x, yk = spos[k].y;
    const pbf_vec2 *end = spos + hi;
    for (const pbf_vec2 *pj = spos + lo; pj < end; pj++) {
        float dx = xk - pj->x, dy = yk - pj->y;
        float r2 = dx * dx + dy * dy;
        if (!(r2 < h2))
            continue; /* most candidates end here: keep this path short */
        int j = (int)(pj - spos);
        pbf_slot *b = &slot[j];
        float w = poly6_inside(r2);
        a->rho += w;
        b->rho += w;
        if (r2 == 0.0f) {
            if (keep && pool->back - pool->fill >= 2) {
                pairs[--pool->back].j = (uint32_t)j;
                pairs[--pool->back].j = (uint32_t)k;
            } else if (keep) {
                pool->stored = k;
                keep = 0;
            }
            CAP_TAKE(left);
            continue;
        }
        pbf_pair t;
        pair_terms(dx, dy, r2, &t);
        float lx = t.gx, ly = t.gy, l2 = lx * lx + ly * ly;
        a->gx += lx;
        a->gy += ly;
        a->g2 += l2;
        b->gx -= lx;
        b->gy -= ly;
        b->g2 += l2;
        if (keep) {
            if (pool->fill < pool->back) {
                t.j = (uint32_t)j;
                pairs[pool->fill++] = t;
            } else {
                pool->stored = k;
                keep = 0;
            }
        }
        CAP_TAKE(left);
    }
}

/* Slot k's deltas from its pairs with the slots [lo, hi), computed afresh (its pairs are not
 * in the pool), scattered to both; coincident pairs push k along +x. */
PBF_INLINE void delta_pairs(int k, int lo, int hi, pbf_slot *a, int *left)
{
    if (PBF_NB_CAP > 0 && *left == 0)
        return;
    const float h2 = PBF_H * PBF_H, xk = spos[k].x, yk = spos[k].y, lk = LAMBDA(k);
    const pbf_vec2 *end = spos + hi;
    for (const pbf_vec2 *pj = spos + lo; pj < end; pj++) {
        float dx = xk - pj->x, dy = yk - pj->y;
        float r2 = dx * dx + dy * dy;
        if (!(r2 < h2))
            continue;
        int j = (int)(pj - spos);
        if (r2 == 0.0f) {
            a->rho += lk + LAMBDA(j);
            CAP_TAKE(left);
            continue;
        }
        pbf_pair t;
        pair_terms(dx, dy, r2, &t);
        float s = lk + LAMBDA(j) + t.scorr;
        float vx = s * t.gx, vy = s * t.gy;
        a->gx += vx;
        a->gy += vy;
        slot[j].gx -= vx;
        slot[j].gy -= vy;
        CAP_TAKE(left);
    }
}

static void jacobi_pass(const pbf_vec2 *src, pbf_vec2 *dst)
{
    const float w0 = poly6(0.0f);
    pbf_pool pool = {0, PBF_NB_POOL, PBF_N};
    bin(src);
    for (int k = 0; k < PBF_N; k++) {
        spos[k] = src[order[k]];
        slot[k].rho = slot[k].g2 = slot[k].gx = slot[k].gy = 0.0f;
    }
    /* Density, gradient sums and lambda, cell by cell. */
    for (int cy = 0; cy < PBF_NY; cy++) {
        for (int cx = 0; cx < PBF_NX; cx++) {
            int c = cy * PBF_NX + cx, lo[PBF_CELL_DIV] = {0}, hi[PBF_CELL_DIV] = {0}, same_hi;
            int rows = half_stencil(cx, cy, lo, hi, &same_hi);
            for (int k = cell_start[c]; k < cell_start[c + 1]; k++) {
                pbf_slot a = slot[k];
                uint32_t first = pool.fill, first_back = pool.back;
                int keep = k < pool.stored, left = PBF_NB_CAP;
                a.rho += w0;
                lambda_pairs(k, k + 1, same_hi, &a, &pool, keep, &left);
                for (int u = 0; u < rows; u++)
                    lambda_pairs(k, lo[u], hi[u], &a, &pool, k < pool.stored, &left);
                if (keep && k == pool.stored) { /* this slot overflowed: drop what it kept */
                    pool.fill = first;
                    pool.back = first_back;
                }
                pair_end[k] = pool.fill;
                float wall = 0.0f;
#if PBF_WALL_DENSITY
                wall = pbf_wall_density(spos[k], &s_gwall[k]);
                a.gx += s_gwall[k].x;
                a.gy += s_gwall[k].y;
#endif
                float con = a.rho * m_rho0 + wall - 1.0f;
                if (con < PBF_CLAMP)
                    con = PBF_CLAMP;
                LAMBDA(k) = -con / (a.g2 + (a.gx * a.gx + a.gy * a.gy) + PBF_EPS);
                slot[k].gx = slot[k].gy = slot[k].rho = 0.0f; /* from here on: the deltas */
            }
        }
    }
    /* The deltas: the kept pairs (a multiply-add each), the coincident pushes, then the slots
     * that kept none. */
    const pbf_pair *q = pairs;
    for (int k = 0; k < pool.stored; k++) {
        const float lk = LAMBDA(k);
        float ax = slot[k].gx, ay = slot[k].gy;
        for (const pbf_pair *e = pairs + pair_end[k]; q < e; q++) {
            pbf_slot *b = &slot[q->j];
            float s = lk + b->g2 + q->scorr; /* g2: lambda */
            float vx = s * q->gx, vy = s * q->gy;
            ax += vx;
            ay += vy;
            b->gx -= vx;
            b->gy -= vy;
        }
        slot[k].gx = ax;
        slot[k].gy = ay;
    }
    for (uint32_t e = pool.back; e < PBF_NB_POOL; e += 2) {
        uint32_t k = pairs[e].j, j = pairs[e + 1].j; /* k: the lower index (slot order) */
        slot[k].rho += LAMBDA(k) + LAMBDA(j);
    }
    for (int cy = 0; cy < PBF_NY && pool.stored < PBF_N; cy++) {
        for (int cx = 0; cx < PBF_NX; cx++) {
            int c = cy * PBF_NX + cx, lo[PBF_CELL_DIV] = {0}, hi[PBF_CELL_DIV] = {0}, same_hi;
            int rows = half_stencil(cx, cy, lo, hi, &same_hi);
            int k0 = cell_start[c] > pool.stored ? cell_start[c] : pool.stored;
            for (int k = k0; k < cell_start[c + 1]; k++) {
                pbf_slot a = slot[k];
                int left = PBF_NB_CAP;
                delta_pairs(k, k + 1, same_hi, &a, &left);
                for (int u = 0; u < rows; u++)
                    delta_pairs(k, lo[u], hi[u], &a, &left);
                slot[k] = a;
            }
        }
    }
    for (int k = 0; k < PBF_N; k++) {
        pbf_vec2 p = spos[k];
        const float lam = LAMBDA(k);
        pbf_vec2 gwall = {0.0f, 0.0f};
#if PBF_WALL_DENSITY
        gwall = s_gwall[k];
#endif
        p.x += (slot[k].gx + slot[k].rho * m_rho0) + lam * gwall.x;
        p.y += slot[k].gy + lam * gwall.y;
        dst[order[k]] = project(p);
    }
}

/* v reflected with the restitution when it points into a surface (into = +1: moving along
 * +axis goes into it). */
static float reflect_into(float v, float into)
{
    return v * into > 0.0f ? -(PBF_RESTITUTION * v) : v;
}

/* Per axis: a velocity component pointing out of a wall the particle touches keeps
 * -restitution of itself (in a corner both do); obstacle faces within 1e-5 reflect alike. */
static pbf_vec2 reflect(pbf_vec2 p, pbf_vec2 v)
{
    const float eps = 1e-5f;
    if (p.x <= 0.0f)
        v.x = reflect_into(v.x, -1.0f);
    else if (p.x >= PBF_BOX_W)
        v.x = reflect_into(v.x, 1.0f);
    if (p.y <= 0.0f)
        v.y = reflect_into(v.y, -1.0f);
    else if (p.y >= PBF_BOX_H)
        v.y = reflect_into(v.y, 1.0f);
    for (int o = 0; o < PBF_NOBSTACLES; o++) {
        const pbf_box *b = &pbf_obstacles[o];
        int in_y = b->lo.y - eps <= p.y && p.y <= b->hi.y + eps;
        int in_x = b->lo.x - eps <= p.x && p.x <= b->hi.x + eps;
        float dlo = p.x - b->lo.x, dhi = p.x - b->hi.x;
        if (in_y && (dlo < 0.0f ? -dlo : dlo) <= eps)
            v.x = reflect_into(v.x, 1.0f);
        else if (in_y && (dhi < 0.0f ? -dhi : dhi) <= eps)
            v.x = reflect_into(v.x, -1.0f);
        dlo = p.y - b->lo.y;
        dhi = p.y - b->hi.y;
        if (in_x && (dlo < 0.0f ? -dlo : dlo) <= eps)
            v.y = reflect_into(v.y, 1.0f);
        else if (in_x && (dhi < 0.0f ? -dhi : dhi) <= eps)
            v.y = reflect_into(v.y, -1.0f);
    }
    return v;
}

/* Radial pushes active at t: strength * (1 - r / radius) outward, within the radius. */
static pbf_vec2 push_accel(pbf_vec2 x, float t)
{
    pbf_vec2 a = {0.0f, 0.0f};
#if PBF_NPUSHES > 0
    for (int q = 0; q < PBF_NPUSHES; q++) {
        const float *u = pbf_pushes[q];
        if (u[0] <= t && t < u[1]) {
            pbf_vec2 d = {x.x - u[2], x.y - u[3]};
            float r = sqrtf(d.x * d.x + d.y * d.y);
            if (0.0f < r && r < u[4]) {
                float s = u[5] * (1.0f - r / u[4]) / r;
                a.x += d.x * s;
                a.y += d.y * s;
            }
        }
    }
#else
    (void)x;
    (void)t;
#endif
    return a;
}

/* sim.max_speed: scale v down to at most vmax. */
static pbf_vec2 limit_speed(pbf_vec2 v, float vmax)
{
    float v2 = v.x * v.x + v.y * v.y;
    if (vmax > 0.0f && v2 > vmax * vmax) {
        float s = vmax / sqrtf(v2);
        v.x *= s;
        v.y *= s;
    }
    return v;
}

void pbf_step(float gx, float gy)
{
    const float dt = PBF_DT, inv_dt = 1.0f / PBF_DT;
    const float t = (float)steps_done * dt;
    pbf_vec2 *p = pred[0];
    for (int i = 0; i < PBF_N; i++) {
        pbf_vec2 disp = {pos[i].x - prev[i].x, pos[i].y - prev[i].y}, q;
        disp = limit_speed(disp, PBF_MAX_SPEED * dt);
        pbf_vec2 push = push_accel(pos[i], t);
        q.x = pos[i].x + disp.x + (gx + push.x) * (dt * dt);
        q.y = pos[i].y + disp.y + (gy + push.y) * (dt * dt);
        p[i] = project(q);
    }
    for (int it = 0; it < pbf_iterations; it++) {
        jacobi_pass(pred[it & 1], pred[(it + 1) & 1]);
    }
    p = pred[pbf_iterations & 1];
#if PBF_XSPH_ON || PBF_VORTICITY_ON
    for (int i = 0; i < PBF_N; i++) {
        vel[i].x = (p[i].x - pos[i].x) * inv_dt;
        vel[i].y = (p[i].y - pos[i].y) * inv_dt;
    }
    bin(p);
#endif
#if PBF_VORTICITY_ON
    /* Vorticity (2D: a scalar), every particle's before any is confined. */
    for (int i = 0; i < PBF_N; i++) {
        float w = 0.0f;
        FOR_NEIGHBOURS(p, i, {
            if (j != i) {
                pbf_vec2 g = spiky_grad(d, sqrtf(r2), PBF_SPIKY);
                float dvx = vel[j].x - vel[i].x; /* no commas: a macro argument */
                float dvy = vel[j].y - vel[i].y;
                w += dvx * g.y - dvy * g.x; /* (v_j - v_i) x grad_i W */
            }
        });
        omega[i] = w * PBF_MASS / PBF_REST_DENSITY;
    }
#endif
    for (int i = 0; i < PBF_N; i++) {
        pbf_vec2 v;
#if PBF_XSPH_ON || PBF_VORTICITY_ON
        /* XSPH: blend towards the neighbours' velocities, weighted by poly6 at x*; and the
         * gradient of |omega| for the confinement. */
        pbf_vec2 dv = {0.0f, 0.0f}, eta = {0.0f, 0.0f};
        v = vel[i];
        FOR_NEIGHBOURS(p, i, {
            if (j != i) {
                float w = poly6_inside(r2);
                dv.x += (vel[j].x - v.x) * w;
                dv.y += (vel[j].y - v.y) * w;
#if PBF_VORTICITY_ON
                pbf_vec2 g = spiky_grad(d, sqrtf(r2), PBF_SPIKY);
                float a = omega[j] < 0.0f ? -omega[j] : omega[j];
                eta.x += a * g.x;
                eta.y += a * g.y;
#endif
            }
        });
        v.x += dv.x * (PBF_XSPH * PBF_MASS / PBF_REST_DENSITY);
        v.y += dv.y * (PBF_XSPH * PBF_MASS / PBF_REST_DENSITY);
#if PBF_VORTICITY_ON
        /* Confinement pushes along N x omega, N pointing up the |omega| gradient. */
        float e2 = eta.x * eta.x + eta.y * eta.y;
        if (e2 > 1e-20f) {
            float inv = 1.0f / sqrtf(e2), w = omega[i];
            v.x += PBF_VORTICITY * dt * (eta.y * inv * w);
            v.y += PBF_VORTICITY * dt * (-(eta.x * inv) * w);
        }
#endif
        (void)eta;
#else
        v.x = (p[i].x - pos[i].x) * inv_dt;
        v.y = (p[i].y - pos[i].y) * inv_dt;
#endif
        /* Viscous decay (sim.reynolds; 1 = off) after the wall reflection. */
        v = reflect(p[i], v);
        v.x *= PBF_DECAY;
        v.y *= PBF_DECAY;
        v = limit_speed(v, PBF_MAX_SPEED);
        prev[i].x = p[i].x - v.x * dt;
        prev[i].y = p[i].y - v.y * dt;
        pos[i] = p[i];
    }
    steps_done++;
}

void pbf_init(const pbf_vec2 *xy, const pbf_vec2 *v)
{
    steps_done = 0;
    for (int i = 0; i < PBF_N; i++) {
        pos[i] = xy[i]; /* as given: the first prediction projects, as in the Taichi run */
        prev[i] = pos[i];
        if (v) {
            prev[i].x = pos[i].x - v[i].x * PBF_DT;
            prev[i].y = pos[i].y - v[i].y * PBF_DT;
        }
    }
}

const pbf_vec2 *pbf_positions(void)
{
    return pos;
}

pbf_vec2 pbf_velocity(int i)
{
    pbf_vec2 v = {(pos[i].x - prev[i].x) / PBF_DT, (pos[i].y - prev[i].y) / PBF_DT};
    return v;
}

static float imu_axis(int axis, float ax, float ay, float az)
{
    return axis == 0 ? ax : (axis == 1 ? ay : az);
}

pbf_vec2 pbf_gravity_from_accel(float ax_g, float ay_g, float az_g)
{
    pbf_vec2 g;
    g.x = -PBF_GRAVITY_SCALE * PBF_IMU_X_SIGN * imu_axis(PBF_IMU_X_AXIS, ax_g, ay_g, az_g);
    g.y = -PBF_GRAVITY_SCALE * PBF_IMU_Y_SIGN * imu_axis(PBF_IMU_Y_AXIS, ax_g, ay_g, az_g);
    return g;
}
