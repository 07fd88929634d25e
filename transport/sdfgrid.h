/* Mitsuba's `sdfgrid` shape: a signed distance function sampled at the
 * corners of a res_x x res_y x res_z grid spanning the unit cube (sample i
 * of an axis at i / (res - 1)), its surface the zero set of the trilinear
 * interpolant. Each voxel holding a sign change is one Embree primitive,
 * bounded by its tight box (Hansson-Söderlund & Akenine-Möller 2023) and
 * intersected as the root of a cubic along the ray (Hansson-Söderlund,
 * Evans & Akenine-Möller 2022, "Ray Tracing of Signed Distance Function
 * Grids", JCGT 11(3)), as Mitsuba's src/shapes/sdfgrid.cpp does. */
#ifndef PBDR_TRANSPORT_SDFGRID_H
#define PBDR_TRANSPORT_SDFGRID_H

#include <stddef.h>
#include <stdint.h>

#include "core/context.h"
#include "core/vecmath.h"

struct sdf_grid {
    int res[3];          /* samples per axis (x, y, z), each >= 2 */
    float *values;       /* res[0] * res[1] * res[2], x fastest */
    uint32_t *voxels;    /* the occupied voxels, x + (res_x - 1) * (y + (res_y - 1) * z) */
    float *bounds;       /* 6 floats per occupied voxel: its tight box (min, max) through to_world */
    size_t voxel_count;
    int smooth_normals;  /* `normals` = "smooth" (else "analytic": the gradient) */
};

/* Builds the grid (values copied) and the occupied voxels' boxes mapped by
 * to_world (the shape's space: the world, or its group's). A grid without any
 * occupied voxel is an error, as in Mitsuba. */
pbdr_status sdf_grid_create(pbdr_context *ctx, const int res[3], const float *values, const mat4 *to_world,
                            int smooth_normals, struct sdf_grid **out);

void sdf_grid_free(struct sdf_grid *g);

/* The nearest t in (tnear, tfar) at which the ray o + t d (object space: the
 * unit cube) meets the surface inside occupied voxel k, or -1. */
double sdf_grid_intersect(const struct sdf_grid *g, size_t k, const double o[3], const double d[3], double tnear,
                          double tfar);

/* The SDF's gradient at an object-space point (finite differences across its
 * voxel: Mitsuba's geometric normal before normalisation and transformation). */
vec3 sdf_grid_gradient(const struct sdf_grid *g, vec3 p);

/* The shading normal Mitsuba's "smooth" mode blends from the 8 voxels
 * around p (object space, not normalised). */
vec3 sdf_grid_smooth_normal(const struct sdf_grid *g, vec3 p);

#endif
