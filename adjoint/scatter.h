/* Gradient scatter: adds d(loss)/d(a quantity at a point) into the gradient
 * buffers of the parameters that quantity was looked up from, with the
 * lookup's own interpolation weights. Atomic adds: threads share buffers
 * (bench/ measures the cost; for grids of up to 512^3 voxels contention is
 * rare because paths touch different voxels). Non-finite inputs are dropped
 * and counted in *nonfinite. */
#ifndef PBDR_ADJOINT_SCATTER_H
#define PBDR_ADJOINT_SCATTER_H

#include "transport/scene.h"

/* g = d(loss)/d(the emitter's quantity le of an emitter_sample or an
 * emission event): an area emitter's radiance at the point `at` on it (a
 * ray's hit or a light sample's point: its texture may read more than uv),
 * an envmap's at lat-long uv, intensity, irradiance, constant radiance, a
 * spot's intensity * texture * falloff along d (the direction the light
 * travels), a projector's scale * image(uv). Scattered into every parameter
 * le depends on that has a gradient. */
void scatter_emitter(const emitter *e, const surface_hit *at, vec2 uv, vec3 d, vec3 g, uint64_t *nonfinite);

/* g = d(loss)/d(sigma_t at p) and d(loss)/d(albedo at p), per channel. */
void scatter_sigma_t(const medium *m, vec3 p, vec3 g, uint64_t *nonfinite);
void scatter_albedo(const medium *m, vec3 p, vec3 g, uint64_t *nonfinite);

/* Whether any gradient of the medium's density / albedo is enabled. */
int medium_wants_sigma_t(const medium *m);
int medium_wants_albedo(const medium *m);

/* g = d(loss)/d(a point held at the hit's barycentrics on a moving mesh,
 * attached to its triangle): into the triangle's vertex gradients. */
void scatter_mesh_point_attached(const surface_hit *h, vec3 g, uint64_t *nonfinite);

/* The same for the hit of a ray along d, which slides along the ray as its
 * triangle moves: the point at its barycentrics takes n (d . g) / (n . d). */
void scatter_mesh_point_sliding(const surface_hit *h, vec3 d, vec3 g, uint64_t *nonfinite);

#endif
