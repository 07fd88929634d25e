/* Fixtures shared by the gradient tests (tests/grad_util.c). */
#ifndef PBDR_TESTS_GRAD_UTIL_H
#define PBDR_TESTS_GRAD_UTIL_H

#include <stdint.h>

#include "core/image.h"
#include "core/params.h"
#include "transport/scene.h"

/* Loads a scene from XML, files resolved in the test's temporary folder. */
pbdr_scene *grad_load_scene(pbdr_context *ctx, const char *xml);

/* Renders sensor 0 at spp with a fixed seed (majorants prepared first). */
image grad_render(pbdr_context *ctx, pbdr_scene *sc, int spp, uint64_t seed);

/* Sum over pixels and channels of a * b. */
double image_dot(const image *a, const image *b);

/* A fixed pixel weighting: the L2 loss's image gradient 2 (I - T) / N of a
 * render at spp against target. */
image grad_weighting(pbdr_context *ctx, pbdr_scene *sc, const image *target, int spp);

/* The parameter of that name (the test stops if there is none). */
param *grad_param(pbdr_scene *sc, const char *name);

/* Writes test_tmpdir()/name: a res^3 .vol grid whose voxel (x, y, z) holds f. */
void grad_write_vol(pbdr_context *ctx, const char *name, int res, double (*f)(int, int, int));

#endif
