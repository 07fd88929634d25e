/* Adam (Kingma & Ba 2015) over a scene's enabled parameters, applied in place.
 *
 * Learning rates are relative to each parameter's range, so that a density
 * grid with values around 1-100 and an albedo in [0, 1] converge with the
 * same default: the step of parameter p is lr_rel * range(p), where range is
 * hi - lo for bounded parameters and the largest initial magnitude (at least
 * 1) otherwise. Values are projected back into [lo, hi] after each step. */
#ifndef PBDR_ADJOINT_ADAM_H
#define PBDR_ADJOINT_ADAM_H

#include <stdio.h>

#include "core/params.h"

/* How the values Adam steps (theta) map to the parameter's values (sigma).
 * ADAM_MAP_LINEAR: sigma = theta, Adam works on the data itself. ADAM_MAP_LOG
 * (sigma = exp(theta)) and ADAM_MAP_SOFTPLUS (sigma = log(1 + exp(theta)))
 * are for non-negative parameters such as densities: d sigma / d theta is
 * sigma, or 1 - exp(-sigma) <= min(sigma, 1), which cancels the 1 / sigma of
 * a density gradient's real-collision weight (with a trilinear lookup the
 * weight of voxel v at a collision at x is w_v / mu(x), and sigma_v w_v <=
 * mu(x), so the product is at most 1 per collision where the weight alone has
 * no bounded variance next to empty voxels). Neither map reaches sigma = 0:
 * sigma is floored at ADAM_MAP_FLOOR_REL of the parameter's range, so empty
 * voxels become that small density (and stay there under a sparsity prior). */
typedef enum adam_map { ADAM_MAP_LINEAR, ADAM_MAP_LOG, ADAM_MAP_SOFTPLUS } adam_map;

/* The floor of a mapped parameter's values, relative to its range (below). */
#define ADAM_MAP_FLOOR_REL 1e-4f

/* sigma(theta), d sigma / d theta at theta, and theta(sigma) (sigma > 0) of a map. */
float adam_map_value(adam_map map, float theta);
float adam_map_derivative(adam_map map, float theta);
float adam_map_inverse(adam_map map, float sigma);

typedef struct adam_slot {
    param *p;
    float *m, *v;        /* first and second moments, size each (of theta) */
    size_t size;         /* p->size when the moments were made: a parameter resized
                            behind the optimiser's back is refused, not overrun */
    float lr;            /* absolute learning rate of this parameter (in theta) */
    adam_map map;        /* ADAM_MAP_LINEAR unless adam_set_map chose another */
    float *theta;        /* mapped: the values Adam steps, p->size; sigma = p->data = map(theta) */
    float floor;         /* mapped: the smallest sigma */
} adam_slot;

typedef struct adam {
    adam_slot *slots;
    size_t count;
    float beta1, beta2, eps;
    float lr_scale;      /* multiplies every slot's lr in the next steps (a schedule's decay); 1 */
    long step;           /* steps taken */
} adam;

/* Default relative learning rate. */
#define ADAM_DEFAULT_LR_REL 0.02f

/* Sets up Adam over the given parameters (their gradients must be enabled);
 * lr_rel[i] <= 0 selects the default for parameter i (lr_rel may be NULL). */
pbdr_status adam_init(pbdr_context *ctx, adam *opt, param **params, size_t count, const float *lr_rel);

/* Makes Adam step slot i's parameter through map (before the first step):
 * theta = map^-1(max(sigma, floor)) with floor = ADAM_MAP_FLOOR_REL times the
 * parameter's range, the values below the floor are raised to it (and the
 * parameter's version bumped), and the learning rate becomes one in theta:
 * lr_rel nats for ADAM_MAP_LOG (a relative step of sigma, the linear map's
 * step at the top of the range), lr_rel times the range for
 * ADAM_MAP_SOFTPLUS (linear above a few units of sigma). Fails for a
 * parameter whose lower bound is not 0. ADAM_MAP_LINEAR undoes nothing: it
 * is refused once another map is set. */
pbdr_status adam_set_map(pbdr_context *ctx, adam *opt, size_t i, adam_map map, float lr_rel);

/* One step from the parameters' current gradients; bumps their versions.
 * A mapped slot's gradient d loss / d sigma becomes d loss / d theta by the
 * chain rule (times adam_map_derivative), the moments and the step are in
 * theta, and sigma = map(theta) within [max(lo, floor), hi]. */
pbdr_status adam_step(pbdr_context *ctx, adam *opt);

/* The parameter's data was resized (e.g. a grid was upsampled): the moments
 * are resampled by the caller-supplied function into arrays of new_size.
 * A mapped slot's theta is resampled too when theta_space is nonzero, and
 * new_data (the parameter's values at the new size, as the caller resampled
 * them) is overwritten with map(theta); otherwise theta = map^-1(new_data),
 * the values floored. new_data may be NULL for linear slots. */
typedef pbdr_status (*adam_resample_fn)(pbdr_context *ctx, void *user, const float *old, float *out);
pbdr_status adam_resize(pbdr_context *ctx, adam *opt, param *p, size_t new_size, adam_resample_fn fn, void *user,
                        float *new_data, int theta_space);

/* Writes / reads the optimiser state (moments, step, the theta of mapped
 * slots) for checkpoints; a state written with other maps does not load. */
pbdr_status adam_save(pbdr_context *ctx, const adam *opt, FILE *fp);
pbdr_status adam_load(pbdr_context *ctx, adam *opt, FILE *fp, const char *path);

void adam_free(adam *opt);

/* The slot of parameter p in opt (NULL: opt is NULL, does not hold p, or
 * p was resized behind it). */
adam_slot *adam_slot_of(adam *opt, const param *p);

#endif
