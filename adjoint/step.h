/* One gradient step of one view: the render the loss is taken of, the loss
 * against a target, and the adjoint pass. With PRB it costs two walks per
 * sample: the adjoint reuses the render's paths (adjoint_reuse), with each
 * sample's adjoint radiance taken at the image without that sample. With
 * `independent` (or RB, below 2 samples per pixel, or a store beyond
 * GRAD_STEP_REUSE_MAX_BYTES) the adjoint walks paths of its own seed: three
 * walks per sample with PRB. Both give an unbiased L2 gradient. */
#ifndef PBDR_ADJOINT_STEP_H
#define PBDR_ADJOINT_STEP_H

#include "adjoint.h"

/* The most memory a step keeps its samples in before it gives the adjoint
 * its own paths instead. */
#define GRAD_STEP_REUSE_MAX_BYTES (1024.0 * 1024.0 * 1024.0)

typedef struct grad_step_options {
    adjoint_options adjoint;   /* seed: the render's; adjoint.reuse is set by the step */
    pbdr_loss_type loss;
    float weight;              /* the loss's and its gradient's factor (a batch's 1 / n) */
    int independent;           /* the adjoint walks its own paths, with independent_seed */
    uint64_t independent_seed;
} grad_step_options;

/* Whether a step with these options can reuse its render's paths, once the
 * render's image is the whole view's (grad_step itself reuses only for the
 * whole sample range: a part of it renders a part of the image). */
int grad_step_reuses(const pbdr_scene *sc, const grad_step_options *opt);

/* The step in two halves, for a view whose samples several processes share
 * (optimize.c sums their images in between). The render of opt->adjoint's
 * sensor, spp, seed and sample range into *I, keeping its samples in *kept
 * when keep (grad_step_reuses; *kept is emptied otherwise). */
pbdr_status grad_step_render(pbdr_context *ctx, pbdr_scene *sc, const grad_step_options *opt, int keep, image *I,
                             sample_store *kept, pbdr_render_stats *pstats);
/* The loss of the view's whole image I against target (*loss, without the
 * weight) and the adjoint pass: it replays kept's paths when kept holds
 * them, else it walks paths of opt->independent_seed. */
pbdr_status grad_step_adjoint(pbdr_context *ctx, pbdr_scene *sc, const grad_step_options *opt, const image *I,
                              const sample_store *kept, const image *target, double *loss, adjoint_stats *astats);

/* Both halves: the render (into *image_out when not NULL, caller frees), weight times the
 * loss into *loss, and the adjoint pass adding weight times the loss's
 * gradient into the enabled parameters. Either stats may be NULL. */
pbdr_status grad_step(pbdr_context *ctx, pbdr_scene *sc, const grad_step_options *opt, const image *target,
                      double *loss, image *image_out, pbdr_render_stats *pstats, adjoint_stats *astats);

#endif
