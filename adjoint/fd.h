/* Finite differences of an image loss with common random numbers: the
 * reference the adjoint gradients are checked against (`pbdr grad --method
 * fd`), and the primal half every gradient starts from (render, compare with
 * the target). */
#ifndef PBDR_ADJOINT_FD_H
#define PBDR_ADJOINT_FD_H

#include "adjoint.h"
#include "core/params.h"
#include "transport/render.h"

/* Prepares the scene (scene_prepare) and renders a sensor into a 3-channel
 * linear RGB image: an RGBA film's alpha is dropped; luminance films are
 * unsupported (the losses and the adjoint pass work on RGB). stats may be NULL. */
pbdr_status render_rgb(pbdr_context *ctx, pbdr_scene *sc, const pbdr_render_options *opt, image *out,
                       pbdr_render_stats *stats);
/* render_rgb that also keeps each sample's radiance in *keep (render_image_keep). */
pbdr_status render_rgb_keep(pbdr_context *ctx, pbdr_scene *sc, const pbdr_render_options *opt, image *out,
                            pbdr_render_stats *stats, sample_store *keep);

/* The loss of one render against target; if dloss is not NULL it receives
 * d(loss)/d(image) (allocated). stats may be NULL. */
pbdr_status primal_loss(pbdr_context *ctx, pbdr_scene *sc, const pbdr_render_options *opt, pbdr_loss_type type,
                        const image *target, double *loss, image *dloss, pbdr_render_stats *stats);

/* The default step for an entry of value theta: 1e-2 * max(|theta|, 1), i.e.
 * 1 % of the value, but never below 1e-2. Renders are float32 and any
 * discrete decision a perturbation flips (Russian roulette, a delta-tracking
 * collision) adds O(1/h) noise, so steps much smaller than this resolve
 * nothing but rounding and flips; the O(h^2) truncation error of a central
 * difference is negligible next to that. */
float fd_default_step(float theta);

/* How far a perturbation of p[index] by h moves the extinction of the scene's
 * grid media: accumulates (maximum) into *relative the step relative to the
 * value (for a density voxel or a medium's scale) and into *density the
 * absolute change of extinction (density voxels: h * scale). Parameters that
 * do not touch extinction leave both as they are. */
void fd_majorant_margins(const pbdr_scene *sc, const param *p, size_t index, float h, float *relative,
                         float *density);

/* The majorant settings fd_freeze_majorants replaced, for fd_unfreeze_majorants. */
typedef struct fd_majorant_state {
    size_t count;         /* the scene's medium count */
    float *factor;        /* each medium's majorant_factor before freezing */
} fd_majorant_state;

/* Rebuilds every grid medium's majorants with room for the perturbations
 * (majorant_factor at least 1.05 * (1 + relative_step), plus 1.05 *
 * density_step on every cell so that even a voxel perturbed in an empty cell
 * stays below the majorant) and freezes them: the perturbed renders then
 * track against the same majorant, so null collisions land at the same
 * places and the rendered image changes smoothly with the parameter. */
pbdr_status fd_freeze_majorants(pbdr_context *ctx, pbdr_scene *sc, float relative_step, float density_step,
                                fd_majorant_state *saved);

/* Restores the factors, unfreezes and rebuilds the majorants; frees saved. */
pbdr_status fd_unfreeze_majorants(pbdr_context *ctx, pbdr_scene *sc, fd_majorant_state *saved);

/* d(loss)/d(p[index]) by a central difference (L(theta + h) - L(theta - h)) /
 * (2 h), both renders with opt's seed (common random numbers), dividing by
 * the step actually representable in float. When theta + h or theta - h
 * leaves [p->lo, p->hi] a one-sided difference against L(theta) is used and
 * *one_sided is set (else cleared). The entry is restored afterwards, also on
 * failure. Freeze the majorants first (fd_freeze_majorants) when the scene
 * has grid media. */
pbdr_status fd_loss_gradient(pbdr_context *ctx, pbdr_scene *sc, const pbdr_render_options *opt, pbdr_loss_type type,
                             const image *target, param *p, size_t index, float h, double *grad, int *one_sided);

#endif
