/* Tape-free adjoint transport: Path Replay Backpropagation (the default) and
 * Radiative Backpropagation, scattering d(loss)/d(parameter) straight into
 * the gradient buffers of the enabled parameters; image losses; finite
 * differences with common random numbers to check them. */
#ifndef PBDR_ADJOINT_ADJOINT_H
#define PBDR_ADJOINT_ADJOINT_H

#include <stdint.h>

#include "core/image.h"
#include "transport/render.h"
#include "transport/scene.h"

/* The method (pbdr_grad_method), the transmittance-derivative estimator
 * (pbdr_density_estimator) and the losses (pbdr_loss_type) are pbdr.h's. */

/* An adjoint pass that reuses the render its loss was taken of (same seed,
 * spp and sample range). Each sample's adjoint radiance is the loss's
 * gradient at the image without that sample: the leave-one-out image is
 * independent of the sample's own path, so, as with an adjoint of its own
 * seed, the L2 gradient is unbiased (an image and an adjoint from the same
 * paths would add the gradient of the image's variance). PRB then takes each
 * path's radiance from the render instead of walking the path a first time:
 * a step costs two walks per sample, not three. */
typedef struct adjoint_reuse {
    const sample_store *samples;  /* kept by render_image_keep */
    const image *image;           /* the loss's image: all spp samples (summed over processes) */
    const image *target;
    pbdr_loss_type loss;
    float weight;                 /* the loss's factor (a batch's 1 / n) */
} adjoint_reuse;

typedef struct adjoint_options {
    int sensor;
    int spp;                  /* 0: the scene's */
    int sample_first;         /* replay only samples [sample_first, sample_first + sample_count) */
    int sample_count;         /* of spp (0: all); see pbdr_adjoint_options */
    uint64_t seed;
    pbdr_grad_method method;
    pbdr_density_estimator density;
    int no_boundary;          /* leave out the boundary (edge-sampling) terms of vertex positions */
    int boundary_spp;         /* edge samples per pixel (primary and shadow); 0: spp */
    const adjoint_reuse *reuse; /* NULL: the adjoint radiance is d(loss)/d(image) as given */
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

/* The losses are means over pixels and channels: 1 / (3 pixels). */
static inline double loss_mean_factor(int width, int height) { return 1.0 / (3.0 * (double)width * (double)height); }

/* d(loss)/d(pixel value x) of one channel against target t, before the
 * mean's 1 / (3 pixels); 0 where x and t differ by less than 2^-20 of their
 * size (float rounding). */
double loss_pixel_gradient(pbdr_loss_type type, double x, double t);

/* The loss value and, if grad is not NULL, d(loss)/d(I) (allocated to I's size). */
pbdr_status loss_eval(pbdr_context *ctx, pbdr_loss_type type, const image *I, const image *T, double *value,
                      image *grad);

#endif
