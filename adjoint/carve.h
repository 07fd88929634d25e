/* Silhouette carving for grid reconstructions (issue 17: "empty space stays
 * empty"). A target pixel that shows what its view shows with every grid
 * parameter empty (the background: sky, walls) has no density along its
 * rays, whatever the grid holds elsewhere; so every voxel those rays cross
 * is held at 0, and takes no step. Over views around an object that leaves
 * the voxels inside its visual hull (the intersection of its silhouettes'
 * cones) to the optimiser, and nothing of the haze an optimiser's noisy
 * steps would leave in the rest of the box.
 *
 * A pixel is background when every channel of its target is within
 * tolerance of the empty render: |target - empty| <= tol (empty + 0.01
 * mean(empty)). Its rays are 2 x 2 per pixel, marched through the grid's
 * box at half a voxel; a point within 0.3 voxel (per axis) of a voxel's
 * centre carves it (a voxel the silhouette's edge cuts keeps the part of
 * the cloud inside it). Thin fringes
 * whose whole effect on a pixel is below the tolerance are carved with the
 * background: tol sets how faint a fringe the fit may keep. */
#ifndef PBDR_ADJOINT_CARVE_H
#define PBDR_ADJOINT_CARVE_H

#include <stdint.h>

#include "adam.h"
#include "core/image.h"
#include "core/params.h"
#include "transport/scene.h"

typedef struct carve_views {
    size_t count;          /* views (the scene's sensors) */
    uint8_t **background;  /* per view, crop_w x crop_h: 1 where the target is background */
    size_t background_pixels;
} carve_views;

/* Classifies every view's target pixels: renders each sensor at spp with
 * the grid parameters among params set to 0 (restored after), against
 * targets[0 .. sensor_count - 1]. */
pbdr_status carve_classify(pbdr_context *ctx, pbdr_scene *sc, param **params, size_t count, const image *targets,
                           float tol, int spp, uint64_t seed, carve_views *out);

void carve_views_free(carve_views *cv);

/* The voxels of grid parameter p that the background pixels' rays cross:
 * *mask (allocated, one byte per stored voxel in p's layout, channels
 * together) is 1 there; *carved receives how many. */
pbdr_status carve_mask(pbdr_context *ctx, const carve_views *cv, const pbdr_scene *sc, const param *p,
                       uint8_t **mask, size_t *carved);

/* Holds p's carved voxels at 0: their values, and Adam's moments of p in
 * opt (may be NULL). Bumps p's version (param_changed). */
pbdr_status carve_apply(pbdr_context *ctx, param *p, adam *opt, const uint8_t *mask);

#endif
