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

typedef struct adam_slot {
    param *p;
    float *m, *v;        /* first and second moments, size each */
    size_t size;         /* p->size when the moments were made: a parameter resized
                            behind the optimiser's back is refused, not overrun */
    float lr;            /* absolute learning rate of this parameter */
} adam_slot;

typedef struct adam {
    adam_slot *slots;
    size_t count;
    float beta1, beta2, eps;
    long step;           /* steps taken */
} adam;

/* Default relative learning rate. */
#define ADAM_DEFAULT_LR_REL 0.02f

/* Sets up Adam over the given parameters (their gradients must be enabled);
 * lr_rel[i] <= 0 selects the default for parameter i (lr_rel may be NULL). */
pbdr_status adam_init(pbdr_context *ctx, adam *opt, param **params, size_t count, const float *lr_rel);

/* One step from the parameters' current gradients; bumps their versions. */
pbdr_status adam_step(pbdr_context *ctx, adam *opt);

/* The parameter's data was resized (e.g. a grid was upsampled): the moments
 * are resampled by the caller-supplied function into arrays of new_size. */
typedef pbdr_status (*adam_resample_fn)(pbdr_context *ctx, void *user, const float *old, float *out);
pbdr_status adam_resize(pbdr_context *ctx, adam *opt, param *p, size_t new_size, adam_resample_fn fn, void *user);

/* Writes / reads the optimiser state (moments, step) for checkpoints. */
pbdr_status adam_save(pbdr_context *ctx, const adam *opt, FILE *fp);
pbdr_status adam_load(pbdr_context *ctx, adam *opt, FILE *fp, const char *path);

void adam_free(adam *opt);

#endif
