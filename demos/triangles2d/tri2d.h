/* The seed's toy problem for boundary derivatives (DESIGN.md, "Visibility
 * (boundary) term"; course section 2): two constant-colour triangles over a
 * constant background in a W x H image of box-filtered pixels, triangle 1 in
 * front of triangle 0. Pixel (i, j) covers [i, i+1] x [j, j+1] in pixel
 * coordinates (x to the right, y down; j is the row, stored top row first),
 * and its value is the mean colour over that square.
 *
 * The loss is L = sum over pixels and channels of (I - T)^2 (a sum, not a
 * mean) against a target image T. Its gradient with respect to the 18
 * parameters (6 vertices x 2 coordinates, 2 RGB colours) is offered twice:
 * exactly (analytic, no sampling) and by Monte Carlo, interior samples for the
 * colours plus edge sampling (Li et al. 2018) for the vertices, so the
 * boundary term can be checked against the truth and charted. */
#ifndef PBDR_DEMOS_TRI2D_H
#define PBDR_DEMOS_TRI2D_H

#include <stdint.h>

#include "pbdr.h"

/* Parameter vector layout: index 6t + 2k + c is coordinate c (0 = x, 1 = y)
 * of vertex k of triangle t; index 12 + 3t + ch is channel ch of triangle t's
 * colour. */
#define TRI2D_PARAMS 18
#define TRI2D_VERTEX_PARAMS 12
#define TRI2D_MAX_SIDE 4096

typedef struct tri2d_scene {
    int width, height;         /* 1..TRI2D_MAX_SIDE */
    double vertex[2][3][2];    /* vertex[t][k] = (x, y) of vertex k of triangle t;
                                  either orientation, anywhere in the plane */
    double color[2][3];        /* linear RGB of triangle t */
    double background[3];      /* linear RGB, not a parameter */
} tri2d_scene;

/* Copies the 18 parameters out of / into a scene (layout above). */
void tri2d_get_params(const tri2d_scene *s, double params[TRI2D_PARAMS]);
void tri2d_set_params(tri2d_scene *s, const double params[TRI2D_PARAMS]);

/* A static name for parameter i, e.g. "t0.v2.x" or "t1.color.g". */
const char *tri2d_param_name(int i);

/* Fails with PBDR_ERROR_INVALID_ARGUMENT for a bad size and
 * PBDR_ERROR_NUMERIC for a non-finite value, with a message naming it. */
pbdr_status tri2d_validate(pbdr_context *ctx, const tri2d_scene *s);

/* The exact anti-aliased image into rgb (width * height * 3 doubles, row
 * major, top row first): per pixel, the areas of the triangles' visible parts
 * by convex polygon clipping. */
pbdr_status tri2d_render(pbdr_context *ctx, const tri2d_scene *s, double *rgb);

/* The exact loss against target (width * height * 3 doubles) into *loss, and
 * when grad is not NULL its exact gradient (analytic, exact almost
 * everywhere: wherever the loss is differentiable). */
pbdr_status tri2d_loss_grad(pbdr_context *ctx, const tri2d_scene *s, const double *target,
                            double *loss, double grad[TRI2D_PARAMS]);

typedef struct tri2d_mc_options {
    uint64_t seed;        /* default 1 */
    long edge_samples;    /* boundary samples over all 6 edges; default 1 << 20 */
    int interior_strata;  /* k: k x k jittered interior samples per pixel for the
                             colour derivatives; 0 skips the interior term; default 4 */
    int boundary;         /* 1: edge sampling on (default); 0: off, so the vertex
                             derivatives are exactly zero */
    double eps;           /* offset of the two evaluations either side of an edge, in
                             pixels; default 1e-7 * max(width, height) */
} tri2d_mc_options;

/* Fills options with the defaults above. */
void tri2d_mc_options_init(tri2d_mc_options *options);

/* A Monte Carlo estimate of tri2d_loss_grad's gradient into grad; a pure
 * function of (scene, target, options), the seed included. dL/dI comes from
 * the exact image, so only the derivative estimators are noisy. The interior
 * and edge samples use separate random streams, so switching the boundary
 * term off leaves the colour derivatives bitwise unchanged. */
pbdr_status tri2d_grad_mc(pbdr_context *ctx, const tri2d_scene *s, const double *target,
                          const tri2d_mc_options *options, double grad[TRI2D_PARAMS]);

/* The same estimator for any loss, given its dL/dI (width * height * 3
 * doubles, layout of tri2d_render): what tri2d_grad_mc runs after computing
 * dL/dI = 2 (I - T) from the exact image. */
pbdr_status tri2d_grad_mc_adjoint(pbdr_context *ctx, const tri2d_scene *s, const double *dldi,
                                  const tri2d_mc_options *options, double grad[TRI2D_PARAMS]);

#endif
