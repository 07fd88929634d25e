/* Discrete and piecewise-constant distributions for importance sampling
 * (emitter triangles by area, environment-map texels by luminance). */
#ifndef PBDR_CORE_DISTRIB_H
#define PBDR_CORE_DISTRIB_H

#include <stddef.h>

#include "context.h"
#include "vecmath.h"

typedef struct distrib1d {
    size_t count;
    float *cdf;   /* count + 1 entries, cdf[0] = 0, cdf[count] = 1 */
    float *pmf;   /* count entries */
    double sum;   /* sum of the weights it was built from */
} distrib1d;

/* Builds from non-negative weights; all-zero weights give a uniform table. */
pbdr_status distrib1d_build(pbdr_context *ctx, distrib1d *d, const float *weights, size_t count);
void distrib1d_free(distrib1d *d);

/* Picks an index with probability pmf[i]; *u_reuse receives u rescaled into
 * the chosen bin, so the same number can drive a second decision. */
size_t distrib1d_sample(const distrib1d *d, float u, float *u_reuse);

/* A 2D piecewise-constant density on [0,1]^2 over a w x h grid (rows by
 * marginal, columns by conditional). */
typedef struct distrib2d {
    int width, height;
    distrib1d marginal;     /* over rows */
    distrib1d *conditional; /* one per row */
} distrib2d;

pbdr_status distrib2d_build(pbdr_context *ctx, distrib2d *d, const float *weights, int width, int height);
void distrib2d_free(distrib2d *d);

/* Samples a point in [0,1)^2; *pdf is the density with respect to area on [0,1]^2. */
vec2 distrib2d_sample(const distrib2d *d, vec2 u, float *pdf);
float distrib2d_pdf(const distrib2d *d, vec2 p);

#endif
