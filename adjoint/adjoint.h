/* Tape-free adjoint transport: Path Replay Backpropagation (the default) and
 * Radiative Backpropagation, scattering d(loss)/d(parameter) straight into
 * the gradient buffers of the enabled parameters; image losses; finite
 * differences with common random numbers to check them. */
#ifndef PBDR_ADJOINT_ADJOINT_H
#define PBDR_ADJOINT_ADJOINT_H

#include <stdint.h>

#include "core/image.h"
#include "transport/scene.h"

typedef enum grad_method {
    GRAD_PRB, /* Path Replay Backpropagation (Vicini et al. 2021) */
    GRAD_RB   /* Radiative Backpropagation (Nimier-David et al. 2020) */
} grad_method;

/* How derivatives of transmittance through grids are estimated. */
typedef enum density_estimator {
    DENSITY_NULL_COLLISION, /* differentiate the null-collision factors (mu - sigma_t) / mu */
    DENSITY_DIFF_RATIO      /* differential ratio tracking: -T * integral of d sigma_t, by
                               independent majorant-rate points (Nimier-David et al. 2022) */
} density_estimator;

typedef struct adjoint_options {
    int sensor;
    int spp;                  /* 0: the scene's */
    int sample_first;         /* replay only samples [sample_first, sample_first + sample_count) */
    int sample_count;         /* of spp (0: all); see pbdr_adjoint_options */
    uint64_t seed;
    grad_method method;
    density_estimator density;
    int no_boundary;          /* leave out the boundary (edge-sampling) terms of vertex positions */
    int boundary_spp;         /* edge samples per pixel (primary and shadow); 0: spp */
} adjoint_options;

typedef struct adjoint_stats {
    double seconds;
    uint64_t rays;
    uint64_t nonfinite;       /* non-finite contributions dropped */
    double boundary_seconds;  /* of seconds, the boundary terms' */
    uint64_t moving_dropped;  /* vertex-position gradient parts lost past the vertex window (adjoint/moving.h) */
} adjoint_stats;

/* Back-propagates an image-space gradient d(loss)/d(image) (the sensor's
 * crop size, 3 channels) through the sensor's image formation and light
 * transport, adding d(loss)/d(theta) into every enabled parameter's gradient.
 * Memory: O(parameters + pixels), independent of spp and path depth. */
pbdr_status adjoint_render(pbdr_context *ctx, pbdr_scene *sc, const adjoint_options *opt, const image *dloss_dimage,
                           adjoint_stats *stats);

/* ------------------------------------------------------------------ losses */

typedef enum loss_type {
    LOSS_L2,     /* mean((I - T)^2) over pixels and channels (Mitsuba's convention) */
    LOSS_L1,     /* mean(|I - T|) */
    LOSS_REL_L2  /* mean((I - T)^2 / (T^2 + 0.01)) */
} loss_type;

/* The loss value and, if grad is not NULL, d(loss)/d(I) (allocated to I's size). */
pbdr_status loss_eval(pbdr_context *ctx, loss_type type, const image *I, const image *T, double *value, image *grad);

#endif
