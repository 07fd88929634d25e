/* How close a recovered texture is to the truth, and which of its texels the
 * views can see at all (the texture demo, demos/texture/run, and its test).
 *
 * A texel is "visible" when some camera ray of some sensor hits a surface
 * whose diffuse reflectance is the texture and the bilinear lookup there
 * reads the texel: primary visibility only, independent of lighting, so a
 * texel no view shows (an unseen corner, the back of a sheet) is counted as
 * unrecoverable rather than as a failure of the optimiser. */
#ifndef PBDR_DEMOS_TEXMETRICS_H
#define PBDR_DEMOS_TEXMETRICS_H

#include <stddef.h>

#include "core/image.h"
#include "transport/scene.h"

/* Adds to weight[texel] (tex->width * tex->height floats, zeroed by the
 * caller) the bilinear weights every sensor's camera rays give each texel:
 * per pixel of every sensor's crop window, side x side stratified rays. */
pbdr_status texmetrics_visibility(pbdr_context *ctx, const pbdr_scene *sc, const texture *tex, int side,
                                  float *weight);

/* The texture that parameter `name` of sc is (a diffuse bitmap's
 * reflectance), or NULL with a message. */
const texture *texmetrics_find_texture(pbdr_context *ctx, const pbdr_scene *sc, const char *name);

/* Root-mean-square difference over the RGB texels of two images of the same
 * size, after averaging each over block x block tiles (block 1: per texel;
 * larger blocks measure the error at coarser scales). Only tiles whose
 * texels all have weight > 0 count when weight is not NULL; *tiles (may be
 * NULL) receives how many did. Returns NAN when none did. */
double texmetrics_rmse(const image *a, const image *b, const float *weight, int block, size_t *tiles);

#endif
