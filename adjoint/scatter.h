/* Gradient scatter: adds d(loss)/d(a quantity at a point) into the gradient
 * buffers of the parameters that quantity was looked up from, with the
 * lookup's own interpolation weights. Atomic adds: threads share buffers
 * (bench/ measures the cost; for grids of up to 512^3 voxels contention is
 * rare because paths touch different voxels). Non-finite inputs are dropped
 * and counted in *nonfinite. */
#ifndef PBDR_ADJOINT_SCATTER_H
#define PBDR_ADJOINT_SCATTER_H

#include "transport/scene.h"

/* g = d(loss)/d(texture value at uv), per channel. */
void scatter_texture(const texture *t, vec2 uv, vec3 g, uint64_t *nonfinite);

/* g = d(loss)/d(the emitter's quantity): radiance at uv (area, envmap: uv is
 * the surface / lat-long uv), intensity, irradiance or constant radiance. */
void scatter_emitter(const emitter *e, vec2 uv, vec3 g, uint64_t *nonfinite);

/* g = d(loss)/d(sigma_t at p) and d(loss)/d(albedo at p), per channel. */
void scatter_sigma_t(const medium *m, vec3 p, vec3 g, uint64_t *nonfinite);
void scatter_albedo(const medium *m, vec3 p, vec3 g, uint64_t *nonfinite);

/* Whether any gradient of the medium's density / albedo is enabled. */
int medium_wants_sigma_t(const medium *m);
int medium_wants_albedo(const medium *m);

#endif
