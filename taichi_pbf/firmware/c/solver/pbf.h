/* Position Based Fluids in 2D for a microcontroller: float32, static arrays sized at compile
 * time (fluid_config.h), no malloc, sqrtf the only libm call.
 *
 * The step follows the rules of taichi-pbf's solver (and of the reference firmware):
 *   predict x* = x + (x - x_prev) + (g + pushes) dt^2, clamp each axis to the box, project
 *   out of the fixed obstacles;
 *   `iterations` Jacobi passes, each over the particles within h of the pass's current
 *   positions (binned afresh by a counting sort over cells of size h);
 *   velocity with optional vorticity confinement and XSPH, per-axis wall (and obstacle face)
 *   reflection, viscous decay, optional speed limit; x_prev = x* - v dt.
 * Particles keep their scene order in every array: pbf_positions()[i] is particle i.
 */
#ifndef PBF_SOLVER_H
#define PBF_SOLVER_H

#include <stdint.h>

#include "fluid_config.h"

typedef struct {
    float x, y;
} pbf_vec2;

/* A solid obstacle: an axis-aligned box from lo to hi (fixed: the C has no moving ones). */
typedef struct {
    pbf_vec2 lo, hi;
} pbf_box;

/* Start from positions `xy` (PBF_N of them, inside the box) with velocities `v` (NULL: at
 * rest). */
void pbf_init(const pbf_vec2 *xy, const pbf_vec2 *v);

/* One step of PBF_DT seconds under gravity (gx, gy) in simulation units/s^2, y up. */
void pbf_step(float gx, float gy);

/* Current positions and the velocity of particle i, (x - x_prev) / dt. */
const pbf_vec2 *pbf_positions(void);
pbf_vec2 pbf_velocity(int i);

/* Gravity from an accelerometer reading in g (IMU axes): the config's axis mapping and
 * gravity.magnitude, gravity = -acceleration. */
pbf_vec2 pbf_gravity_from_accel(float ax_g, float ay_g, float az_g);

/* The density the walls and obstacles lend with sim.wall_density (exposed for tests):
 * rho/rho0 and its gradient at p. */
float pbf_wall_density(pbf_vec2 p, pbf_vec2 *grad);

/* asin for 0 <= q <= 1 from sqrtf and a polynomial (exposed for tests). */
float pbf_asinf(float q);

#endif
